"""core.sensor: visible and occluded areas by cause, checked against hand-computed
geometry on the fixtures of roadkit.py and by properties on random scenes."""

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
    CORNER_C,
    CORNER_E,
    build_corner,
    build_crossing,
    build_right_turn,
    build_street,
    hand_polygon,
    obstacles,
    true_circle,
)

from occluscope.core.sensor import SensorConfig, SensorModel
from occluscope.core.types import ObstacleSet

FAST = settings(max_examples=40, deadline=None)
TINY = 1e-6  # m^2: what set operations on the same edges may leave over


def area(g) -> float:
    return float(shapely.area(g))


# Overlays on a 1e-9 m grid (snap rounding): the sensor's polygons share edges exactly and
# carry needle-thin spikes, where floating-point overlay can go wrong (GEOS once returned a
# whole 192 m^2 part as the intersection of two polygons that only touch).
G = 1e-9


def meet(a, b):
    return shapely.intersection(a, b, grid_size=G)


def minus(a, b):
    return shapely.difference(a, b, grid_size=G)


def join(*gs):
    return shapely.union_all(list(gs), grid_size=G)


def xor(a, b):
    return shapely.symmetric_difference(a, b, grid_size=G)


def thin(g, width: float = 0.01) -> bool:
    """No part of g is as thick as `width` m. The sensor casts its rays 1e-4 rad beside
    each road vertex (not through it): at a kerb vertex, or where a wall seen at a grazing
    angle crosses the range circle, the visible star then cuts or overshoots the exact
    region by slivers at most 1e-4 * 50 m = 5 mm thick (but possibly metres long)."""
    return bool(shapely.buffer(g, -width / 2).is_empty)


# --------------------------------------------------------------------------- by hand


def test_parked_car_shadow_by_hand(street) -> None:
    # Ego E = (5, 0); parked car x in [17.75, 22.25], y in [-3.65, -1.85]; the road edge
    # is y = -3.75. Seen from E the car spans the angles of its corners (17.75, -3.65)
    # (steepest, slope -3.65 / 12.75) and (22.25, -1.85) (flattest, slope -1.85 / 17.25).
    # Behind the car the two rays meet the road edge at
    #   x = 5 + 3.75 * 12.75 / 3.65 = 18.0993   and   x = 5 + 3.75 * 17.25 / 1.85 = 39.9662,
    # both well within the 50 m range. The shadow without the footprint is the pentagon
    # (17.75, -3.65) (18.0993, -3.75) (39.9662, -3.75) (22.25, -1.85) (22.25, -3.65):
    # area 17.2629 m^2 by the shoelace formula.
    vis = SensorModel(street.road).view(street.ego_xy, street.ego_heading, street.obstacles)
    hand = hand_polygon(
        [
            (17.75, -3.65),
            (5 + 3.75 * 12.75 / 3.65, -3.75),
            (5 + 3.75 * 17.25 / 1.85, -3.75),
            (22.25, -1.85),
            (22.25, -3.65),
        ]
    )
    assert hand.area == pytest.approx(17.2629, abs=1e-4)
    shadow = vis.shadow_of(100)
    assert area(shadow) == pytest.approx(hand.area, abs=1e-6)
    assert area(xor(shadow, hand)) < TINY
    # The straight street hides nothing by its boundary; the shadow is all of A_o.
    assert vis.occluded_boundary.is_empty
    assert area(xor(vis.occluded_obstacles, hand)) < TINY
    # Visible = what is in range minus the shadow and the footprint (4.5 x 1.8 = 8.1 m^2).
    # (The visible star has corners on the true range circle where the 2-degree range
    # polygon has chords: it may exceed the range polygon by slivers of ~1e-4 m^2.)
    assert area(vis.visible) == pytest.approx(area(vis.in_range) - hand.area - 8.1, abs=1e-3)
    assert vis.detected == (100,) and vis.visible_fraction.tolist() == pytest.approx([1.0])
    assert vis.shadow_of(999).is_empty


def corner_hidden_by_hand(radius: float = 50.0) -> shapely.Polygon:
    """The part of street B hidden from E = (-30, -1.75) by the inner corner C = (-3.5,
    3.5): the ray E -> C (direction (26.5, 5.25)) enters street B at C and leaves it over
    the far kerb x = 3.5 at y = 3.5 + 7 * 5.25 / 26.5 = 4.887. Everything of street B
    (x in [-3.5, 3.5], y >= 3.5) on the far side of that ray and within range is hidden."""
    u = (CORNER_C - CORNER_E) / np.linalg.norm(CORNER_C - CORNER_E)
    far = CORNER_C + 200 * u
    beyond = hand_polygon([CORNER_C, far, far + (-300, 0), CORNER_C + (-300, 0)])
    street_b = shapely.box(-3.5, 3.5, 3.5, 60.0)
    return meet(meet(street_b, beyond), true_circle(CORNER_E, radius))


def test_corner_hides_the_crossing_street(corner) -> None:
    sensor = SensorModel(corner.road)
    vis = sensor.view(corner.ego_xy, 0.0, ObstacleSet.empty())
    hand = corner_hidden_by_hand()
    # Within y <= 30 (all in range: the far corner (3.5, 30) is 46.2 m away) the hidden
    # part is the trapezoid (-3.5, 3.5) (3.5, 4.887) (3.5, 30) (-3.5, 30):
    # 7 * (26.5 + 25.113) / 2 = 180.646 m^2.
    # The sensor casts its rays 1e-4 rad to either side of a corner, not through it, so
    # the shadow edge may be off by 1e-4 rad about E: 1e-4 * 34^2 / 2 = 0.06 m^2 at most
    # (here: a 3 mm sliver along the shadow edge, a few 1e-3 m^2).
    clip = shapely.box(-10, -10, 10, 30)
    assert area(meet(hand, clip)) == pytest.approx(7 * (26.5 + 30 - (3.5 + 7 * 5.25 / 26.5)) / 2)
    hidden = meet(vis.occluded_boundary, clip)
    assert area(hidden) == pytest.approx(area(meet(hand, clip)), abs=0.06)
    assert area(xor(hidden, meet(hand, clip))) < 0.06
    # In full, up to the range arc (which the sensor draws as a 2-degree polygon: the
    # chords sag by at most 50 (1 - cos 1 deg) = 7.6 mm over the 7 m wide street).
    assert area(hand) == pytest.approx(237.835, abs=1e-3)
    assert area(xor(vis.occluded_boundary, hand)) < 7 * 0.0076 + 0.06
    # Nothing else is hidden: street A and the corner square are convex from E.
    assert vis.occluded_obstacles.is_empty
    assert area(minus(vis.occluded_boundary, shapely.box(-3.5, 3.5, 3.5, 60.0))) < TINY
    # The same answer whatever way the ego faces (the sensor sees all around).
    for heading in (0.7, 2.0, -2.5, np.pi):
        other = sensor.view(corner.ego_xy, heading, ObstacleSet.empty())
        assert area(xor(other.visible, vis.visible)) < 0.1


@pytest.mark.parametrize("heading", [0.0, np.pi / 2, np.pi])
def test_sensor_on_the_road_edge_sees_only_the_road(street, heading) -> None:
    # At (0, 0) the ego stands on the street's west end (the edge x = 0): rays leaving the
    # road there meet no wall, yet nothing off the road may count as visible. In range:
    # the half disc x >= 0 clipped to y in [-3.75, 5.25].
    vis = SensorModel(street.road).view(np.array([0.0, 0.0]), heading, ObstacleSet.empty())
    hand = meet(shapely.box(0.0, -3.75, 50.0, 5.25), true_circle((0.0, 0.0), 50.0))
    assert area(minus(vis.visible, hand)) < 1e-3
    assert area(minus(hand, vis.visible)) < 0.05  # the range polygon's 2-degree chords
    assert vis.occluded.is_empty or thin(vis.occluded)


def test_no_false_walls_where_lanelets_join() -> None:
    # Straight lanelets joined to arcs: the pieces must meet edge to edge. The right turn's
    # drivable area is two 40 m x 7 m strips and a quarter annulus of radii 1.75 and
    # 8.75: 280 + 280 + pi / 4 (8.75^2 - 1.75^2) = 617.727 m^2, less 0.05 m^2 for the
    # polygonal arcs (chord sag r^2 dphi^3 / 12 per segment) and no holes.
    road = build_right_turn()
    assert road.drivable.geom_type == "Polygon" and len(road.drivable.interiors) == 0
    assert area(road.drivable) == pytest.approx(617.727 - 0.043, abs=0.02)
    # From the approach (-20, -1.75) everything of street A and of the corner up to the
    # inner kerb is in plain view: points just past the joints of the arcs are visible.
    bv = SensorModel(road).boundary_view(np.array([-20.0, -1.75]), 0.0)
    for p in [(0.03, 3.0), (0.05, 2.4), (0.2, -3.4), (-0.5, 3.4), (3.0, 1.0)]:
        assert bv.visible.contains(shapely.Point(p)), p
    assert area(minus(bv.occluded, shapely.box(0.0, -45.25, 8.75, 3.5))) < TINY


# --------------------------------------------------------------------------- detection


def test_detection_by_visible_fraction(street) -> None:
    # Ego (5, 0). Car 1 at (20, 0) in the ego's lane: its shadow is bounded by the rays
    # through its near corners (17.75, +-0.9), |y| <= 0.9 / 12.75 (x - 5).
    # Car 2 at (35, 0) lies entirely inside (|y| <= 0.9 < 1.96 at x = 32.75): unseen.
    # Car 3 at (35, 2), y in [1.1, 2.9]: seen above the ray y = 0.070588 (x - 5), i.e.
    # 4.5 * 2.9 - 0.070588 * (32.25^2 - 27.75^2) / 2 = 3.5206 m^2 of its 8.1 m^2 = 0.4346.
    # Car 4 at (80, 0) is out of range (75 m away, reach 72.6 m > 50 m).
    obs = obstacles(
        [
            (1, 20.0, 0.0, 0.0, 5.0, CAR_L, CAR_W),
            (2, 35.0, 0.0, 0.0, 5.0, CAR_L, CAR_W),
            (3, 35.0, 2.0, 0.0, 0.0, CAR_L, CAR_W),
            (4, 80.0, 0.0, 0.0, 0.0, CAR_L, CAR_W),
        ]
    )
    vis = SensorModel(street.road, SensorConfig(min_visible_fraction=0.1)).view(
        street.ego_xy, 0.0, obs
    )
    assert vis.obstacle_ids.tolist() == [1, 2, 3]
    frac = dict(zip(vis.obstacle_ids.tolist(), vis.visible_fraction, strict=True))
    assert frac[1] == pytest.approx(1.0)
    assert frac[2] == pytest.approx(0.0, abs=1e-9)
    assert frac[3] == pytest.approx(3.5206 / 8.1, abs=1e-4)
    assert vis.detected == (1, 3)
    # Half of a footprint: car 3 (43 %) is then not detected.
    half = SensorModel(street.road, SensorConfig(min_visible_fraction=0.5))
    assert half.view(street.ego_xy, 0.0, obs).detected == (1,)
    # The default, as the paper's reference: any visible part is enough.
    assert SensorModel(street.road).view(street.ego_xy, 0.0, obs).detected == (1, 3)
    # Car 2's own shadow lies inside car 1's: it hides nothing more.
    assert area(minus(vis.shadow_of(2), vis.shadow_of(1))) < TINY


@pytest.mark.parametrize(
    "gap, touching",
    [(-0.05, True), (0.0, True), (0.005, True), (0.0099, True), (0.0101, False), (0.05, False)],
)
def test_detected_once_any_part_touches_the_visible_area(street, gap, touching) -> None:
    # Car 1 at (20, 0) in the ego's lane hides |y| <= k (x - 5), k = 0.9 / 12.75, from the
    # ego at (5, 0). Car 3 behind it at x in [32.75, 37.25] with its upper edge y_top:
    # its upper near corner (32.75, y_top) comes closest to the shadow's edge, the ray
    # y = k (x - 5). `gap` is that corner's distance to the ray (negative: the corner
    # sticks out of the shadow by that much). The sensor grows the visible area by 1 cm:
    # a corner within 1 cm of it counts as touching.
    k = 0.9 / 12.75
    y_top = k * 27.75 - gap * np.hypot(1.0, k)
    obs = obstacles(
        [(1, 20.0, 0.0, 0.0, 5.0, CAR_L, CAR_W), (3, 35.0, y_top - 0.9, 0.0, 5.0, CAR_L, CAR_W)]
    )
    vis = SensorModel(street.road).view(street.ego_xy, 0.0, obs)
    assert vis.detected == ((1, 3) if touching else (1,))
    frac = dict(zip(vis.obstacle_ids.tolist(), vis.visible_fraction, strict=True))
    if gap >= 0:
        assert frac[3] == pytest.approx(0.0, abs=1e-9)  # seen by touch, not by any area
    else:  # a 5 cm corner (0.018 m^2): far under half of the car
        assert 0 < frac[3] < 0.01
    half = SensorModel(street.road, SensorConfig(min_visible_fraction=0.5))
    assert half.view(street.ego_xy, 0.0, obs).detected == (1,)
    # Without the margin, only a corner over the edge touches (on it: rounding decides).
    if gap != 0:
        exact = SensorModel(street.road, SensorConfig(touch_margin=0.0))
        assert exact.view(street.ego_xy, 0.0, obs).detected == ((1, 3) if gap < 0 else (1,))


def test_sensor_inside_an_obstacle_sees_nothing(street) -> None:
    obs = obstacles([(1, 5.0, 0.0, 0.0, 0.0, CAR_L, CAR_W)])
    vis = SensorModel(street.road).view(street.ego_xy, 0.0, obs)
    assert area(vis.visible) < TINY
    assert area(vis.occluded_obstacles) == pytest.approx(area(vis.in_range) - 8.1, abs=1e-3)


def test_reused_shadows_give_the_same_view(street) -> None:
    """The closed loop computes the ground truth's shadows once and reuses them for the
    view of the detected subset: the result must equal a fresh view."""
    obs = obstacles(
        [
            (1, 20.0, 0.0, 0.0, 0.0, CAR_L, CAR_W),
            (2, 35.0, 0.0, 0.0, 0.0, CAR_L, CAR_W),
            (3, 30.0, 2.5, 0.0, 0.0, CAR_L, CAR_W),
        ]
    )
    sensor = SensorModel(street.road)
    gt = sensor.shadows(street.ego_xy, 0.0, obs)
    for keep in ([True, True, True], [True, False, True], [False, True, False]):
        sub = obs.subset(np.array(keep))
        reused = sensor.view(street.ego_xy, 0.0, sub, shadows=gt)
        fresh = sensor.view(street.ego_xy, 0.0, sub)
        assert reused.obstacle_ids.tolist() == fresh.obstacle_ids.tolist()
        assert reused.detected == fresh.detected
        assert np.array_equal(reused.visible_fraction, fresh.visible_fraction)
        for a, b in ((reused.visible, fresh.visible), (reused.occluded, fresh.occluded)):
            assert area(a.symmetric_difference(b)) < TINY
        for a, b in zip(reused.shadows, fresh.shadows, strict=True):
            assert area(a.symmetric_difference(b)) < TINY
    with pytest.raises(ValueError, match="another pose"):
        sensor.view(street.ego_xy + 1.0, 0.0, obs, shadows=gt)


def test_config_is_validated() -> None:
    for bad in (
        dict(radius=0.0),
        dict(fov=0.0),
        dict(fov=400.0),
        dict(min_visible_fraction=-0.1),
        dict(min_visible_fraction=1.1),
        dict(touch_margin=-0.01),
    ):
        with pytest.raises(ValueError):
            SensorConfig(**bad)


# --------------------------------------------------------------------------- properties


@cache
def road(name: str):
    return {"street": build_street, "crossing": build_crossing, "corner": build_corner}[name]()


@st.composite
def scenes(draw):
    """A road, an ego pose on one of its lanes and 0-4 obstacle rectangles near it."""
    name = draw(st.sampled_from(["street", "crossing", "corner"]))
    rm = road(name)
    lid = draw(st.sampled_from(sorted(rm.lanelets)))
    ll = rm.lanelets[lid]
    u = draw(st.floats(0.0, 1.0))
    off = draw(st.floats(-1.4, 1.4))
    i = min(int(u * (len(ll.center) - 1)), len(ll.center) - 2)
    t = ll.center[i + 1] - ll.center[i]
    t = t / np.linalg.norm(t)
    ego = ll.center[i] + off * np.array([-t[1], t[0]])
    heading = draw(st.floats(-np.pi, np.pi))
    rows = []
    for k in range(draw(st.integers(0, 4))):
        dx, dy = draw(st.floats(-30, 30)), draw(st.floats(-30, 30))
        if np.hypot(dx, dy) < 3.0:
            dx += 3.0  # keep the sensor itself clear
        rows.append(
            (
                k + 1,
                ego[0] + dx,
                ego[1] + dy,
                draw(st.floats(-np.pi, np.pi)),
                draw(st.sampled_from([0.0, 6.0])),
                draw(st.floats(0.5, 6.0)),
                draw(st.floats(0.5, 2.5)),
            )
        )
    return rm, ego, heading, obstacles(rows)


@FAST
@given(scene=scenes())
def test_visible_and_occluded_partition_the_road_in_range(scene) -> None:
    rm, ego, heading, obs = scene
    vis = SensorModel(rm).view(ego, heading, obs)
    road_in_range = meet(rm.drivable, true_circle(ego, 50.0))
    # Visible and occluded never overlap, and neither reaches off the road or out of range
    # (but for the sensor's slivers, see thin()).
    assert area(meet(vis.visible, vis.occluded)) < 1e-4
    assert area(meet(vis.occluded_obstacles, vis.occluded_boundary)) < 1e-4
    assert thin(minus(join(vis.visible, vis.occluded), road_in_range))
    assert area(minus(vis.occluded_boundary, road_in_range)) < 1e-4
    # What is in range is visible, occluded, or under an obstacle (up to the slivers of
    # thin() and the bits under 1e-3 m^2 that the sensor drops).
    fps = shapely.union_all(np.array(obs.footprints, dtype=object)) if obs.n else shapely.Polygon()
    rest = minus(vis.in_range, join(vis.visible, vis.occluded, fps))
    assert all(thin(g) or area(g) < 1e-3 for g in shapely.get_parts(rest))
    # The occluded area is both causes together, neither lost.
    assert area(vis.occluded) == pytest.approx(
        area(vis.occluded_obstacles) + area(vis.occluded_boundary), abs=1e-4
    )
    # Visible area never lies inside an obstacle footprint.
    assert area(meet(vis.visible, fps)) < 1e-4


@FAST
@given(scene=scenes(), fraction=st.floats(0.01, 1.0))
def test_touch_detection_sees_everything_the_fraction_rule_sees(scene, fraction) -> None:
    rm, ego, heading, obs = scene
    vis = SensorModel(rm).view(ego, heading, obs)
    detected = set(vis.detected)
    by_fraction = SensorModel(rm, SensorConfig(min_visible_fraction=fraction))
    assert set(by_fraction.view(ego, heading, obs).detected) <= detected
    frac = dict(zip(vis.obstacle_ids.tolist(), vis.visible_fraction, strict=True))
    fps = dict(zip(obs.ids.tolist(), obs.footprints, strict=True))
    for oid in vis.obstacle_ids.tolist():
        # Any visible share, or a footprint within 1 cm of the visible area: detected.
        if frac[oid] > 1e-9 or shapely.dwithin(fps[oid], vis.visible, 0.0099):
            assert oid in detected
    # Detection never reaches beyond the sensor range.
    for oid in detected:
        assert shapely.distance(shapely.Point(ego), fps[oid]) <= 50.0 + 1e-6


def test_occluded_keeps_both_causes() -> None:
    # A scene (found by random search) where floating-point overlay dropped the first
    # car's whole shadow (406 m^2) from the union of the two occluded parts.
    ego = np.array([-0.9233164042403007, -5.907528051051441])
    x = [-0.32674931617124614, -16.347028768026046, -13.764256225307674]
    y = [-7.537581622879694, -20.245679499029706, -22.33657446741836]
    h = [-2.26862243374388, -2.179551355905628, -2.312142355378949]
    length = [4.2692092286386405, 3.9261931246944313, 3.480397674446706]
    width = [2.2428122146991196, 1.4522456002770798, 0.6910944545207567]
    obs = ObstacleSet.from_arrays([1, 2, 3], x, y, h, 6.0, length, width)
    vis = SensorModel(road("crossing")).view(ego, 0.18918570128283374, obs)
    assert area(vis.occluded_obstacles) > 400
    assert area(vis.occluded) == pytest.approx(
        area(vis.occluded_obstacles) + area(vis.occluded_boundary), abs=1e-4
    )


@FAST
@given(scene=scenes(), radius=st.floats(5.0, 45.0))
def test_larger_radius_never_shrinks_the_visible_area(scene, radius) -> None:
    rm, ego, heading, obs = scene
    small = SensorModel(rm, SensorConfig(radius=radius)).view(ego, heading, obs)
    large = SensorModel(rm, SensorConfig(radius=50.0)).view(ego, heading, obs)
    assert thin(minus(small.visible, large.visible))  # (different rays: see thin())
    assert area(small.visible) <= area(large.visible) + 1e-3
    assert set(small.detected) <= set(large.detected)


@FAST
@given(scene=scenes(), drop=st.integers(0, 3))
def test_removing_an_obstacle_never_shrinks_the_visible_area(scene, drop) -> None:
    rm, ego, heading, obs = scene
    sensor = SensorModel(rm)
    full = sensor.view(ego, heading, obs)
    keep = np.arange(obs.n) != (drop % max(obs.n, 1))
    fewer = sensor.view(ego, heading, obs.subset(keep))
    assert area(minus(full.visible, fewer.visible)) < 1e-4
    none = sensor.view(ego, heading, ObstacleSet.empty())
    assert area(minus(fewer.visible, none.visible)) < 1e-4
    # Without obstacles the boundary view is all there is.
    assert none.occluded_obstacles.is_empty
    assert area(xor(none.visible, none.boundary_visible)) < TINY


@FAST
@given(scene=scenes(), fov=st.floats(20.0, 300.0))
def test_opening_angle_restricts_to_the_sector(scene, fov) -> None:
    rm, ego, heading, obs = scene
    narrow = SensorModel(rm, SensorConfig(fov=fov)).view(ego, heading, obs)
    wide = SensorModel(rm).view(ego, heading, obs)
    # The sector by hand: the apex at the sensor, +-fov/2 about the heading, 60 m long
    # (finely sampled, so it contains the sensor's own 2-degree polygon).
    ang = heading + np.radians(fov) / 2 * np.linspace(-1, 1, 721)
    sector = hand_polygon(np.vstack([ego, ego + 60 * np.column_stack([np.cos(ang), np.sin(ang)])]))
    assert area(minus(narrow.visible, sector)) < 1e-4
    assert area(minus(narrow.occluded, sector)) < 1e-4
    # Narrow sees nothing the all-round sensor misses, except between their range arcs
    # (both are 2-degree polygons of the 50 m circle with different vertices, apart only
    # beyond 50 cos(1 deg) = 49.992 m) and for the slivers of thin().
    band = true_circle(ego, 50.0 * np.cos(np.radians(1.0)))
    assert thin(meet(minus(narrow.visible, wide.visible), band))
    # Inside the sector, the narrow sensor sees what the all-round one sees there (up to
    # the slivers of thin(), which depend on the rays cast).
    inner = hand_polygon(
        np.vstack([ego, ego + 45 * np.column_stack([np.cos(ang[5:-5]), np.sin(ang[5:-5])])])
    )
    assert thin(minus(meet(wide.visible, inner), narrow.visible))


@FAST
@given(
    x=st.floats(1.0, 99.0),
    y=st.floats(-3.5, 5.0),
    heading=st.floats(-np.pi, np.pi),
    radius=st.floats(5.0, 60.0),
)
def test_convex_road_is_all_visible(x, y, heading, radius) -> None:
    # The street is a rectangle: from anywhere on it, everything in range is in view,
    # whichever way the (all-round) sensor faces.
    vis = SensorModel(road("street"), SensorConfig(radius=radius)).view(
        np.array([x, y]), heading, ObstacleSet.empty()
    )
    # (The visible star may put corners on the true range circle where the range polygon
    # has a chord, and has the slivers of thin().)
    assert thin(vis.occluded) and thin(minus(vis.in_range, vis.visible))
    assert thin(minus(vis.visible, meet(road("street").drivable, true_circle((x, y), radius))))
