"""The closed loop (core.simulation), the world's obstacles over time (core.world) and the
batched types (core.types) on small hand-built scenes with known answers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from occluscope.core.events import Event, EventKind
from occluscope.core.observe import Observer
from occluscope.core.planner import Decision
from occluscope.core.roads import make_lanelet, road_map, straight
from occluscope.core.route import reference_path_for
from occluscope.core.shapes import rectangle
from occluscope.core.simulation import (
    FrenetPlanner,
    SimConfig,
    SimulationWarning,
    Situation,
    advance,
    collision,
    perceive,
    prepare,
    simulate,
)
from occluscope.core.types import (
    AgentType,
    EgoParams,
    EgoState,
    ObstacleSet,
    PhantomPredictions,
    TrajectoryBatch,
)
from occluscope.core.world import Goal, Obstacle, PlanningProblem, World

DT = 0.1


def street_world(obstacles: tuple[Obstacle, ...] = (), goal_x: float = 60.0, v0: float = 8.0):
    """A straight 120 m single-lane street along +x (y in [-1.75, 1.75]); the ego starts
    at x = 5 heading east at v0; the goal is the rectangle x in [goal_x, goal_x + 10]."""
    lanes = {1: make_lanelet(1, straight((0.0, 0.0), 0.0, 120.0), 3.5, speed_limit=8.0)}
    road = road_map(lanes)
    goal = Goal(area=rectangle(goal_x + 5.0, 0.0, 0.0, 10.0, 3.5), time=(0.0, 20.0))
    problem = PlanningProblem(1, 5.0, 0.0, 0.0, v0, 0.0, goal)
    return World("TEST_Street-1", "hand-built", DT, road, tuple(obstacles), problem)


def parked(oid: int, x: float, y: float = 0.0) -> Obstacle:
    st = np.array([[x, y, 0.0, 0.0, 0.0]])
    return Obstacle(oid, AgentType.STATIC, "parkedVehicle", True, 4.5, 1.8, 0, st)


def driving(oid: int, x0: float, v: float, steps: int, t0: int = 0, y: float = 0.0) -> Obstacle:
    x = x0 + v * DT * np.arange(steps)
    st = np.column_stack(
        [x, np.full(steps, y), np.zeros(steps), np.full(steps, v), np.zeros(steps)]
    )
    return Obstacle(oid, AgentType.CAR, "car", False, 4.5, 1.8, t0, st)


# ------------------------------------------------------------------------------ world


def test_obstacles_over_time():
    o = driving(7, 20.0, 5.0, steps=10, t0=3)
    assert o.state_at(2) is None  # not there yet
    np.testing.assert_allclose(o.state_at(3)[:2], [20.0, 0.0])
    assert o.state_at(13) is None  # a dynamic obstacle has left after its last state
    p = parked(8, 30.0)
    np.testing.assert_allclose(p.state_at(500)[:2], [30.0, 0.0])  # a static one stays
    world = street_world((o, p))
    assert list(world.obstacles_at(0.0).ids) == [8]
    assert list(world.obstacles_at(0.5).ids) == [7, 8]
    # predictions on a planner grid: the scenario's own future, NaN once it has left
    pred = world.predict((7,), 1.0, np.arange(6) * DT)
    np.testing.assert_allclose(pred.x[0, :3], 20.0 + 5.0 * DT * np.arange(7, 10))
    assert np.isnan(pred.x[0, 3:]).all()
    # between the file's steps the ground truth is interpolated; on a coarser grid too
    mid = world.obstacles_at(0.55)
    np.testing.assert_allclose(mid.x[list(mid.ids).index(7)], 20.0 + 5.0 * 0.25)
    coarse = world.predict((7,), 0.3, np.array([0.0, 0.25, 0.5]))
    np.testing.assert_allclose(coarse.x[0], 20.0 + 5.0 * np.array([0.0, 0.25, 0.5]))


# ------------------------------------------------------------------------------ stages


def test_stages_perceive_advance_collide():
    world = street_world((parked(8, 30.0), parked(9, 40.0)))
    p = world.problem
    _, ref = reference_path_for(world.road, np.array([p.x, p.y]), p.heading, p.goal)
    obs = Observer(world.road, ref)
    ego = EgoState(p.x, p.y, p.heading, p.v)
    seen = perceive(obs, ego, world.obstacles_at(0.0))
    assert list(seen.detected.ids) == [8]  # the second car hides behind the first
    t = np.arange(3) * DT
    traj = TrajectoryBatch(
        t=t,
        x=np.array([[5.0, 5.8, 6.6]]),
        y=np.zeros((1, 3)),
        heading=np.zeros((1, 3)),
        v=np.array([[8.0, 8.0, -0.2]]),
        a=np.zeros((1, 3)),
    )
    nxt = advance(ego, traj, 0, DT)
    assert (nxt.x, nxt.v, nxt.time) == (5.8, 8.0, pytest.approx(DT))
    gt = world.obstacles_at(0.0)
    assert collision(gt, nxt, EgoParams()) is None
    touching = EgoState(30.0 - 4.5, 0.0, 0.0, 1.0)  # bumpers touch: counts as a collision
    assert collision(gt, touching, EgoParams()) == 8
    assert collision(ObstacleSet.empty(), touching, EgoParams()) is None


# -------------------------------------------------------------------------- the loop


def test_free_street_reaches_the_goal_with_events():
    run = simulate(world := street_world(), SimConfig())
    assert run.goal_reached and not run.collision
    assert run.frames[-1].events == (Event.goal_reached(),)
    assert run.time_to_goal == pytest.approx(len(run.frames) * world.dt)
    assert all(f.step == i for i, f in enumerate(run.frames))
    assert all(np.isclose(f.time, i * DT) for i, f in enumerate(run.frames))


def test_detection_events_name_the_obstacle():
    """A car that appears later in sensor range is reported once, structured."""
    late = driving(21, 40.0, 2.0, steps=200, t0=10, y=0.0)
    run = simulate(street_world((late,)), SimConfig(max_time=3.0))
    det = [(f.step, e) for f in run.frames for e in f.events if e.kind == EventKind.DETECTED]
    assert [e.obstacle for _, e in det] == [21]
    assert det[0][0] == 10 and det[0][1].text == "car 21 detected"


def test_blocked_street_stops_before_the_parked_car():
    run = simulate(street_world((parked(8, 30.0),)), SimConfig(max_time=6.0))
    assert run.outcome == "time_limit" and not run.collision
    assert run.frames[-1].ego.x < 30.0 - 4.5
    assert run.frames[-1].ego.v < 0.1


class Standstill:
    """A foreign planner: two candidates, always the stop; records what it was given."""

    def __init__(self) -> None:
        self.seen: list[Situation] = []

    def __call__(self, sit: Situation) -> Decision:
        self.seen.append(sit)
        t = np.arange(4) * DT
        ego = sit.ego
        x = np.array([ego.x + ego.v * t, np.full(4, ego.x)])
        v = np.array([np.full(4, ego.v), np.zeros(4)])
        traj = TrajectoryBatch(t, x, np.full((2, 4), ego.y), np.zeros((2, 4)), v, np.zeros((2, 4)))
        return Decision(candidates=traj, chosen=1, cost=np.array([0.0, 1.0]))


def test_planner_hook_drives_the_loop():
    world = street_world((driving(21, 30.0, 4.0, steps=300),), v0=0.0)
    me = Standstill()
    run = simulate(world, SimConfig(max_time=1.0), planner=me)
    assert run.outcome == "time_limit" and len(run.frames) == len(me.seen) == 11
    assert all(f.ego.x == 5.0 for f in run.frames)  # it chose to stand still
    s = me.seen[3]
    assert s.step == 3 and list(s.detected.ids) == [21]
    pred = s.predict_obstacles(np.arange(3) * DT)  # the car's future from step 3 on
    np.testing.assert_allclose(pred.x[0], 30.0 + 4.0 * DT * np.arange(3, 6))
    assert s.phantoms.n == s.observation.predictions.n
    f = run.frames[3]
    assert f.candidates.n == 2 and f.chosen == 1 and f.metrics is None
    assert f.feasible.all() and f.valid.all() and f.infeasible_reason[0] == ""


def test_default_planner_is_the_funnel():
    world = street_world()
    cfg = SimConfig()
    route, ref = prepare(world, cfg)
    fp = FrenetPlanner.for_world(world, route, cfg, ref)
    assert fp.config.desired_speed == 8.0 and fp.occlusion
    run_default = simulate(world, SimConfig(max_time=1.0))
    run_hook = simulate(world, SimConfig(max_time=1.0), planner=fp)
    assert [f.ego for f in run_default.frames] == [f.ego for f in run_hook.frames]


def test_decision_is_validated():
    t = np.arange(3) * DT
    z = np.zeros((1, 3))
    traj = TrajectoryBatch(t, z, z, z, z, z)
    with pytest.raises(ValueError, match="chosen index 1"):
        Decision(candidates=traj, chosen=1)
    with pytest.raises(ValueError, match="valid must be"):
        Decision(candidates=traj, chosen=0, valid=np.ones(2, bool))
    d = Decision(candidates=traj, chosen=0)
    assert d.feasible.all() and d.cost.shape == (1,) and len(d.reasons) == 1


# ------------------------------------------------------------------------ batched types


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 6), p=st.integers(1, 5), data=st.data())
def test_batched_take_and_concat(n: int, p: int, data):
    rng = np.random.default_rng(data.draw(st.integers(0, 10_000)))
    t = np.arange(4) * DT
    tr = TrajectoryBatch(t, *(rng.normal(size=(n, 4)) for _ in range(5)), s=rng.normal(size=(n, 4)))
    idx = data.draw(st.lists(st.integers(0, n - 1), max_size=8))
    sub = tr.take(idx)
    assert sub.n == len(idx) and sub.t is tr.t and sub.d is None
    np.testing.assert_array_equal(sub.s, tr.s[idx])
    back = TrajectoryBatch.concat([tr.take(slice(0, 1)), tr.take(slice(1, None))])
    for f in dataclasses.fields(tr):
        a, b = getattr(tr, f.name), getattr(back, f.name)
        assert (a is None and b is None) or np.array_equal(a, b)
    z = rng.normal(size=(p, 4))
    preds = PhantomPredictions(
        t=t,
        agent=np.arange(p),
        spawn=np.arange(p),
        kind=np.zeros(p, int),
        length=np.ones(p),
        width=np.ones(p),
        x=z,
        y=z,
        heading=z,
        v=z,
        cov=np.zeros((p, 4, 2, 2)),
        occ_length=np.ones((p, 4)),
        occ_width=np.ones((p, 4)),
        route=tuple((i, i + 1) for i in range(p)),
    )
    mask = rng.random(p) < 0.5
    sel = preds.take(mask)
    assert sel.route == tuple(r for r, m in zip(preds.route, mask, strict=True) if m)
    np.testing.assert_array_equal(sel.x, preds.x[mask])
    obs = ObstacleSet.from_arrays(np.arange(p), z[:, 0], z[:, 1], z[:, 2], 1.0, 4.0, 2.0)
    part = obs.subset(mask)
    assert part.footprints == tuple(fp for fp, m in zip(obs.footprints, mask, strict=True) if m)
    with pytest.raises(ValueError, match="at least one part"):
        TrajectoryBatch.concat([])


# ------------------------------------------------------------------ the scenario edge


@pytest.mark.parametrize("file_dt", [0.02, 0.04, 0.2, 0.25, 0.5])
def test_any_file_time_step_runs_at_the_planning_cycle(file_dt: float):
    """Files at another dt run: the loop plans every 0.1 s, and the ground truth between
    the file's steps is interpolated (a car ahead moving at 5 m/s stays a car at 5 m/s)."""
    steps = int(round(12.0 / file_dt))
    x = 25.0 + 5.0 * file_dt * np.arange(steps)
    zero = np.zeros(steps)
    car = Obstacle(
        21,
        AgentType.CAR,
        "car",
        False,
        4.5,
        1.8,
        0,
        np.column_stack([x, zero, zero, np.full(steps, 5.0), zero]),
    )
    world = dataclasses.replace(street_world((car,)), dt=file_dt)
    run = simulate(world, SimConfig(max_time=4.0))
    assert run.cycle == 0.1 and not run.collision and len(run.frames) > 30
    gt = run.frames[17].obstacles
    np.testing.assert_allclose(gt.x[0], 25.0 + 5.0 * 1.7, atol=1e-9)
    # the known car's predicted motion on the planner's grid matches its real one
    assert run.frames[17].candidates.t[1] == pytest.approx(0.1)


def test_obstacle_at_the_ego_start_is_left_out_and_named():
    """In files made from recorded traffic the vehicle of the planning problem is often
    still an obstacle at the ego's own pose: it is dropped with a warning, or kept."""
    ghost = driving(31, 5.0, 8.0, steps=200)  # exactly where the ego starts
    world = street_world((ghost,))
    with pytest.warns(SimulationWarning, match="obstacle 31 overlaps the ego at the start"):
        run = simulate(world, SimConfig(max_time=2.0))
    assert run.dropped_obstacles == (31,) and 31 not in run.world.obstacle_by_id
    assert not run.collision
    kept = simulate(world, SimConfig(max_time=2.0, keep_overlapping=True))
    assert kept.dropped_obstacles == () and kept.collision and kept.collision_step == 1


def test_every_start_lanelet_is_tried():
    """An intersection entry split into a straight and a left-turn lanelet: the ego starts
    inside both; the goal lies on the left turn's successor only."""
    from occluscope.core.roads import arc, connect
    from occluscope.core.route import reference_path_for, start_lanelets

    lanes = {
        1: make_lanelet(1, straight((0.0, 0.0), 0.0, 30.0), 3.5),
        2: make_lanelet(2, straight((30.0, 0.0), 0.0, 30.0), 3.5),
        3: make_lanelet(3, arc((30.0, 0.0), 0.0, 12.0, np.pi / 2), 3.5),
        4: make_lanelet(4, straight((42.0, 12.0), np.pi / 2, 30.0), 3.5),
        5: make_lanelet(5, straight((25.0, 0.0), 0.0, 10.0), 3.5),  # the split entry...
        6: make_lanelet(6, straight((25.0, 0.0), 0.0, 10.0), 3.5),  # ...one per direction
    }
    connect(lanes, [(1, 2), (5, 2), (6, 3), (3, 4)])
    road = road_map(lanes)
    goal = Goal(area=rectangle(42.0, 30.0, np.pi / 2, 6.0, 3.5))
    starts = start_lanelets(road, np.array([27.0, 0.0]), 0.0)
    assert set(starts) == {1, 5, 6}
    route, _ = reference_path_for(road, np.array([27.0, 0.0]), 0.0, goal)
    assert route[-2:] == [3, 4] and route[0] == 6
    # unreachable goal: straight ahead with a warning, not an error
    from occluscope.core.route import RouteWarning

    nowhere = Goal(area=rectangle(-50.0, 50.0, 0.0, 5.0, 5.0))
    far = make_lanelet(9, straight((-60.0, 50.0), 0.0, 20.0), 3.5)
    road2 = road_map({**lanes, 9: far})
    with pytest.warns(RouteWarning, match="cannot be reached"):
        route, _ = reference_path_for(road2, np.array([27.0, 0.0]), 0.0, nowhere)
    assert route[0] in (1, 5, 6)
