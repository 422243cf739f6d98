"""core.route: the reference path, its Frenet frame and routing on the lanelet graph."""

from __future__ import annotations

import commonroad_clcs.pycrccosy as clcs
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from roadkit import build_crossing, build_right_turn

from occluscope.core.roads import connect, make_lanelet, neighbours, road_map, straight
from occluscope.core.route import (
    ReferencePath,
    RouteError,
    plan_route,
    reference_path_for,
    route_polyline,
    start_lanelet,
)
from occluscope.core.world import Goal

FAST = settings(max_examples=40, deadline=None)


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def circle_path(radius: float = 20.0, smoothing: float = 0.0) -> ReferencePath:
    """Three quarters of a circle of radius R about the origin, counter-clockwise from
    (0, -R): curvature +1/R, heading = polar angle + 90 deg. Unsmoothed by default, so the
    path is the circle itself (chords of 0.5 m sag by R (1 - cos(0.0125)) = 1.6 mm). The
    input is fine (4000 points) so that resampling along its chords adds nothing."""
    th = np.linspace(-np.pi / 2, np.pi, 4000)
    xy = np.column_stack([radius * np.cos(th), radius * np.sin(th)])
    return ReferencePath.from_polyline(xy, smoothing=smoothing)


def s_curve() -> ReferencePath:
    """y = 6 sin(x / 10) for x in [0, 60]: curvature up to 0.06 1/m, both signs."""
    x = np.linspace(0.0, 60.0, 200)
    return ReferencePath.from_polyline(np.column_stack([x, 6.0 * np.sin(x / 10.0)]))


# --------------------------------------------------------------------------- geometry


def test_straight_line_path() -> None:
    ref = ReferencePath.from_polyline(np.array([[0.0, 0.0], [30.0, 40.0]]), spacing=0.5)
    # A 50 m line at heading atan2(40, 30), zero curvature, resampled every 0.5 m.
    assert ref.length == pytest.approx(50.0, abs=1e-9)
    assert np.allclose(np.diff(ref.s), 0.5)
    assert np.allclose(ref.heading, np.arctan2(40.0, 30.0))
    assert np.allclose(ref.kappa, 0.0, atol=1e-9)
    assert np.allclose(ref.dkappa, 0.0, atol=1e-9)
    # s along the line, d to the left (the left normal is (-0.8, 0.6)).
    s, d, inside = ref.to_frenet(np.array([[3.0, 4.0], [15.0 - 0.8 * 2, 20.0 + 0.6 * 2]]))
    assert np.allclose(s, [5.0, 25.0]) and np.allclose(d, [0.0, 2.0]) and inside.all()


def test_circle_curvature_and_tangent() -> None:
    radius = 20.0
    ref = circle_path(radius)
    assert ref.length == pytest.approx(1.5 * np.pi * radius, rel=1e-4)
    assert np.allclose(np.hypot(*ref.xy.T), radius, atol=2e-3)
    tangent = np.arctan2(ref.xy[:, 1], ref.xy[:, 0]) + np.pi / 2
    # The first and last 2 m are left out: there the end heading is the direction of the
    # end chord (one-sided difference), so the curvature falls to half at the end vertex.
    inner = slice(4, -4)
    assert np.allclose(ref.kappa[inner], 1.0 / radius, atol=1e-4)
    assert np.abs(wrap(ref.heading - tangent)[inner]).max() < 1e-4
    assert np.all(np.isfinite(ref.kappa)) and np.all(ref.kappa > 0)


def test_smoothed_circle_shrinks_by_the_gaussian_factor() -> None:
    # Smoothing a circle of radius R with a Gaussian of sigma (in arc length) gives a
    # circle of radius R exp(-sigma^2 / (2 R^2)): 20 m -> 19.975 m for sigma = 1 m.
    radius, sigma = 20.0, 1.0
    ref = circle_path(radius, smoothing=sigma)
    shrunk = radius * np.exp(-(sigma**2) / (2 * radius**2))
    mid = (ref.s > 5.0) & (ref.s < ref.length - 5.0)  # the window is +-3 sigma
    assert np.allclose(np.hypot(*ref.xy[mid].T), shrunk, atol=1e-3)
    assert np.allclose(ref.kappa[mid], 1.0 / shrunk, atol=1e-4)
    tangent = np.arctan2(ref.xy[:, 1], ref.xy[:, 0]) + np.pi / 2
    assert np.abs(wrap(ref.heading[mid] - tangent[mid])).max() < 1e-3
    # Both ends are held fixed; the curvature stays finite and positive throughout.
    assert ref.xy[0] == pytest.approx([0.0, -radius]) and ref.xy[-1] == pytest.approx([-20, 0])
    assert np.all(np.isfinite(ref.kappa)) and np.all(ref.kappa > 0)


def test_circle_frenet_by_hand() -> None:
    radius = 20.0
    ref = circle_path(radius)
    # The point at polar angle 0 and radius 17 lies 3 m left of the path (inside the
    # circle), a quarter turn along it: s = R pi / 2.
    s, d, inside = ref.to_frenet(np.array([17.0, 0.0]))
    # (s runs along 0.5 m chords: shorter than the arc by a relative 2.6e-5 per pass.)
    assert float(s) == pytest.approx(np.pi / 2 * radius, abs=3e-3)
    assert float(d) == pytest.approx(3.0, abs=1e-3) and bool(inside)
    x, y, h, k, _ = ref.sample(np.array(float(s)))
    assert (float(x), float(y)) == pytest.approx((20.0, 0.0), abs=1e-3)
    assert float(h) == pytest.approx(np.pi / 2, abs=1e-3)
    assert float(k) == pytest.approx(0.05, abs=1e-4)
    assert ref.to_cartesian(s, np.array(-2.0)) == pytest.approx([22.0, 0.0], abs=1e-3)


@FAST
@given(
    s=st.floats(1e-3, 1.0 - 1e-3),  # the end normals themselves are a rounding toss-up
    d=st.floats(-8.0, 8.0),
    which=st.sampled_from(["circle", "s_curve"]),
)
def test_frenet_round_trip(s: float, d: float, which: str) -> None:
    ref = circle_path() if which == "circle" else s_curve()
    s = s * ref.length
    xy = ref.to_cartesian(np.array(s), np.array(d))
    s2, d2, inside = ref.to_frenet(xy)
    # The inverse holds wherever the projection is unique: |d| well below the radius of
    # curvature (20 m for the circle, >= 16.7 m on the S curve).
    assert bool(inside)
    assert float(s2) == pytest.approx(s, abs=1e-3)
    assert float(d2) == pytest.approx(d, abs=1e-3)
    assert ref.to_cartesian(s2, d2) == pytest.approx(xy, abs=1e-3)


def test_frenet_xy_round_trip_vectorised() -> None:
    ref = s_curve()
    rng = np.random.default_rng(1)
    x = rng.uniform(5, 55, 600)
    pts = np.column_stack([x, 6 * np.sin(x / 10) + rng.uniform(-6, 6, 600)]).reshape(20, 30, 2)
    s, d, inside = ref.to_frenet(pts, chunk=64)
    assert s.shape == d.shape == inside.shape == (20, 30) and inside.all()
    assert np.abs(ref.to_cartesian(s, d) - pts).max() < 1e-3


@FAST
@given(seed=st.integers(0, 2**31 - 1), spread=st.sampled_from([0.5, 5.0, 40.0]))
def test_block_pruned_projection_equals_the_search_over_every_segment(seed, spread) -> None:
    """to_frenet searches only blocks of segments that can hold the nearest one; with a
    single block (every segment) the results must be the same, bit for bit, also for
    points far away, near the path's self-approaches and non-finite ones."""
    import occluscope.core.route as route

    rng = np.random.default_rng(seed)
    th = np.linspace(-np.pi / 2, 1.8 * np.pi, 700)  # more than a full turn: paths meet
    xy = np.column_stack([(20 + 2 * th) * np.cos(th), (20 + 2 * th) * np.sin(th)])
    pruned = ReferencePath.from_polyline(xy)
    block = route._BLOCK
    try:
        route._BLOCK = 10**9
        every = ReferencePath.from_polyline(xy)
    finally:
        route._BLOCK = block
    assert len(every._blocks[0]) == 1 < len(pruned._blocks[0])
    pts = np.vstack(
        [
            rng.choice(pruned.xy, 300) + rng.normal(0.0, spread, (300, 2)),
            [[np.nan, 0.0], [np.inf, 1.0], [0.0, 0.0]],
        ]
    )
    with np.errstate(invalid="ignore"):
        for a, b in zip(pruned.to_frenet(pts, chunk=97), every.to_frenet(pts), strict=True):
            assert np.array_equal(a, b, equal_nan=True)


def test_outside_the_path_ends() -> None:
    ref = ReferencePath.from_polyline(np.array([[0.0, 0.0], [50.0, 0.0]]))
    pts = np.array([[-3.0, 1.0], [-0.01, -4.0], [55.0, -2.0], [50.2, 0.0], [25.0, 3.0], [0, 0]])
    s, d, inside = ref.to_frenet(pts)
    assert inside.tolist() == [False, False, False, False, True, True]
    # Outside points get the nearest-point values: the path's end points.
    assert s[:4] == pytest.approx([0.0, 0.0, 50.0, 50.0])
    assert s[4] == pytest.approx(25.0) and d[4] == pytest.approx(3.0)
    _, _, near = ref.to_frenet(np.array([[10.0, 2.0], [10.0, -2.5]]), max_distance=2.2)
    assert near.tolist() == [True, False]
    # Beyond the ends, sample() continues along the end tangents.
    x, y, h, _, _ = ref.sample(np.array([-5.0, 60.0]))
    assert np.allclose(x, [-5.0, 60.0]) and np.allclose(y, 0.0) and np.allclose(h, 0.0)


def right_turn_path() -> ReferencePath:
    return reference_path_for(
        build_right_turn(), np.array([-20.0, -1.75]), 0.0, Goal(lanelets=(3,))
    )[1]


@pytest.mark.parametrize(
    "make", [s_curve, circle_path, right_turn_path], ids=["s_curve", "circle", "right_turn"]
)
def test_against_commonroad_clcs(make) -> None:
    ref = make()
    # The same polyline; eps2 = 0 keeps clcs from extending it (its s would shift).
    cs = clcs.CurvilinearCoordinateSystem(list(ref.xy), 10.0, 0.1, 0.0)
    assert cs.length() == pytest.approx(ref.length, abs=1e-6)
    rng = np.random.default_rng(7)
    lo, hi = ref.xy.min(axis=0) - 8, ref.xy.max(axis=0) + 8
    pts = rng.uniform(lo, hi, size=(2000, 2))
    pts = pts[[cs.cartesian_point_inside_projection_domain(*p) for p in pts]]
    assert len(pts) > 200
    want = np.array([cs.convert_to_curvilinear_coords(*p) for p in pts])
    s, d, inside = ref.to_frenet(pts)
    assert inside.all()
    assert np.abs(s - want[:, 0]).max() < 1e-2
    assert np.abs(d - want[:, 1]).max() < 1e-2
    # And back: clcs' Cartesian points of random Frenet coordinates in its domain.
    sd = np.column_stack([rng.uniform(0, ref.length, 1000), rng.uniform(-6, 6, 1000)])
    sd = sd[[cs.curvilinear_point_inside_projection_domain(*q) for q in sd]]
    want_xy = np.array([cs.convert_to_cartesian_coords(*q) for q in sd])
    assert np.abs(ref.to_cartesian(sd[:, 0], sd[:, 1]) - want_xy).max() < 1e-2
    # clcs refuses points outside its domain; the reference path flags them instead.
    before = ref.xy[0] - 5.0 * np.array([np.cos(ref.heading[0]), np.sin(ref.heading[0])])
    with pytest.raises(clcs.CartesianProjectionDomainError):
        cs.convert_to_curvilinear_coords(*before)
    assert not bool(ref.to_frenet(before)[2])


def test_rejects_bad_polylines() -> None:
    with pytest.raises(RouteError):
        ReferencePath.from_polyline(np.array([[0.0, 0.0]]))
    with pytest.raises(RouteError):
        ReferencePath.from_polyline(np.array([[0.0, 0.0], [np.nan, 1.0]]))
    with pytest.raises(RouteError):
        ReferencePath.from_polyline(np.array([[0.0, 0.0], [0.3, 0.0]]))  # shorter than 0.5 m


# --------------------------------------------------------------------------- routing


def test_plan_route_through_successors() -> None:
    road = build_crossing()
    # West approach 1: straight 3 -> east exit 22, right 4 -> south exit 12, left 5 -> 32.
    assert plan_route(road, 1, {22}) == [1, 3, 22]
    assert plan_route(road, 1, {12}) == [1, 4, 12]
    assert plan_route(road, 1, {32}) == [1, 5, 32]
    assert plan_route(road, 1, {1}) == [1]
    # Without a goal: the straightest successors.
    assert plan_route(road, 1, set()) == [1, 3, 22]
    # The west exit (2) cannot be reached from the west approach (no U-turns).
    with pytest.raises(RouteError):
        plan_route(road, 1, {2})
    # start_lanelet picks the lanelet along the heading where several overlap: in the
    # box at (-6, -1.75) the straight, right and left connectors all start heading east.
    assert start_lanelet(road, np.array([-20.0, -1.75]), 0.0) == 1
    assert start_lanelet(road, np.array([1.75, -20.0]), np.pi / 2) == 11
    with pytest.raises(RouteError):
        start_lanelet(road, np.array([-20.0, -20.0]), 0.0)


def two_lane_road(ids=(1, 2, 3)):
    """Lanelet a (y = 0, x in [0, 50]) with its left neighbour b (y = 3.5, same
    direction); b continues into c (y = 3.5, x in [50, 100])."""
    a, b, c = ids
    lls = {
        a: make_lanelet(a, straight((0.0, 0.0), 0.0, 50.0), 3.5),
        b: make_lanelet(b, straight((0.0, 3.5), 0.0, 50.0), 3.5),
        c: make_lanelet(c, straight((50.0, 3.5), 0.0, 50.0), 3.5),
    }
    connect(lls, [(b, c)])
    neighbours(lls, [(a, b)])
    return road_map(lls)


def test_plan_route_with_lane_change() -> None:
    road = two_lane_road()
    assert plan_route(road, 1, {3}) == [1, 2, 3]
    poly = route_polyline(road, [1, 2, 3], extend=10.0)
    # Half of lanelet 1 (x <= 25 on y = 0), then the neighbour from x = 25 on y = 3.5,
    # then lanelet 3 and 10 m straight on.
    assert np.all(poly[poly[:, 0] < 25.0, 1] == 0.0)
    assert np.all(poly[poly[:, 0] > 25.0, 1] == 3.5)
    assert poly[(poly[:, 0] == 25.0)].tolist() == [[25.0, 0.0], [25.0, 3.5]]
    assert poly[-1] == pytest.approx([110.0, 3.5])
    route, ref = reference_path_for(road, np.array([5.0, 0.0]), 0.0, Goal(lanelets=(3,)))
    assert route == [1, 2, 3]
    s, d, inside = ref.to_frenet(np.array([[5.0, 0.0], [90.0, 3.5]]))
    assert inside.all() and np.allclose(d, 0.0, atol=1e-6)
    assert np.all(np.isfinite(ref.kappa))


def test_lane_change_to_lanelet_id_zero() -> None:
    # Lanelet ids are plain integers; 0 is as good a neighbour as any other.
    road = two_lane_road(ids=(5, 0, 7))
    assert plan_route(road, 5, {7}) == [5, 0, 7]


def test_tight_right_turn_reference_path() -> None:
    road = build_right_turn()
    route, ref = reference_path_for(road, np.array([-20.0, -1.75]), 0.0, Goal(lanelets=(3,)))
    assert route == [1, 2, 3]
    # 10 m back from the start of lanelet 1 (x = -40), 30 m on past the end of lanelet 3.
    assert ref.xy[0] == pytest.approx([-50.0, -1.75])
    assert ref.xy[-1] == pytest.approx([3.5, -75.25])
    assert np.all(np.isfinite(ref.kappa)) and np.all(np.isfinite(ref.dkappa))
    # Turning right on a 3.5 m radius. Smoothing (sigma = 1 m) draws the arc in to
    # R' = 3.5 exp(-1 / (2 * 3.5^2)) = 3.360 m; the arc is only 5.5 m long, so the peak
    # curvature stays a little below 1/R' = 0.298 1/m (and above 1/3.5 = 0.286).
    r_smooth = 3.5 * np.exp(-1.0 / (2 * 3.5**2))
    assert 1 / 3.5 * 0.97 < -ref.kappa.min() < 1 / r_smooth * 1.01
    assert ref.kappa.max() < 1e-6
    # Smooth: heading steps between 0.5 m samples within what that curvature allows,
    # and the curvature itself changes gradually.
    assert np.abs(np.diff(np.unwrap(ref.heading))).max() < 0.5 / r_smooth * 1.02
    assert np.abs(np.diff(ref.kappa)).max() < 0.05
    # On the bisector of the turn the path lies 3.360 m from the arc's centre (0, -5.25).
    polar = np.degrees(np.arctan2(ref.xy[:, 1] + 5.25, ref.xy[:, 0]))
    apex = ref.xy[np.argmin(np.abs(polar - 45.0) + 1e3 * (ref.xy[:, 0] < 0))]
    assert np.hypot(apex[0], apex[1] + 5.25) == pytest.approx(r_smooth, abs=0.02)
    # The start lies on the path.
    s, d, inside = ref.to_frenet(np.array([-20.0, -1.75]))
    assert bool(inside) and float(s) == pytest.approx(30.0) and abs(float(d)) < 1e-9
