"""core.spawn: the ego's intention and the spawn points behind static obstacles, turns and
moving obstacles, on the fixtures of roadkit.py (positions worked out by hand) and by
properties."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from roadkit import (
    CAR_L,
    CAR_W,
    LANE,
    build_street,
    make_corner,
    make_crossing,
    make_right_turn,
    make_street,
    obstacles,
)

from occluscope.core.roads import arc, connect, make_lanelet, road_map, straight
from occluscope.core.route import ReferencePath
from occluscope.core.sensor import SensorConfig, SensorModel
from occluscope.core.shapes import wrap_angle
from occluscope.core.spawn import (
    DEFAULT_AGENTS,
    Intention,
    SpawnConfig,
    SpawnKind,
    SpawnMap,
    SpawnPoints,
    _footprint,
    ego_intention,
    find_spawn_points,
    relevant_lanelets,
)
from occluscope.core.types import AgentType, ObstacleSet

FAST = settings(max_examples=30, deadline=None)
PED = DEFAULT_AGENTS[AgentType.PEDESTRIAN]


_MAPS: dict[tuple[int, SpawnConfig], SpawnMap] = {}


def spawn_map(fx, cfg: SpawnConfig) -> SpawnMap:
    """The fixture's spawn map (memoised: the fixtures live for the session)."""
    key = (id(fx), cfg)
    if key not in _MAPS:
        _MAPS[key] = SpawnMap.of(fx.road, fx.ref, cfg)
    return _MAPS[key]


def spawn(fx, obs=None, ego=None, cfg=None, sensor=None, speed=0.0, intention=None):
    """Spawn points (and the visibility) for the ego at `ego` (default: the fixture's)."""
    cfg = cfg or SpawnConfig()
    sensor = sensor or SensorConfig()
    obs = fx.obstacles if obs is None else obs
    ego = fx.ego_xy if ego is None else np.asarray(ego, float)
    vis = SensorModel(fx.road, sensor).view(ego, fx.ego_heading, obs)
    s, _, _ = fx.ref.to_frenet(ego)
    sp = find_spawn_points(
        spawn_map(fx, cfg), ego, float(s), vis, obs, cfg, speed=speed, intention=intention
    )
    return sp, vis


def footprints(sp: SpawnPoints) -> list[shapely.Polygon]:
    return [
        _footprint(sp.x[i], sp.y[i], sp.heading[i], DEFAULT_AGENTS[AgentType(int(sp.agent[i]))])
        for i in range(sp.n)
    ]


def of_kind(sp: SpawnPoints, kind: SpawnKind) -> np.ndarray:
    return np.flatnonzero(sp.kind == int(kind))


# --------------------------------------------------------------------------- intention


def path(*pieces) -> ReferencePath:
    return ReferencePath.from_polyline(np.vstack(pieces))


def test_intention_from_the_curvature_ahead() -> None:
    # 40 m straight along +x, then a quarter circle of radius R, then 40 m on. The arc
    # starts at s = 40; the smoothed curvature reaches 1 / R inside it.
    def bend(radius: float, angle: float) -> ReferencePath:
        a = arc((40.0, 0.0), 0.0, radius, angle)
        h = angle
        return path(straight((0.0, 0.0), 0.0, 40.0), a[1:], straight(tuple(a[-1]), h, 40.0)[1:])

    left8, right8 = bend(8.0, np.pi / 2), bend(8.0, -np.pi / 2)
    left12 = bend(12.0, np.pi / 2)  # 0.083 1/m: under the 0.1 1/m threshold
    # From s = 0 a 25 m look-ahead ends 15 m before the arc: straight on; 45 m reach it.
    for ref in (left8, right8, left12):
        assert ego_intention(ref, 0.0, 25.0) == Intention.STRAIGHT
    assert ego_intention(left8, 0.0, 45.0) == Intention.LEFT_TURN
    assert ego_intention(right8, 0.0, 45.0) == Intention.RIGHT_TURN
    assert ego_intention(left12, 0.0, 45.0) == Intention.STRAIGHT
    assert ego_intention(left12, 0.0, 45.0, curvature=0.05) == Intention.LEFT_TURN
    # Inside the arc, and past it once the look-ahead no longer holds any of it.
    assert ego_intention(left8, 45.0, 1.0) == Intention.LEFT_TURN
    assert ego_intention(left8, 40.0 + 8.0 * np.pi / 2 + 5.0, 25.0) == Intention.STRAIGHT
    # Left before right: an S-bend ahead is a left turn.
    a = arc((40.0, 0.0), 0.0, 8.0, np.pi / 2)
    b = arc(tuple(a[-1]), np.pi / 2, 8.0, -np.pi / 2)
    s_bend = path(straight((0.0, 0.0), 0.0, 40.0), a[1:], b[1:], straight(tuple(b[-1]), 0, 20)[1:])
    assert ego_intention(s_bend, 30.0, 40.0) == Intention.LEFT_TURN
    assert Intention.LEFT_TURN.label == "left_turn" and Intention.STRAIGHT.text == "going straight"


def test_look_ahead_grows_with_speed() -> None:
    cfg = SpawnConfig()
    assert cfg.look_ahead(0.0) == 25.0 and cfg.look_ahead(5.0) == 25.0
    assert cfg.look_ahead(10.0) == pytest.approx(40.0)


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
    # Behind static obstacles whatever the ego is about to do.
    for intention in Intention:
        again, _ = spawn(street, cfg=SpawnConfig(static_gap=gap), intention=intention)
        assert again.kind.tolist() == [SpawnKind.STATIC] and again.x[0] == sp.x[i]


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


def test_no_static_spawn_beside_the_ego(street) -> None:
    """A blind spot beside the ego is one it is already passing: the parked car's far end
    at x = 22.25 puts the pedestrian at s = 23 (gap 0.5), 2 m ahead of an ego at x = 21,
    less than half the ego's length (2.25 m); from x = 19 it is 4 m ahead."""
    sp, _ = spawn(street, ego=(21.0, 0.0))
    assert of_kind(sp, SpawnKind.STATIC).size == 0
    sp, _ = spawn(street, ego=(19.0, 0.0))
    assert of_kind(sp, SpawnKind.STATIC).size == 1
    sp, _ = spawn(street, ego=(21.0, 0.0), cfg=SpawnConfig(static_ahead=0.0))
    assert of_kind(sp, SpawnKind.STATIC).size == 1


def test_a_blind_spot_too_small_for_a_whole_pedestrian_holds_none(street) -> None:
    """The detection rule sees a road user once any part of it is within 1 cm of the
    visible area, so a phantom must fit wholly out of sight. A hidden pocket 1 m deep
    across the path but only 0.4 m along it is crossed by the line at s = 30 over 1 m,
    yet cannot hold a pedestrian that is 0.5 m wide along the path."""
    from occluscope.core.spawn import DEFAULT_AGENTS, _hidden_spot

    ped = DEFAULT_AGENTS[AgentType.PEDESTRIAN]
    ref = street.ref
    pd = np.array([-2.0, -3.0])  # the hidden piece of the line, nearer end first
    pocket = shapely.box(29.8, -3.0, 30.2, -2.0)
    roomy = shapely.box(29.0, -3.0, 31.0, -2.0)
    cfg = SpawnConfig()
    assert _hidden_spot(ref, 30.0, pd, -1.0, np.pi / 2, ped, pocket, cfg) is None
    d = _hidden_spot(ref, 30.0, pd, -1.0, np.pi / 2, ped, roomy, cfg)
    # the first offset (from half a pedestrian in) where all of it is 1 cm inside
    assert d == pytest.approx(-2.25, abs=1e-9)
    loose = _hidden_spot(
        ref, 30.0, pd, -1.0, np.pi / 2, ped, pocket, SpawnConfig(static_hidden=False)
    )
    assert loose == pytest.approx(-2.25)


# --------------------------------------------------------------------------- turn


def test_pedestrian_behind_the_left_turn_beside_the_path(corner) -> None:
    # From E = (-30, -1.75) the ray through the inner corner C = (-3.5, 3.5) (direction
    # (26.5, 5.25)) crosses the path's northbound leg x = 1.75 at y* = 3.5 + 5.25 * 5.25 /
    # 26.5 = 4.540: from there on the path is hidden. At 10 m/s the look-ahead is 40 m
    # (s 30..70) and holds the 5.25 m left arc (curvature 0.19 1/m): a left turn. The path
    # is searched every 0.5 m from the ego on, so the first hidden point lies within
    # 0.5 m past y*. The pedestrian stands 4 m left of the path (west of it), at
    # x = 1.75 - 4 = -2.25 on the southbound lanelet 4; the ray passes x = -2.25 at
    # y = 3.748, so a disc of 0.5 m around the pedestrian clears the visible area once
    # y >= 3.748 + 0.5 / cos(11.2 deg) = 4.257: no push. The southbound lanelet runs at
    # 90 deg to the ego's eastbound one (not the ego's way): a pedestrian behind the turn,
    # walking east, towards and across the path.
    sp, vis = spawn(corner, speed=10.0)
    assert sp.kind.tolist() == [SpawnKind.TURN]
    y_star = 3.5 + 5.25 * 5.25 / 26.5
    assert sp.x[0] == pytest.approx(-2.25, abs=0.01)
    assert y_star <= sp.y[0] <= y_star + 0.5 + 0.01
    assert sp.d[0] == pytest.approx(4.0) and sp.s[0] == pytest.approx(66.0)
    x, y = corner.ref.to_cartesian(np.array(sp.s[0]), np.array(4.0))
    assert (sp.x[0], sp.y[0]) == pytest.approx((float(x), float(y)), abs=1e-9)
    before = corner.ref.to_cartesian(np.array(sp.s[0] - 0.5), np.array(0.0))
    assert vis.visible.contains(shapely.Point(before))  # the path point before is in view
    pt = shapely.Point(sp.x[0], sp.y[0])
    assert shapely.distance(vis.visible, pt) >= 0.5
    assert vis.occluded_boundary.contains(pt)
    assert sp.cause[0] == -1 and sp.agent[0] == AgentType.PEDESTRIAN and sp.lanelet[0] == -1
    assert sp.heading[0] == pytest.approx(0.0, abs=0.05)
    # Capped; and at 8 m/s (32 m) the look-ahead ends before the first hidden point
    # (s = 66): nothing.
    sp0, _ = spawn(corner, speed=10.0, cfg=SpawnConfig(max_turn=0))
    assert sp0.n == 0
    slow, _ = spawn(corner, speed=8.0)
    assert slow.n == 0


def test_pedestrian_pushed_along_the_path_until_out_of_sight(corner) -> None:
    # As above, but on the path (lateral offset 0): at x = 1.75 the ray is at y* = 4.540,
    # and the pedestrian is pushed on by 0.5 m steps while the disc of 0.5 m around it
    # reaches the visible area below the ray: until its distance to the ray, (y - y(x))
    # cos(11.2 deg), is at least 0.5.
    cfg = SpawnConfig(turn_lateral=(0.0, 0.0))
    sp, vis = spawn(corner, speed=10.0, cfg=cfg)
    assert sp.kind.tolist() == [SpawnKind.TURN]
    slope = 5.25 / 26.5

    def ray_distance(x: float, y: float) -> float:
        return (y - (3.5 + slope * (x + 3.5))) / np.hypot(1.0, slope)

    first = 66.0  # the first hidden point of the path, as above
    assert sp.s[0] > first and (sp.s[0] - first) % 0.5 == pytest.approx(0.0, abs=1e-9)
    assert ray_distance(sp.x[0], sp.y[0]) >= 0.5
    xb, yb = corner.ref.to_cartesian(np.array(sp.s[0] - 0.5), np.array(0.0))
    assert ray_distance(float(xb), float(yb)) < 0.5  # one push less would still be seen
    assert shapely.distance(vis.visible, shapely.Point(sp.x[0], sp.y[0])) >= 0.5
    assert sp.x[0] == pytest.approx(1.75, abs=0.01)


def test_no_turn_spawn_when_going_straight(street, crossing, corner) -> None:
    # The straight street hides nothing; the car ahead of the ego hides the path, but the
    # ego goes straight on: only the static search runs (the car is not static).
    car_ahead = obstacles([(1, 20.0, 0.0, 0.0, 5.0, CAR_L, CAR_W)])
    for fx, obs in ((street, ObstacleSet.empty()), (street, car_ahead), (crossing, None)):
        sp, _ = spawn(fx, obs, speed=8.0)
        assert of_kind(sp, SpawnKind.TURN).size == 0
    # The corner's path is hidden behind the corner, but told the ego goes straight on.
    sp, _ = spawn(corner, speed=10.0, intention=Intention.STRAIGHT)
    assert sp.n == 0


def test_no_turn_spawn_where_the_road_runs_the_ego_way(street) -> None:
    # Told the ego turns right, on the straight street with a car 15 m ahead in its lane
    # (x in [17.75, 22.25], |y| <= 0.9): the path is hidden from x = 22.25 on, the first
    # path point searched there is x = 22.5. The pedestrian stands 1 m right of the path,
    # y = -1, pushed on while within 0.5 m of the visible area below the shadow's edge
    # y = -0.9 (x - 5) / 12.75: until 0.9 (x - 5) / 12.75 - 1 >= 0.5 * 1.0025, x >= 26.27,
    # i.e. x = 26.5. There the lanelet (the ego's own) runs the ego's way: not behind a
    # turn, rejected. Without the 45 degree rule it would stand there, walking north.
    car = obstacles([(1, 20.0, 0.0, 0.0, 5.0, CAR_L, CAR_W)])
    sp, _ = spawn(street, car, intention=Intention.RIGHT_TURN)
    assert of_kind(sp, SpawnKind.TURN).size == 0
    sp, vis = spawn(street, car, intention=Intention.RIGHT_TURN, cfg=SpawnConfig(turn_min_angle=0))
    i = of_kind(sp, SpawnKind.TURN)
    assert i.size == 1
    i = int(i[0])
    assert (sp.x[i], sp.y[i]) == pytest.approx((26.5, -1.0), abs=1e-9)
    assert sp.heading[i] == pytest.approx(np.pi / 2) and sp.cause[i] == 1
    assert (
        shapely.distance(vis.visible, shapely.Point(26.0, -1.0))
        < 0.5
        <= shapely.distance(vis.visible, shapely.Point(26.5, -1.0))
    )


def test_no_turn_spawn_right_in_front_of_the_ego(street) -> None:
    # A 1 m box 2.5 m ahead of the ego (x in [7, 8]) hides the path from x = 8 on, 3 m
    # ahead of the ego: the first path point searched there is x = 8.0 (s = ego s + 3):
    # still allowed. A box 1.5 m ahead (x in [6, 7]) hides it from 2 m on: nothing, even
    # though the point further on might qualify.
    cfg = SpawnConfig(turn_min_angle=0.0)
    near = obstacles([(1, 6.5, 0.0, 0.0, 5.0, 1.0, 1.0)])
    sp, _ = spawn(street, near, intention=Intention.RIGHT_TURN, cfg=cfg)
    assert of_kind(sp, SpawnKind.TURN).size == 0
    farther = obstacles([(1, 7.5, 0.0, 0.0, 5.0, 1.0, 1.0)])
    sp, _ = spawn(street, farther, intention=Intention.RIGHT_TURN, cfg=cfg)
    assert of_kind(sp, SpawnKind.TURN).size == 1
    sp, _ = spawn(
        street,
        near,
        intention=Intention.RIGHT_TURN,
        cfg=SpawnConfig(turn_min_angle=0.0, turn_min_ahead=1.5),
    )
    assert of_kind(sp, SpawnKind.TURN).size == 1


def test_pedestrian_behind_the_right_turn_on_the_kerb_side(right_turn) -> None:
    # The inner kerb (radius 1.75 m about (0, -5.25)) hides the road beyond it; the ego,
    # 20 m before the 3.5 m right arc, turns right. The pedestrian stands 1 m right of the
    # path (on the kerb side), hidden, on the arc's lanelet where it runs at more than 45
    # degrees to the ego's eastbound lanelet, and walks left: towards and across the path.
    sp, vis = spawn(right_turn, speed=7.0)
    assert sp.kind.tolist() == [SpawnKind.TURN]
    s, d, inside = right_turn.ref.to_frenet(np.array([sp.x[0], sp.y[0]]))
    assert bool(inside) and float(d) == pytest.approx(-1.0, abs=1e-6)
    assert sp.x[0] > 0 and sp.y[0] < -1.75
    pt = shapely.Point(sp.x[0], sp.y[0])
    assert shapely.distance(vis.visible, pt) >= 0.5 and vis.occluded_boundary.contains(pt)
    _, _, h, _, _ = right_turn.ref.sample(np.array(float(s)))
    assert float(wrap_angle(sp.heading[0] - (float(h) + np.pi / 2))) == pytest.approx(0.0)
    assert abs(float(wrap_angle(float(h)))) > np.radians(45)


# --------------------------------------------------------------------------- dynamic


def dynamic(sp: SpawnPoints) -> list[tuple[int, int]]:
    i = of_kind(sp, SpawnKind.DYNAMIC)
    return list(zip(sp.cause[i].tolist(), sp.agent[i].tolist(), strict=True))


def test_relevant_lanelets_of_the_crossing(crossing) -> None:
    # The path runs along the west approach 1, straight across the box (3) and out east
    # (22), over the box's connectors 4 and 5 where they start beside 3, and across the
    # connectors that cross it: the south arm's straight 13 and left turn 15 (and right
    # turn 14 into the east exit), the north arm's 31, 33 and 35, the east arm's left
    # turn 25. Relevant too: the lanes leading into those (1, 11, 21, 31).
    rel = relevant_lanelets(crossing.road, crossing.ref, 30.0)
    assert rel == {1, 3, 4, 5, 11, 13, 14, 15, 21, 22, 25, 31, 33, 35}
    # Exits other than the ego's are not (12, 32, 2): nothing on them reaches the path.
    assert not rel & {2, 12, 32}


def test_relevant_lanelets_up_a_chain() -> None:
    # The street's lanelets plus a side road crossing it at x = 50, northbound, in three
    # pieces: 10 (y -40..-10), 11 (y -10..-5) and 12 (y -5..10) across the street. The
    # path (the street's lanelet 1) runs over 12; 11 leads into it directly (0 m), 10
    # through 11 (5 m of driving). 2 and 3, the other lane and the parking lane, do not
    # touch the path.
    lls = dict(build_street().lanelets)
    for lid, y0, length in ((10, -40.0, 30.0), (11, -10.0, 5.0), (12, -5.0, 15.0)):
        lls[lid] = make_lanelet(lid, straight((50.0, y0), np.pi / 2, length), LANE)
    connect(lls, [(10, 11), (11, 12)])
    road = road_map(lls)
    ref = ReferencePath.from_polyline(road.lanelets[1].center)
    assert relevant_lanelets(road, ref, 5.0) == {1, 10, 11, 12}
    assert relevant_lanelets(road, ref, 4.9) == {1, 11, 12}


@pytest.mark.parametrize(
    "agents, want",
    [
        (("bicycle", "car"), [AgentType.BICYCLE, AgentType.CAR]),
        (("car",), [AgentType.CAR]),
        (("car", "bicycle"), [AgentType.CAR, AgentType.BICYCLE]),
        (("bicycle",), [AgentType.BICYCLE]),
    ],
)
def test_car_and_bicycle_behind_the_car_crossing_the_intersection(crossing, agents, want) -> None:
    # Ego E = (-15, -1.75); the car crosses the box northbound at (1.75, 0), 8 m/s, 16.8 m
    # away, 16.75 m ahead along the path and 1.75 m beside it, on the south arm's straight
    # connector (relevant: it crosses the path). Its corners span the angles -1.8 .. 14.2
    # deg from E, so it hides the east arm behind it (x > 2.65, between the rays; some
    # 200 m^2 within range), behind it from the ego, not in front of it. Both lanes of the
    # east arm run at 90 deg to the car (not against it): a car (4.8 x 2.0 m, 9 m^2 of it
    # hidden) and a bicycle (2.0 x 0.9 m, 1.7 m^2) fit around the centroid there.
    sp, vis = spawn(crossing, cfg=SpawnConfig(dynamic_agents=agents))
    assert dynamic(sp) == [(200, int(a)) for a in want]
    shadow = vis.shadow_of(200)
    assert shapely.area(shadow) > 150
    occluded = vis.occluded
    car = crossing.obstacles.footprints[0]
    rel = relevant_lanelets(crossing.road, crossing.ref, 30.0)
    sm = spawn_map(crossing, SpawnConfig())
    lanes = sm.lanes
    for i, fp in zip(range(sp.n), footprints(sp), strict=True):
        p = DEFAULT_AGENTS[AgentType(int(sp.agent[i]))]
        # Hidden (its required area in the occluded area), clear of the car, on a relevant
        # lane it starts on and heading along it.
        assert shapely.area(fp & occluded) >= p.area
        assert not fp.intersects(car)
        assert int(sp.lanelet[i]) in rel and int(sp.lanelet[i]) in (21, 22)
        ll = crossing.road.lanelets[int(sp.lanelet[i])]
        assert ll.polygon.covers(shapely.Point(sp.x[i], sp.y[i]))
        j = int(np.argmin(np.linalg.norm(ll.center - [sp.x[i], sp.y[i]], axis=1)))
        seg = ll.center[min(j + 1, len(ll.center) - 1)] - ll.center[max(j - 1, 0)]
        assert np.cos(sp.heading[i] - np.arctan2(seg[1], seg[0])) > 0.99
        assert sp.x[i] > 2.65  # beyond the car, seen from the ego
        assert shadow.contains(shapely.Point(sp.x[i], sp.y[i]))
        # Around the centroid of the hidden road on the lanes a phantom may take (relevant
        # ones not running against the car, north: the east arm's 21 and 22 and the box's
        # eastbound 3 and 14; not 25 and 35, which turn south there): no lane position
        # nearer to it holds the box as well.
        lids = (3, 14, 21, 22)
        area = shadow & shapely.union_all([crossing.road.lanelets[k].polygon for k in lids])
        c = area.centroid
        mine = np.hypot(sp.x[i] - c.x, sp.y[i] - c.y)
        on = np.isin(lanes.lanelet, lids)
        nearer = np.flatnonzero(
            on & (np.hypot(lanes.xy[:, 0] - c.x, lanes.xy[:, 1] - c.y) < mine - 1e-9)
        )
        for q in nearer:
            box = _footprint(lanes.xy[q, 0], lanes.xy[q, 1], lanes.heading[q], p)
            assert shapely.area(box & occluded) < p.area or not shadow.contains(
                shapely.Point(lanes.xy[q])
            )


def test_the_cap_counts_occluders(crossing) -> None:
    # A second car crossing the box southbound at (-1.75, 2.5), 8 m/s, nearer to the ego
    # (13.9 m against 16.8 m; it hides part of the first one). Behind it the box's left
    # turn from the east (25) and the east arm's westbound lane run within 90 deg of its
    # heading. With a cap of 1 the phantoms stand behind it only, both types; with 2 behind
    # both cars.
    rows = [
        (200, 1.75, 0.0, np.pi / 2, 8.0, CAR_L, CAR_W),
        (202, -1.75, 2.5, -np.pi / 2, 8.0, CAR_L, CAR_W),
    ]
    two = obstacles(rows)
    bike, car = int(AgentType.BICYCLE), int(AgentType.CAR)
    sp, _ = spawn(crossing, two, cfg=SpawnConfig(max_dynamic=1))
    assert dynamic(sp) == [(202, bike), (202, car)]
    sp2, _ = spawn(crossing, two, cfg=SpawnConfig(max_dynamic=2))
    assert dynamic(sp2) == [(202, bike), (202, car), (200, bike), (200, car)]
    sp0, _ = spawn(crossing, two, cfg=SpawnConfig(max_dynamic=0))
    assert dynamic(sp0) == []


def test_only_a_bicycle_where_the_shadow_is_too_narrow_for_a_car(crossing) -> None:
    # An oncoming car on the east approach (lanelet 21, centre y = 1.75) at (12, 1.75)
    # heading west, 27.3 m from the ego (-15, -1.75). Its shadow's lower edge is the ray
    # through its corner (14.25, 0.85): y = -1.75 + 0.0889 (x + 15), above y = 0.75 (the
    # lower side of a car on lanelet 21) everywhere behind it, so no car fits; a bicycle
    # (y in [1.3, 2.2]) does where the ray is below 1.3 (x < 19.3, give or take the 0.1
    # m^2 of slack), behind the car (x - 1 >= 14.25). The eastbound lane beside it runs
    # against the car: no phantom there.
    onc = obstacles([(300, 12.0, 1.75, np.pi, 8.0, CAR_L, CAR_W)])
    sp, _ = spawn(crossing, onc)
    assert dynamic(sp) == [(300, int(AgentType.BICYCLE))]
    i = int(of_kind(sp, SpawnKind.DYNAMIC)[0])
    assert sp.lanelet[i] == 21 and sp.y[i] == pytest.approx(1.75)
    assert 15.25 <= sp.x[i] <= 20.0 and sp.heading[i] == pytest.approx(np.pi)
    # Any direction allowed: the eastbound lane beside it counts as well.
    sp, _ = spawn(crossing, onc, cfg=SpawnConfig(dynamic_heading=180.0))
    assert (300, int(AgentType.BICYCLE)) in dynamic(sp)


def test_no_phantom_where_the_hidden_area_behind_the_car_is_too_small(crossing) -> None:
    # With a 17.9 m range the car's shadow ends at the range arc, at most
    # x = -15 + 17.9 = 2.9: no deeper than 0.25 m behind its far side x = 2.65, over the
    # ~5.5 m the car spans: under 1.4 m^2, less than a bicycle needs (1.7 m^2).
    sp, vis = spawn(crossing, sensor=SensorConfig(radius=17.9))
    assert 200 in vis.obstacle_ids and shapely.area(vis.shadow_of(200)) < 1.4
    assert dynamic(sp) == []


@pytest.mark.parametrize(
    "row, why",
    [
        ((200, 1.75, 0.0, np.pi / 2, 0.3, CAR_L, CAR_W, False), "slow"),
        ((200, -9.0, 1.75, np.pi, 8.0, CAR_L, CAR_W, False), "not relevant"),
        ((200, -14.0, 1.75, np.pi, 8.0, CAR_L, CAR_W, False), "beside the ego"),
        ((200, 5.0, -1.75, 0.0, 8.0, CAR_L, CAR_W, False), "hides what lies ahead of it"),
    ],
)
def test_no_phantom_behind(crossing, row, why) -> None:
    # slow: 0.3 m/s is below moving_speed (0.5 m/s here). Not relevant: leaving on the
    # west exit (2), 7.0 m away, 6 m ahead and 3.5 m beside the path, but nothing on it
    # reaches the path. Beside the ego: oncoming on its left, 1 m ahead along the path
    # (less than 3 m). Hides what lies ahead of it: a car 20 m ahead in the ego's lane,
    # driving the ego's way; its shadow lies in front of it.
    cfg = SpawnConfig(moving_speed=0.5) if why == "slow" else SpawnConfig()
    sp, vis = spawn(crossing, obstacles([row]), cfg=cfg)
    assert dynamic(sp) == []
    assert vis.shadow_of(200).area > 5.0  # it does hide something


def test_no_phantom_behind_far_cars_pedestrians_bicycles_or_when_turning_right(crossing) -> None:
    # 47 m away: beyond d_max = 30 m (but within the 50 m sensor range).
    sp, _ = spawn(crossing, ego=(-45.0, -1.75))
    assert dynamic(sp) == []
    sp, _ = spawn(crossing, ego=(-45.0, -1.75), cfg=SpawnConfig(dynamic_range=50.0))
    assert (200, int(AgentType.BICYCLE)) in dynamic(sp)
    # The same crossing road user as a truck occludes; as a cyclist or a pedestrian not.
    base = crossing.obstacles
    for kind, hides in [
        (AgentType.TRUCK, True),
        (AgentType.BICYCLE, False),
        (AgentType.PEDESTRIAN, False),
    ]:
        obs = ObstacleSet.from_arrays(
            base.ids, base.x, base.y, base.heading, base.v, CAR_L, CAR_W, kind=[int(kind)]
        )
        sp, _ = spawn(crossing, obs)
        assert bool(dynamic(sp)) == hides, kind
    # Turning right: no phantoms behind moving obstacles; going straight or left: yes.
    for intention, hides in [
        (Intention.RIGHT_TURN, False),
        (Intention.LEFT_TURN, True),
        (Intention.STRAIGHT, True),
    ]:
        sp, _ = spawn(crossing, intention=intention)
        assert bool(dynamic(sp)) == hides


# --------------------------------------------------------------------------- properties


@cache
def scene(name: str):
    return {
        "street": make_street,
        "crossing": make_crossing,
        "corner": make_corner,
        "right_turn": make_right_turn,
    }[name]()


@st.composite
def situations(draw):
    fx = scene(draw(st.sampled_from(["street", "crossing", "corner", "right_turn"])))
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
                draw(st.floats(1.0, 9.0)),
                draw(st.floats(0.8, 2.5)),
            )
        )
    caps = draw(st.tuples(st.integers(0, 2), st.integers(0, 2), st.integers(0, 2)))
    speed = draw(st.floats(0.0, 14.0))
    return fx, ego, heading, obstacles(rows), caps, speed


@FAST
@given(situation=situations())
def test_spawn_points_are_hidden_on_the_road_and_clear_of_obstacles(situation) -> None:
    fx, ego, heading, obs, (n_static, n_turn, n_dyn), speed = situation
    cfg = SpawnConfig(max_static=n_static, max_turn=n_turn, max_dynamic=n_dyn)
    vis = SensorModel(fx.road).view(ego, heading, obs)
    s, _, _ = fx.ref.to_frenet(ego)
    sm = spawn_map(fx, cfg)
    sp = find_spawn_points(sm, ego, float(s), vis, obs, cfg, speed=speed)
    intention = ego_intention(fx.ref, float(s), cfg.look_ahead(speed))
    counts = [int(np.sum(sp.kind == k)) for k in SpawnKind]
    assert counts[SpawnKind.STATIC] <= n_static
    assert counts[SpawnKind.TURN] <= min(n_turn, 1)
    assert len(set(sp.cause[sp.kind == SpawnKind.DYNAMIC].tolist())) <= n_dyn
    assert np.all(np.diff(sp.kind) >= 0)  # static, turn, dynamic
    # Behind a turn only when turning; behind moving obstacles not when turning right.
    if intention == Intention.STRAIGHT:
        assert counts[SpawnKind.TURN] == 0
    if intention == Intention.RIGHT_TURN:
        assert counts[SpawnKind.DYNAMIC] == 0
    fps = np.array(obs.footprints, dtype=object)
    occluded = vis.occluded
    for i, fp in enumerate(footprints(sp)):
        pt = shapely.Point(sp.x[i], sp.y[i])
        assert fx.road.drivable.covers(pt)
        assert not vis.visible.contains(pt)
        if obs.n:
            assert not np.any(shapely.intersects(fps, fp))
        kind = SpawnKind(int(sp.kind[i]))
        if kind == SpawnKind.DYNAMIC:
            p = DEFAULT_AGENTS[AgentType(int(sp.agent[i]))]
            assert sp.agent[i] in (AgentType.BICYCLE, AgentType.CAR)
            assert int(sp.lanelet[i]) in sm.relevant
            # The phantom's box lies in the occluded area (all but a sliver of it).
            assert shapely.area(fp & occluded) >= p.area - 1e-9
            # Behind a vehicle near the ego, ahead of it along the path, on a lane that does
            # not run against the vehicle.
            j = int(np.flatnonzero(obs.ids == sp.cause[i])[0])
            assert obs.kind[j] == AgentType.CAR and not obs.static[j]
            assert np.hypot(obs.x[j] - ego[0], obs.y[j] - ego[1]) <= cfg.dynamic_range
            so, _, _ = fx.ref.to_frenet(np.array([obs.x[j], obs.y[j]]))
            assert float(so) - float(s) >= cfg.dynamic_min_ahead
            assert np.cos(sp.heading[i] - obs.heading[j]) >= -1e-6
        else:
            assert sp.agent[i] == AgentType.PEDESTRIAN and sp.lanelet[i] == -1
        if kind == SpawnKind.STATIC:
            assert shapely.distance(occluded, pt) < 1e-6  # the spawn point is hidden
        if kind == SpawnKind.TURN:
            # Out of sight: occluded, or pushed on past the sensor's range.
            beyond = shapely.distance(vis.in_range, pt) > 0 or np.hypot(*(ego - [pt.x, pt.y])) > 49
            assert shapely.distance(occluded, pt) < 1e-6 or beyond
            assert shapely.distance(vis.visible, pt) >= cfg.turn_clearance - 1e-9
            if obs.n:
                assert np.all(shapely.distance(fps, pt) >= cfg.turn_clearance - 1e-9)
            _, d, _ = fx.ref.to_frenet(np.array([sp.x[i], sp.y[i]]))
            assert float(s) + 3.0 <= sp.s[i] <= float(s) + cfg.look_ahead(speed) + 1e-9
            side = 0 if intention == Intention.LEFT_TURN else 1
            assert float(d) == pytest.approx(cfg.turn_lateral[side], abs=1e-6)


@st.composite
def traffic(draw):
    """The crossing with the ego on its west approach and 1-3 vehicles (cars or trucks)
    driving along lanes near it, each placed on a lane's centre line."""
    fx = scene("crossing")
    ego = np.array([draw(st.floats(-40.0, -8.0)), -1.75])
    sm = spawn_map(fx, SpawnConfig())
    lanes = sm.lanes
    near = np.flatnonzero(np.hypot(*(lanes.xy - ego).T) < 30.0)
    rows = []
    for j in range(draw(st.integers(1, 3))):
        q = int(draw(st.sampled_from(near.tolist())))
        if np.hypot(*(lanes.xy[q] - ego)) < 6.0:
            continue
        truck = draw(st.booleans())
        rows.append(
            (
                j + 1,
                lanes.xy[q, 0],
                lanes.xy[q, 1],
                lanes.heading[q],
                draw(st.floats(0.0, 10.0)),
                9.0 if truck else 4.5,
                2.5 if truck else 1.8,
                False,
            )
        )
    return fx, ego, obstacles(rows), draw(st.integers(1, 3))


@FAST
@given(case=traffic())
def test_phantoms_behind_moving_vehicles_lie_hidden_on_relevant_lanes(case) -> None:
    fx, ego, obs, cap = case
    cfg = SpawnConfig(max_dynamic=cap)
    vis = SensorModel(fx.road).view(ego, 0.0, obs)
    s, _, _ = fx.ref.to_frenet(ego)
    sm = spawn_map(fx, cfg)
    sp = find_spawn_points(sm, ego, float(s), vis, obs, cfg, intention=Intention.STRAIGHT)
    i = of_kind(sp, SpawnKind.DYNAMIC)
    causes = sp.cause[i]
    assert len(set(causes.tolist())) <= cap
    occluded = vis.occluded
    fps = np.array(obs.footprints, dtype=object)
    for k in i:
        p = DEFAULT_AGENTS[AgentType(int(sp.agent[k]))]
        fp = footprints(sp)[k]
        # One phantom per type and occluder; its box in the occluded area, clear of every
        # obstacle, centred on the road on a relevant lane that does not run against the
        # occluder, which is near the ego and ahead of it.
        assert np.sum((causes == sp.cause[k]) & (sp.agent[i] == sp.agent[k])) == 1
        assert shapely.area(fp & occluded) >= p.area - 1e-9
        assert not np.any(shapely.intersects(fps, fp))
        assert fx.road.drivable.covers(shapely.Point(sp.x[k], sp.y[k]))
        assert int(sp.lanelet[k]) in sm.relevant
        ll = fx.road.lanelets[int(sp.lanelet[k])]
        assert ll.polygon.covers(shapely.Point(sp.x[k], sp.y[k]))
        if sp.agent[k] == AgentType.CAR:
            assert "bicycleLane" not in ll.types
        j = int(np.flatnonzero(obs.ids == sp.cause[k])[0])
        assert np.cos(sp.heading[k] - obs.heading[j]) >= -1e-6
        assert np.hypot(obs.x[j] - ego[0], obs.y[j] - ego[1]) <= cfg.dynamic_range
        so, do, _ = fx.ref.to_frenet(np.array([obs.x[j], obs.y[j]]))
        assert float(so) - float(s) >= cfg.dynamic_min_ahead and abs(float(do)) <= 15.0
    # Turning right, none of them.
    right = find_spawn_points(sm, ego, float(s), vis, obs, cfg, intention=Intention.RIGHT_TURN)
    assert of_kind(right, SpawnKind.DYNAMIC).size == 0


def test_spawn_points_container() -> None:
    empty = SpawnPoints.concat([])
    assert empty.n == 0 and empty.labels() == []
    one = SpawnPoints([0], [7], [0], [1.0], [2.0], [0.5], [3.0], [0.1], [-1])
    two = SpawnPoints.concat([one, one])
    assert two.n == 2 and two.cause.tolist() == [7, 7]
    assert two.labels() == ["pedestrian behind static obstacle"] * 2
    assert [SpawnKind(k).source for k in SpawnKind] == ["static", "turn", "moving"]
    with pytest.raises(ValueError):
        SpawnPoints([0, 1], [7], [0], [1.0], [2.0], [0.5], [3.0], [0.1], [-1])
    for bad in (
        dict(dynamic_agents=("truck",)),
        dict(occluder_types=("bicycle",)),
        dict(max_static=-1),
        dict(turn_min_angle=200.0),
        dict(dynamic_heading=-1.0),
        dict(turn_lateral=(1.0,)),
        dict(look_ahead_min=0.0),
    ):
        with pytest.raises(ValueError):
            SpawnConfig(**bad)
