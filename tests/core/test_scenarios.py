"""The bundled scenarios: regenerable files, and the closed-loop behaviour they are built
for (the paper's experiment). Runs use the real files through commonroad-io."""

from __future__ import annotations

import numpy as np
import pytest

from occluscope import scenarios
from occluscope.app.common import load_scenario
from occluscope.core.assess import Thresholds
from occluscope.core.simulation import SimConfig, simulate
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


def _run(name: str, **limits: float):
    return simulate(load_scenario(name), SimConfig(thresholds=Thresholds(**limits)))


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    ["left-turn-cyclist", "left-turn-truck", "right-turn-pedestrian", "parked-cars-pedestrian"],
)
def test_the_baseline_collides_with_the_hidden_road_user(name: str) -> None:
    run = _run(name)
    assert run.collision
    assert run.collision_with == 201  # the hidden road user, not a visible obstacle


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, limits",
    [
        ("left-turn-cyclist", {"risk": 0.01}),
        ("left-turn-cyclist", {"dce": 2.0}),
        ("left-turn-truck", {"risk": 0.01}),
        ("left-turn-truck", {"harm": 0.1}),
        ("left-turn-truck", {"btn": 0.1}),
        ("left-turn-truck", {"dce": 1.0}),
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
@pytest.mark.parametrize(
    "name, limits",
    [
        ("left-turn-cyclist", {"risk": 0.01}),
        ("left-turn-cyclist", {"dce": 2.0}),
        ("left-turn-truck", {"risk": 0.01}),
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
