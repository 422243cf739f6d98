"""core.observe: the library entry point, end to end on the fixtures of roadkit.py."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from roadkit import CAR_L, CAR_W, obstacles

from occluscope.core.observe import Observation, Observer, OcclusionConfig
from occluscope.core.phantoms import PhantomConfig
from occluscope.core.spawn import Intention, SpawnKind
from occluscope.core.types import AgentType, EgoState, ObstacleSet

STAGES = {"sensor", "spawn", "phantoms"}


def ego_of(fx, v: float = 8.0) -> EgoState:
    return EgoState(float(fx.ego_xy[0]), float(fx.ego_xy[1]), fx.ego_heading, v)


def check(obs: Observation, T: int = 31) -> None:
    """What every observation holds, whatever the scene."""
    assert set(obs.timings) == STAGES
    assert all(np.isfinite(v) and v >= 0 for v in obs.timings.values())
    p = obs.predictions
    assert p.t.shape == (T,) and p.x.shape == (p.n, T)
    # Every trace belongs to a spawn point and has its agent type.
    assert np.all((p.spawn >= 0) & (p.spawn < max(obs.spawn.n, 1)))
    if p.n:
        assert np.all(p.kind == obs.spawn.agent[p.spawn])
        assert np.allclose(p.x[:, 0], obs.spawn.x[p.spawn])
        assert np.allclose(p.y[:, 0], obs.spawn.y[p.spawn])
    assert set(np.unique(p.spawn)) == set(range(obs.spawn.n))


def test_street_with_a_parked_car(street) -> None:
    observer = Observer(street.road, street.ref)
    obs = observer.observe(ego_of(street), street.obstacles)
    check(obs)
    assert obs.ego_s == pytest.approx(5.0) and obs.ego_d == pytest.approx(0.0)
    assert obs.visibility.detected == (100,)
    # One pedestrian behind the car (see test_spawn for its position), walking across.
    assert obs.spawn.kind.tolist() == [SpawnKind.STATIC]
    assert obs.spawn.x[0] == pytest.approx(23.0)
    p = obs.predictions
    assert p.n == 1 and p.kind[0] == AgentType.PEDESTRIAN
    assert p.y[0, -1] - p.y[0, 0] == pytest.approx(1.4 * 3.0)
    # A pure function of its inputs.
    again = observer.observe(ego_of(street), street.obstacles)
    assert np.array_equal(again.predictions.x, p.x) and again.spawn.n == obs.spawn.n
    assert again.visibility.visible.equals(obs.visibility.visible)


def test_empty_obstacle_set(street, corner) -> None:
    obs = Observer(street.road, street.ref).observe(ego_of(street), ObstacleSet.empty())
    check(obs)
    # The straight street hides nothing: no spawn points, no phantoms.
    assert obs.spawn.n == 0 and obs.predictions.n == 0
    assert obs.visibility.occluded.is_empty and obs.visibility.detected == ()
    assert obs.visibility.visible.area == pytest.approx(obs.visibility.in_range.area, abs=1e-3)
    assert obs.intention == Intention.STRAIGHT
    # The corner still hides the crossing street: at 10 m/s (a 40 m look-ahead) the ego
    # turns left there, and a pedestrian stands beside the path behind the corner.
    obs = Observer(corner.road, corner.ref).observe(ego_of(corner, 10.0), ObstacleSet.empty())
    check(obs)
    assert obs.intention == Intention.LEFT_TURN
    assert obs.spawn.kind.tolist() == [SpawnKind.TURN]
    assert obs.predictions.n == 1 and obs.predictions.kind[0] == AgentType.PEDESTRIAN
    # At 8 m/s the 32 m look-ahead holds the arc (it starts 26.5 m ahead) but ends before
    # the path's first hidden point (36 m ahead); at 4 m/s (25 m) it ends before the arc.
    obs = Observer(corner.road, corner.ref).observe(ego_of(corner, 8.0), ObstacleSet.empty())
    assert obs.intention == Intention.LEFT_TURN and obs.spawn.n == 0
    obs = Observer(corner.road, corner.ref).observe(ego_of(corner, 4.0), ObstacleSet.empty())
    assert obs.intention == Intention.STRAIGHT and obs.spawn.n == 0


def test_intersection_with_a_crossing_car(crossing) -> None:
    observer = Observer(crossing.road, crossing.ref)
    obs = observer.observe(ego_of(crossing), crossing.obstacles)
    check(obs)
    kinds = obs.spawn.kind.tolist()
    # The ego goes straight on: the car hides the east arm, a cyclist and a car there (no
    # pedestrian behind a turn, though the car hides the path beyond it).
    assert obs.intention == Intention.STRAIGHT
    assert kinds == [SpawnKind.DYNAMIC, SpawnKind.DYNAMIC]
    assert obs.spawn.agent.tolist() == [AgentType.BICYCLE, AgentType.CAR]
    assert obs.spawn.cause.tolist() == [200, 200]
    i = 0
    bike = obs.predictions.spawn == i
    # One trace per route from the lanelet it starts on; all move at 5 m/s.
    routes = [obs.predictions.route[k] for k in np.flatnonzero(bike)]
    assert len(routes) == len(set(routes)) >= 1
    assert all(r[0] == obs.spawn.lanelet[i] for r in routes)
    assert np.all(obs.predictions.v[bike][np.isfinite(obs.predictions.x[bike])] == 5.0)


def test_right_turn_behind_the_kerb(right_turn) -> None:
    # The inner kerb (radius 1.75 m about (0, -5.25)) hides the southbound street: past
    # the corner, 1 m right of the path (on the kerb side), a pedestrian who walks across.
    observer = Observer(right_turn.road, right_turn.ref)
    obs = observer.observe(ego_of(right_turn), ObstacleSet.empty())
    check(obs)
    assert obs.intention == Intention.RIGHT_TURN
    assert obs.spawn.kind.tolist() == [SpawnKind.TURN]
    x, y = obs.spawn.x[0], obs.spawn.y[0]
    assert x > 0 and y < -1.75
    _, d, inside = right_turn.ref.to_frenet(np.array([x, y]))
    assert bool(inside) and float(d) == pytest.approx(-1.0, abs=1e-6)
    assert obs.visibility.occluded_boundary.contains(shapely.Point(x, y))


def test_detect_then_observe(street) -> None:
    # Ground truth: a car ahead in the ego's lane and a second one right behind it.
    truth = obstacles(
        [(1, 20.0, 0.0, 0.0, 5.0, CAR_L, CAR_W), (2, 35.0, 0.0, 0.0, 5.0, CAR_L, CAR_W)]
    )
    observer = Observer(street.road, street.ref)
    vis, bv, mask = observer.detect(ego_of(street), truth)
    assert mask.tolist() == [True, False] and vis.detected == (1,)
    seen = truth.subset(mask)
    obs = observer.observe(ego_of(street), seen, boundary=bv)
    fresh = observer.observe(ego_of(street), seen)
    check(obs)
    # Reusing the boundary view changes nothing.
    assert obs.visibility.visible.equals(fresh.visibility.visible)
    assert obs.spawn.n == fresh.spawn.n
    assert np.array_equal(obs.spawn.x, fresh.spawn.x)
    # Only the detected car occludes; the hidden one is not an obstacle to the phantoms.
    assert obs.visibility.obstacle_ids.tolist() == [1]


def test_configuration_reaches_every_stage(crossing) -> None:
    cfg = OcclusionConfig(phantoms=PhantomConfig(horizon=1.0, dt=0.2))
    obs = Observer(crossing.road, crossing.ref, cfg).observe(ego_of(crossing), crossing.obstacles)
    check(obs, T=6)
    assert np.allclose(obs.predictions.t, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
