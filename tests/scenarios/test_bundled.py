"""The bundled scenarios: regenerable files, and the closed-loop behaviour they are built
for (the paper's experiment). Runs use the real files through commonroad-io."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from occluscope import scenarios
from occluscope.app.common import load_scenario
from occluscope.core.assess import Thresholds
from occluscope.core.simulation import SimConfig, simulate
from occluscope.core.spawn import SpawnKind
from occluscope.core.types import AgentType
from occluscope.scenarios.generate import build


@pytest.mark.parametrize("name", scenarios.names())
def test_bundled_file_matches_the_generator(name: str) -> None:
    loaded = load_scenario(name)
    built = build(name)
    assert loaded.dt == pytest.approx(built.dt)
    assert sorted(loaded.road.lanelets) == sorted(built.road.lanelets)
    assert loaded.road.drivable.symmetric_difference(built.road.drivable).area < 1e-3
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


@pytest.mark.slow
def test_the_baseline_collides_with_the_hidden_cyclist() -> None:
    # The cyclist filtering past the waiting car comes into view inside the ego's stopping
    # distance.
    run = _run("left-turn-cyclist")
    assert run.collision
    assert run.collision_with == 201  # the hidden road user, not a visible obstacle


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", ["left-turn-truck", "right-turn-pedestrian", "parked-cars-pedestrian"]
)
def test_the_baseline_sees_a_walking_pedestrian_or_the_cyclist_behind_the_truck_in_time(
    name: str,
) -> None:
    # At the phantoms' speeds (1.4 m/s walking, 5 m/s cycling) and detected once any part
    # of them is in view, these hidden road users are seen early enough for the baseline
    # to brake or steer clear: the scenarios then show how much earlier the limits slow
    # the ego, not a collision they avoid.
    run = _run(name)
    assert not run.collision and run.goal_reached
    assert any(201 in f.detected for f in run.frames)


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
    # at the box edge (y = 5.4): behind it, from the ego coming up from the south, a
    # phantom car on its lane and a cyclist, mostly on the bicycle lane beside it
    # (x = -4.4), all heading south, beyond the truck's rear (y > 14.4).
    run = _run("left-turn-truck")
    behind = [p for p in _phantoms(run) if p[2] == "moving"]
    assert {p[3] for p in behind} == {101}
    cars = [p for p in behind if p[1] == "car"]
    bikes = [p for p in behind if p[1] == "bicycle"]
    assert cars and bikes
    for _, _, _, _, x, y, h in cars:
        assert x == pytest.approx(-1.75, abs=0.01) and y > 14.4 + 2.4
        assert h == pytest.approx(-np.pi / 2, abs=0.01)
    for _, _, _, _, x, y, h in bikes:  # on the bicycle lane, or the truck's lane
        assert min(abs(x + 4.4), abs(x + 1.75)) < 0.01 and y > 14.4 + 0.9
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
    # blind spots get phantoms (pedestrians, on the parking lane's side).
    for name in ("parked-cars-pedestrian", "parked-cars-pedestrian-clear"):
        run = _run(name)
        assert {f.intention.label for f in run.frames} == {"straight"}
        placed = _phantoms(run)
        assert placed and {(p[1], p[2]) for p in placed} == {("pedestrian", "static")}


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
@pytest.mark.parametrize(
    "name, limits",
    [
        ("left-turn-cyclist", {"risk": 0.01}),
        ("left-turn-cyclist", {"dce": 2.0}),
        ("left-turn-truck", {"harm": 0.1}),
        ("left-turn-truck", {"btn": 0.1}),
        ("right-turn-pedestrian", {"risk": 0.01}),
        ("right-turn-pedestrian", {"dce": 2.0}),
        ("right-turn-pedestrian", {"risk": 1e-4}),
        ("right-turn-pedestrian", {"btn": 0.05}),
        ("parked-cars-pedestrian", {"harm": 0.3}),
        ("parked-cars-pedestrian", {"btn": 0.1}),
    ],
)
def test_occlusion_limits_avoid_the_collision_and_the_clear_variant_reaches_the_goal(
    name: str, limits: dict[str, float]
) -> None:
    hidden = _run(name, **limits)
    assert not hidden.collision
    assert hidden.goal_reached
    clear = _run(name + "-clear", **limits)
    assert clear.goal_reached and not clear.collision


@pytest.mark.slow
@pytest.mark.parametrize("name", ["left-turn-truck", "left-turn-truck-clear"])
@pytest.mark.parametrize("limits", [{"risk": 0.01}, {"dce": 1.0}])
def test_the_ego_waits_for_the_phantoms_behind_the_waiting_truck(name, limits) -> None:
    # The phantom car behind the truck is predicted along its lane at its speed (through
    # the waiting truck, as the paper's reference predicts): the ego waits at the box
    # until the truck pulls away (t = 10 s), then turns; it is through the intersection
    # when the time runs out, without a collision.
    run = _run(name, **limits)
    assert not run.collision
    waiting = [f for f in run.frames if f.ego.v < 0.5]
    assert waiting and min(f.time for f in waiting) < 10.0 < max(f.time for f in waiting)
    assert run.goal_reached or run.final_ego.x < -10.0


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, limits",
    [
        ("left-turn-cyclist", {"risk": 0.01}),
        ("left-turn-cyclist", {"dce": 2.0}),
        ("left-turn-truck", {"btn": 0.1}),
        ("right-turn-pedestrian", {"dce": 2.0}),
        ("right-turn-pedestrian", {"risk": 1e-4}),
        ("right-turn-pedestrian", {"btn": 0.05}),
        ("parked-cars-pedestrian", {"harm": 0.3}),
    ],
)
def test_limits_slow_the_ego_near_blind_spots_in_the_clear_variant(name, limits) -> None:
    base = _run(name + "-clear")
    limited = _run(name + "-clear", **limits)
    assert base.goal_reached and limited.goal_reached
    assert limited.min_velocity < base.min_velocity - 0.05
    # ...and it accelerates back afterwards: the last speed is well above the minimum.
    assert limited.frames[-1].ego.v > limited.min_velocity + 2.0
    # Slowing is local: far from the blind spots it drives as fast as the baseline does.
    assert max(f.ego.v for f in limited.frames) > 0.9 * max(f.ego.v for f in base.frames)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["left-turn-cyclist-clear", "left-turn-truck-clear"])
def test_the_clear_left_turns_reach_the_goal(name: str) -> None:
    run = _run(name)
    assert run.goal_reached and not run.collision
    # The ego slowed for the turn (lateral acceleration) and sped up again.
    assert run.min_velocity < 7.0 < max(f.ego.v for f in run.frames)
