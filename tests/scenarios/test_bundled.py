"""The bundled scenarios: regenerable files, and the closed-loop behaviour they are built
for (the paper's experiment). Runs use the real files through commonroad-io.

Each hidden-user scenario is a critical occlusion: the baseline planner (occlusion module
off) first sees the hidden road user when it can no longer stop short of that road user's
path (its stopping distance at full deceleration plus one planning cycle of travel exceeds
the distance it can still travel before its footprint meets the path), so it collides with
it, and it does so with the hidden user's timing moved 0.2 s either way too.
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import numpy as np
import pytest
import shapely

from occluscope import scenarios
from occluscope.app.common import load_scenario
from occluscope.core.assess import Thresholds
from occluscope.core.conflict import AT_FAULT
from occluscope.core.shapes import rectangle, rectangles
from occluscope.core.simulation import SimConfig, simulate
from occluscope.core.spawn import SpawnKind
from occluscope.core.types import AgentType, EgoParams
from occluscope.scenarios.generate import BOX, SPECS, TRUCK_IN, build

HIDDEN = list(SPECS)
CYCLE = 0.1  # s, the planning cycle
EGO = EgoParams()


@pytest.mark.parametrize("name", scenarios.names())
def test_bundled_file_matches_the_generator(name: str) -> None:
    loaded = load_scenario(name)
    built = build(name)
    assert loaded.dt == pytest.approx(built.dt)
    assert sorted(loaded.road.lanelets) == sorted(built.road.lanelets)
    assert loaded.road.drivable.symmetric_difference(built.road.drivable).area < 1e-3
    for lid, ll in built.road.lanelets.items():
        assert loaded.road.lanelets[lid].speed_limit == pytest.approx(ll.speed_limit)
    assert [o.id for o in loaded.obstacles] == sorted(o.id for o in built.obstacles)
    for o in built.obstacles:
        lo = loaded.obstacle_by_id[o.id]
        assert np.allclose(lo.states[:, :2], o.states[:, :2], atol=1e-6)
    p, q = loaded.problem, built.problem
    assert (p.x, p.y, p.v) == pytest.approx((q.x, q.y, q.v))
    hidden = any(o.id == 201 for o in loaded.obstacles)
    assert hidden == (not name.endswith("-clear"))


@cache
def _cached(name: str, limits: tuple[tuple[str, float], ...]):
    return simulate(load_scenario(name), SimConfig(thresholds=Thresholds(**dict(limits))))


def _run(name: str, **limits: float):
    return _cached(name, tuple(sorted(limits.items())))


@cache
def _baseline(name: str, shift: float = 0.0):
    """The baseline (occlusion module off) on the bundled file, or, with a shift, on the
    generator's world with the hidden road user's whole motion `shift` s later."""
    if shift == 0.0:
        world = load_scenario(name)
    else:
        world = build(name, replace(SPECS[name], shift=shift))
    return simulate(world, SimConfig(occlusion=False))


def _path_of_hidden(world) -> shapely.Geometry:
    """Everything the hidden road user covers over the scenario: its path."""
    o = world.obstacle_by_id[201]
    st = o.states
    return shapely.union_all(rectangles(st[:, 0], st[:, 1], st[:, 2], o.length, o.width))


def _free_distance(run, frame, path, reach: float = 100.0, step: float = 0.02) -> float:
    """How far the ego can still travel along its reference path (keeping its lateral
    offset) before its footprint meets `path`; 0 if it already does."""
    s = frame.ego_s + np.arange(0.0, reach, step)
    x, y, h, _, _ = run.reference.sample(s)
    xy = run.reference.to_cartesian(s, np.full_like(s, frame.ego_d))
    hit = shapely.intersects(rectangles(xy[:, 0], xy[:, 1], h, EGO.length, EGO.width), path)
    assert hit.any(), "the hidden road user's path does not cross the ego's"
    return float(s[np.argmax(hit)] - frame.ego_s)


def _first_sight(run):
    return next(f for f in run.frames if 201 in f.detected)


def _stopping(v: float) -> float:
    """Full braking from v plus one planning cycle of travel."""
    return v * v / (2.0 * EGO.max_decel) + v * CYCLE


@pytest.mark.slow
@pytest.mark.parametrize("name", HIDDEN)
def test_the_baseline_first_sees_the_hidden_user_too_late_to_stop(name: str) -> None:
    run = _baseline(name)
    f = _first_sight(run)
    free = _free_distance(run, f, _path_of_hidden(run.world))
    assert f.step > 0  # it was hidden at the start
    assert _stopping(f.ego.v) > free, (f.time, f.ego.v, free)
    # ...and so the baseline collides with it (the hidden road user, not a visible
    # obstacle), through its own doing: driving into it, or standing in its path.
    assert run.collision and run.collision_with == 201
    assert run.collision_kind in AT_FAULT


@pytest.mark.slow
@pytest.mark.parametrize("shift", [-0.2, 0.2])
@pytest.mark.parametrize("name", HIDDEN)
def test_the_collision_does_not_hinge_on_the_hidden_users_timing(name: str, shift: float) -> None:
    run = _baseline(name, shift)
    f = _first_sight(run)
    assert _stopping(f.ego.v) > _free_distance(run, f, _path_of_hidden(run.world))
    assert run.collision and run.collision_with == 201


@pytest.mark.slow
@pytest.mark.parametrize("name", HIDDEN)
def test_the_clear_baseline_reaches_the_goal_in_time(name: str) -> None:
    run = _baseline(name + "-clear")
    assert run.goal_reached and not run.collision
    assert run.time_to_goal <= SPECS[name].duration


@pytest.mark.slow
@pytest.mark.parametrize("name", HIDDEN)
def test_the_clear_baseline_passes_the_hidden_path_when_the_timing_says(name: str) -> None:
    # The hidden road user is timed to the ego's passing its path (Spec.ego_passes): the
    # baseline drives the clear variant as it drives the hidden one until it sees the
    # hidden user, so that time is read off the clear run.
    run = _baseline(name + "-clear")
    o = build(name).obstacle_by_id[201]
    s_cross = float(
        run.reference.linestring.project(
            shapely.LineString(o.states[:, :2]).intersection(run.reference.linestring)
        )
    )
    passed = next(f for f in run.frames if f.ego_s >= s_cross)
    assert passed.time == pytest.approx(SPECS[name].ego_passes, abs=0.15)


@pytest.mark.slow
@pytest.mark.parametrize("name", HIDDEN)
def test_the_baseline_drives_the_hidden_variant_as_the_clear_one_until_it_sees(name) -> None:
    hidden, clear = _baseline(name), _baseline(name + "-clear")
    k = _first_sight(hidden).step
    for a, b in zip(hidden.frames[:k], clear.frames[:k], strict=True):
        assert (a.ego.x, a.ego.y, a.ego.v) == pytest.approx((b.ego.x, b.ego.y, b.ego.v))


def _phantoms(run) -> list[tuple[int, str, str, int, float, float, float]]:
    """(step, kind, source, cause, x, y, heading) of every spawn point of a run."""
    return [
        (
            f.step,
            AgentType(int(f.spawn.agent[i])).label,
            SpawnKind(int(f.spawn.kind[i])).source,
            int(f.spawn.cause[i]),
            float(f.spawn.x[i]),
            float(f.spawn.y[i]),
            float(f.spawn.heading[i]),
        )
        for f in run.frames
        for i in range(f.spawn.n)
    ]


@pytest.mark.slow
def test_a_car_and_a_cyclist_behind_the_waiting_truck() -> None:
    # The truck (101) waits on the north arm's southbound lane (x = -1.75) with its front
    # TRUCK_IN m inside the box: behind it, from the ego coming up from the south, a
    # phantom car on its lane and a cyclist, mostly on the bicycle lane beside it
    # (x = -4.4), all heading south, beyond the truck's rear.
    rear = BOX - TRUCK_IN + 9.0
    run = _run("left-turn-truck")
    behind = [p for p in _phantoms(run) if p[2] == "moving"]
    assert {p[3] for p in behind} == {101}
    cars = [p for p in behind if p[1] == "car"]
    bikes = [p for p in behind if p[1] == "bicycle"]
    assert cars and bikes
    for _, _, _, _, x, y, h in cars:
        assert x == pytest.approx(-1.75, abs=0.01) and y > rear + 2.4
        assert h == pytest.approx(-np.pi / 2, abs=0.01)
    for _, _, _, _, x, y, h in bikes:  # on the bicycle lane, or the truck's lane
        assert min(abs(x + 4.4), abs(x + 1.75)) < 0.01 and y > rear + 0.9
        assert h == pytest.approx(-np.pi / 2, abs=0.01)
    assert any(x == pytest.approx(-4.4, abs=0.01) for _, _, _, _, x, _, _ in bikes)
    # Only while the ego is going straight on or turning left, as it does here.
    steps = {p[0] for p in behind}
    assert {run.frames[k].intention.label for k in steps} <= {"straight", "left_turn"}


@pytest.mark.slow
def test_a_cyclist_behind_the_car_on_the_filter_lane() -> None:
    # The car (101) creeping towards the box from the west hides the filter lane beside
    # it (y = -0.35): a phantom cyclist there heading east, the way the hidden one rides.
    run = _run("left-turn-cyclist")
    bikes = [p for p in _phantoms(run) if p[2] == "moving" and p[1] == "bicycle"]
    assert bikes and all(p[3] == 101 for p in bikes)
    on_lane = [p for p in bikes if p[5] == pytest.approx(-0.35, abs=0.01)]
    assert on_lane and all(p[6] == pytest.approx(0.0, abs=0.01) for p in on_lane)


@pytest.mark.slow
def test_no_turn_phantom_on_the_straight_street() -> None:
    # The street runs straight: the ego always goes straight on, so only the parked cars'
    # blind spots get phantoms (pedestrians, beside the parking bays).
    for name in ("parked-cars-pedestrian", "parked-cars-pedestrian-clear"):
        run = _run(name)
        assert {f.intention.label for f in run.frames} == {"straight"}
        placed = _phantoms(run)
        assert placed and {(p[1], p[2]) for p in placed} == {("pedestrian", "static")}
        assert all(p[5] < 0.0 for p in placed)  # on the bays' side of the street


@pytest.mark.slow
def test_a_pedestrian_behind_the_right_turn() -> None:
    # Turning right around the building corner, a phantom pedestrian stands 1 m right of
    # the path behind the corner, while the ego is turning right, and none behind moving
    # obstacles (there are none, and the ego turns right).
    run = _run("right-turn-pedestrian")
    turn = [p for p in _phantoms(run) if p[2] == "turn"]
    assert turn and {p[1] for p in turn} == {"pedestrian"}
    assert {run.frames[p[0]].intention.label for p in turn} == {"right_turn"}
    for _, _, _, _, x, y, _ in turn:
        _, d, inside = run.reference.to_frenet(np.array([x, y]))
        assert bool(inside) and float(d) == pytest.approx(-1.0, abs=1e-6)
    assert not [p for p in _phantoms(run) if p[2] == "moving"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["left-turn-cyclist-clear", "left-turn-truck-clear"])
def test_the_clear_left_turns_slow_for_the_turn(name: str) -> None:
    run = _baseline(name)
    # The ego slowed for the turn (lateral acceleration) and sped up again.
    assert run.min_velocity < 7.0 < max(f.ego.v for f in run.frames)


def test_the_street_cruises_at_its_limit_past_the_bays() -> None:
    # Nose-in bays leave the lane its own clearance: the clear baseline passes the parked
    # cars on its lane centre at the street's limit (it neither slows nor swerves for them).
    run = simulate(load_scenario("parked-cars-pedestrian-clear"), SimConfig(occlusion=False))
    limit = SPECS["parked-cars-pedestrian"].ego_speed
    assert run.goal_reached
    assert all(abs(f.ego_d) < 0.05 and abs(f.ego.v - limit) < 0.1 for f in run.frames)
    fp = [rectangle(f.ego.x, f.ego.y, f.ego.heading, EGO.length, EGO.width) for f in run.frames]
    cars = shapely.union_all([o.footprint_at(0) for o in run.world.obstacles])
    assert 0.3 < min(shapely.distance(np.array(fp, dtype=object), cars)) < 0.5
