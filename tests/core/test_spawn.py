"""core.spawn: spawn points behind static obstacles, turns and moving obstacles, on the
fixtures of roadkit.py (positions worked out by hand) and by properties."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from roadkit import CAR_L, CAR_W, make_corner, make_crossing, make_street, obstacles

from occluscope.core.sensor import SensorConfig, SensorModel
from occluscope.core.spawn import (
    DEFAULT_AGENTS,
    LaneSamples,
    SpawnConfig,
    SpawnKind,
    SpawnPoints,
    _footprint,
    find_spawn_points,
)
from occluscope.core.types import AgentType, ObstacleSet

FAST = settings(max_examples=30, deadline=None)
PED = DEFAULT_AGENTS[AgentType.PEDESTRIAN]


def spawn(fx, obs=None, ego=None, cfg=None, sensor=None):
    """Spawn points (and the visibility) for the ego at `ego` (default: the fixture's)."""
    cfg = cfg or SpawnConfig()
    sensor = sensor or SensorConfig()
    obs = fx.obstacles if obs is None else obs
    ego = fx.ego_xy if ego is None else np.asarray(ego, float)
    vis = SensorModel(fx.road, sensor).view(ego, fx.ego_heading, obs)
    s, _, _ = fx.ref.to_frenet(ego)
    lanes = LaneSamples.of(fx.road)
    return find_spawn_points(fx.road, fx.ref, lanes, ego, float(s), vis, obs, cfg), vis


def footprints(sp: SpawnPoints) -> list[shapely.Polygon]:
    return [
        _footprint(sp.x[i], sp.y[i], sp.heading[i], DEFAULT_AGENTS[AgentType(int(sp.agent[i]))])
        for i in range(sp.n)
    ]


def of_kind(sp: SpawnPoints, kind: SpawnKind) -> np.ndarray:
    return np.flatnonzero(sp.kind == int(kind))


# --------------------------------------------------------------------------- static


@pytest.mark.parametrize("gap", [0.05, 0.5, 1.0])
def test_pedestrian_behind_the_parked_car_by_hand(street, gap) -> None:
    # The parked car's far end is x = 22.25 (s = x on this path). The pedestrian faces
    # across the road, so it is 0.5 m wide along the path: its centre stands `gap` plus
    # 0.25 m past the car, at s = 22.25 + gap + 0.25. On that perpendicular line the car's
    # shadow starts at the ray from E = (5, 0) through the corner (22.25, -1.85):
    # y_b = -1.85 (s - 5) / 17.25. The pedestrian steps half a pedestrian (0.25 m) into
    # the hidden part: d = y_b - 0.25, walking towards the path (heading +90 deg).
    sp, vis = spawn(street, cfg=SpawnConfig(static_gap=gap))
    i = of_kind(sp, SpawnKind.STATIC)
    assert i.size == 1
    i = int(i[0])
    s = 22.25 + gap + 0.25
    y_b = -1.85 * (s - 5.0) / 17.25
    assert sp.s[i] == pytest.approx(s, abs=1e-9) and sp.x[i] == pytest.approx(s, abs=1e-9)
    assert sp.d[i] == pytest.approx(y_b - 0.25, abs=1e-6)
    assert sp.y[i] == pytest.approx(y_b - 0.25, abs=1e-6)
    assert sp.heading[i] == pytest.approx(np.pi / 2)
    assert sp.cause[i] == 100 and sp.agent[i] == AgentType.PEDESTRIAN and sp.lanelet[i] == -1
    fp = footprints(sp)[i]
    car = street.obstacles.footprints[0]
    # Clear of the car by exactly the gap, on the road, and hidden from the ego.
    assert shapely.distance(fp, car) == pytest.approx(gap, abs=1e-9)
    assert street.road.drivable.covers(fp)
    assert shapely.area(fp - vis.occluded) < 1e-9


def test_static_spawn_points_are_capped_nearest_first(street) -> None:
    # Three parked cars at x = 20, 30, 40 in the parking lane, all seen (in part), at
    # centre distances 15.25, 25.15 and 35.11 m from the ego (5, 0).
    obs = obstacles([(100 + k, 20.0 + 10 * k, -2.75, 0.0, 0.0, CAR_L, CAR_W) for k in range(3)])
    for cap, want in [(0, []), (1, [100]), (2, [100, 101]), (5, [100, 101])]:
        sp, _ = spawn(street, obs, cfg=SpawnConfig(max_static=cap))
        assert sp.cause[of_kind(sp, SpawnKind.STATIC)].tolist() == want
    # Beyond static_range (30 m by default) a car is not considered.
    for reach, want in [(25.1, [100]), (40.0, [100, 101, 102])]:
        sp, _ = spawn(street, obs, cfg=SpawnConfig(max_static=5, static_range=reach))
        assert sp.cause[of_kind(sp, SpawnKind.STATIC)].tolist() == want


def test_no_static_spawn_behind_the_ego(street) -> None:
    # A parked obstacle behind the ego (x in [0.25, 1.75], the ego at x = 10) hides
    # nothing the ego is heading for.
    obs = obstacles([(1, 1.0, -2.75, 0.0, 0.0, 1.5, CAR_W)])
    sp, _ = spawn(street, obs, ego=(10.0, 0.0))
    assert of_kind(sp, SpawnKind.STATIC).size == 0


# --------------------------------------------------------------------------- turn


def test_turn_spawn_at_the_first_hidden_point_of_the_path(corner) -> None:
    # From E = (-30, -1.75) the ray through the inner corner C = (-3.5, 3.5) (direction
    # (26.5, 5.25)) crosses the path's northbound leg x = 1.75 at
    # y* = 3.5 + 5.25 * 5.25 / 26.5 = 4.5401: from there on the path is hidden. The path
    # is searched every 0.5 m, so the spawn point lies within 0.5 m past y*.
    sp, vis = spawn(corner)
    i = of_kind(sp, SpawnKind.TURN)
    assert i.size == 1
    i = int(i[0])
    y_star = 3.5 + 5.25 * 5.25 / 26.5
    assert sp.x[i] == pytest.approx(1.75, abs=0.01)
    assert y_star <= sp.y[i] <= y_star + 0.5 + 0.01
    # On the path, hidden, and the point half a metre before it is still in view.
    s, d, inside = corner.ref.to_frenet(np.array([sp.x[i], sp.y[i]]))
    assert bool(inside) and abs(float(d)) < 1e-6 and float(s) == pytest.approx(sp.s[i])
    assert vis.occluded_boundary.contains(shapely.Point(sp.x[i], sp.y[i]))
    before = corner.ref.to_cartesian(np.array(sp.s[i] - 0.5), np.array(0.0))
    assert vis.visible.contains(shapely.Point(before))
    # Caused by the road's geometry; a pedestrian who comes out of the hidden side (the
    # west, left of the northbound path) walking east, across the path.
    assert sp.cause[i] == -1 and sp.agent[i] == AgentType.PEDESTRIAN
    assert sp.heading[i] == pytest.approx(0.0, abs=0.05)
    # Capped.
    sp0, _ = spawn(corner, cfg=SpawnConfig(max_turn=0))
    assert of_kind(sp0, SpawnKind.TURN).size == 0


def test_no_turn_spawn_when_the_path_is_in_view(street) -> None:
    sp, _ = spawn(street, obs=ObstacleSet.empty())
    assert sp.n == 0


# --------------------------------------------------------------------------- dynamic


def dynamic(sp: SpawnPoints) -> list[tuple[int, int]]:
    i = of_kind(sp, SpawnKind.DYNAMIC)
    return list(zip(sp.cause[i].tolist(), sp.agent[i].tolist(), strict=True))


@pytest.mark.parametrize(
    "agents, cap, want",
    [
        (("bicycle", "car"), 1, [AgentType.BICYCLE]),
        (("car",), 1, [AgentType.CAR]),
        (("car", "bicycle"), 1, [AgentType.CAR]),
        (("bicycle", "car"), 2, [AgentType.BICYCLE, AgentType.CAR]),
        (("bicycle", "car"), 0, []),
    ],
)
def test_phantom_behind_the_car_crossing_the_intersection(crossing, agents, cap, want) -> None:
    # Ego E = (-15, -1.75); the car crosses the box northbound at (1.75, 0), 8 m/s. Its
    # corners span the angles -1.8 .. 14.2 deg from E, so it hides the east arm behind it
    # (x > 2.65, between the rays; some 200 m^2 within range): room for a bicycle (2.0 x
    # 0.9 m, needs 1.7 m^2 hidden) and for a car (4.8 x 2.0 m, needs 9 m^2) on its lanes.
    sp, vis = spawn(crossing, cfg=SpawnConfig(dynamic_agents=agents, max_dynamic=cap))
    assert dynamic(sp) == [(200, int(a)) for a in want]
    shadow = vis.shadow_of(200)
    assert shapely.area(shadow) > 150
    car = crossing.obstacles.footprints[0]
    for i, fp in zip(range(sp.n), footprints(sp), strict=True):
        if sp.kind[i] != SpawnKind.DYNAMIC:
            continue
        p = DEFAULT_AGENTS[AgentType(int(sp.agent[i]))]
        # Hidden behind the car (its required area inside the shadow), clear of it, on
        # the lane it starts on and heading along it.
        assert shapely.area(fp & shadow) >= p.area
        assert not fp.intersects(car)
        ll = crossing.road.lanelets[int(sp.lanelet[i])]
        assert ll.polygon.covers(shapely.Point(sp.x[i], sp.y[i]))
        j = int(np.argmin(np.linalg.norm(ll.center - [sp.x[i], sp.y[i]], axis=1)))
        seg = ll.center[min(j + 1, len(ll.center) - 1)] - ll.center[max(j - 1, 0)]
        assert np.cos(sp.heading[i] - np.arctan2(seg[1], seg[0])) > 0.99
        assert sp.x[i] > 2.65  # beyond the car, seen from the ego


def test_no_phantom_where_the_hidden_area_behind_the_car_is_too_small(crossing) -> None:
    # With a 17.9 m range the car's shadow ends at the range arc, at most
    # x = -15 + 17.9 = 2.9: no deeper than 0.25 m behind its far side x = 2.65, over the
    # ~5.5 m the car spans: under 1.4 m^2, less than a bicycle needs (1.7 m^2).
    sp, vis = spawn(crossing, sensor=SensorConfig(radius=17.9))
    assert 200 in vis.obstacle_ids and shapely.area(vis.shadow_of(200)) < 1.4
    assert dynamic(sp) == []
    # With 19 m: at most 1.35 m deep (x <= 4.0), about 6.5 m^2: less than a car needs
    # (9 m^2), and too short for a bicycle (2 m long) on the east-west lanes through it.
    sp, vis = spawn(crossing, sensor=SensorConfig(radius=19.0))
    assert 1.7 < shapely.area(vis.shadow_of(200)) < 9.0
    assert dynamic(sp) == []


def test_no_phantom_behind_slow_or_far_cars(crossing) -> None:
    slow = obstacles([(200, 1.75, 0.0, np.pi / 2, 0.3, CAR_L, CAR_W, False)])
    sp, _ = spawn(crossing, slow, cfg=SpawnConfig(moving_speed=0.5))
    assert dynamic(sp) == []  # 0.3 m/s is below moving_speed (0.5 m/s)
    # 47 m away: beyond d_max = 40 m (but within the 50 m sensor range).
    sp, _ = spawn(crossing, ego=(-45.0, -1.75))
    assert dynamic(sp) == []
    sp, _ = spawn(crossing, ego=(-45.0, -1.75), cfg=SpawnConfig(dynamic_range=50.0))
    assert dynamic(sp) == [(200, int(AgentType.BICYCLE))]


# --------------------------------------------------------------------------- properties


@cache
def scene(name: str):
    return {"street": make_street, "crossing": make_crossing, "corner": make_corner}[name]()


@st.composite
def situations(draw):
    fx = scene(draw(st.sampled_from(["street", "crossing", "corner"])))
    lid = draw(st.sampled_from(sorted(fx.road.lanelets)))
    ll = fx.road.lanelets[lid]
    k = draw(st.integers(0, len(ll.center) - 2))
    t = ll.center[k + 1] - ll.center[k]
    heading = float(np.arctan2(t[1], t[0]))
    ego = ll.center[k] + draw(st.floats(-1.2, 1.2)) * np.array([-t[1], t[0]]) / np.hypot(*t)
    rows = []
    for j in range(draw(st.integers(0, 5))):
        dx, dy = draw(st.floats(-25, 25)), draw(st.floats(-25, 25))
        if np.hypot(dx, dy) < 4.0:
            dx += 4.0
        rows.append(
            (
                j + 1,
                ego[0] + dx,
                ego[1] + dy,
                draw(st.floats(-np.pi, np.pi)),
                draw(st.sampled_from([0.0, 0.0, 7.0])),
                draw(st.floats(1.0, 6.0)),
                draw(st.floats(0.8, 2.5)),
            )
        )
    caps = draw(st.tuples(st.integers(0, 2), st.integers(0, 2), st.integers(0, 2)))
    return fx, ego, heading, obstacles(rows), caps


@FAST
@given(situation=situations())
def test_spawn_points_are_on_the_road_and_clear_of_obstacles(situation) -> None:
    fx, ego, heading, obs, (n_static, n_turn, n_dyn) = situation
    cfg = SpawnConfig(max_static=n_static, max_turn=n_turn, max_dynamic=n_dyn)
    vis = SensorModel(fx.road).view(ego, heading, obs)
    s, _, _ = fx.ref.to_frenet(ego)
    sp = find_spawn_points(fx.road, fx.ref, LaneSamples.of(fx.road), ego, float(s), vis, obs, cfg)
    counts = [int(np.sum(sp.kind == k)) for k in SpawnKind]
    assert counts[SpawnKind.STATIC] <= n_static
    assert counts[SpawnKind.TURN] <= n_turn
    assert counts[SpawnKind.DYNAMIC] <= n_dyn
    assert np.all(np.diff(sp.kind) >= 0)  # static, turn, dynamic
    fps = np.array(obs.footprints, dtype=object)
    occluded = vis.occluded
    for i, fp in enumerate(footprints(sp)):
        pt = shapely.Point(sp.x[i], sp.y[i])
        assert fx.road.drivable.covers(pt)
        if obs.n:
            assert not np.any(shapely.intersects(fps, fp))
        kind = SpawnKind(int(sp.kind[i]))
        if kind == SpawnKind.DYNAMIC:
            p = DEFAULT_AGENTS[AgentType(int(sp.agent[i]))]
            assert sp.agent[i] in (AgentType.BICYCLE, AgentType.CAR)
            assert sp.lanelet[i] in fx.road.lanelets
            assert shapely.area(fp & vis.shadow_of(int(sp.cause[i]))) >= p.area - 1e-9
        else:
            assert sp.agent[i] == AgentType.PEDESTRIAN and sp.lanelet[i] == -1
            assert shapely.distance(occluded, pt) < 1e-6  # the spawn point is hidden
        if kind == SpawnKind.TURN:
            _, d, _ = fx.ref.to_frenet(np.array([sp.x[i], sp.y[i]]))
            assert abs(float(d)) < 1e-6


def test_spawn_points_container() -> None:
    empty = SpawnPoints.concat([])
    assert empty.n == 0 and empty.labels() == []
    one = SpawnPoints([0], [7], [0], [1.0], [2.0], [0.5], [3.0], [0.1], [-1])
    two = SpawnPoints.concat([one, one])
    assert two.n == 2 and two.cause.tolist() == [7, 7]
    assert two.labels() == ["pedestrian behind static obstacle"] * 2
    with pytest.raises(ValueError):
        SpawnPoints([0, 1], [7], [0], [1.0], [2.0], [0.5], [3.0], [0.1], [-1])
    with pytest.raises(ValueError):
        SpawnConfig(dynamic_agents=("truck",))
    with pytest.raises(ValueError):
        SpawnConfig(max_static=-1)
