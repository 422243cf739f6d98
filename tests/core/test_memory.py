"""core.memory: the occlusion memory never claims more than physics allows (properties on
random scenes), hand cases worked out on round numbers, and that without it nothing
changes."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from roadkit import LANE, build_crossing, build_street, obstacles

from occluscope.core.memory import (
    LANE_TYPES,
    MemoryMap,
    OcclusionMemory,
    Stretches,
    remember,
    subtract,
    union,
)
from occluscope.core.observe import Observer, OcclusionConfig
from occluscope.core.roads import connect, make_lanelet, road_map, straight
from occluscope.core.route import ReferencePath
from occluscope.core.sensor import SensorConfig, SensorModel
from occluscope.core.spawn import DEFAULT_AGENTS, SpawnKind
from occluscope.core.types import AgentType, EgoState, ObstacleSet

FAST = settings(max_examples=25, deadline=None)
PED = DEFAULT_AGENTS[AgentType.PEDESTRIAN]
V_PED = PED.speed
TOL = 1e-6


# ------------------------------------------------------------------- random scenes


@cache
def _street():
    road = build_street()
    return road, SensorModel(road, SensorConfig(radius=30.0)), MemoryMap.of(road)


@cache
def _crossing():
    road = build_crossing()
    return road, SensorModel(road, SensorConfig(radius=35.0)), MemoryMap.of(road)


def _scene_obstacles(rows) -> ObstacleSet:
    return obstacles(
        [(100 + i, x, y, h, v, 4.5, 1.8, v == 0) for i, (x, y, h, v) in enumerate(rows)]
    )


street_pose = st.tuples(
    st.floats(5.0, 95.0), st.sampled_from([0.0, 3.5]), st.sampled_from([0.0, np.pi])
)
street_obstacle = st.tuples(
    st.floats(0.0, 100.0),
    st.sampled_from([-2.75, 0.0, 3.5]),
    st.sampled_from([0.0, np.pi]),
    st.sampled_from([0.0, 0.0, 5.0]),
)
crossing_pose = st.tuples(
    st.floats(-40.0, -8.0), st.just(-1.75), st.just(0.0), st.integers(0, 3)
).map(lambda p: (*_turn(p[0], p[1], p[3]), p[2] + p[3] * np.pi / 2))


def _turn(x: float, y: float, k: int) -> tuple[float, float]:
    """(x, y) on the west arm, turned onto arm k of the crossing."""
    c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
    return x * c - y * s, x * s + y * c


def _steps(scene, poses, rows, dts):
    """Run the memory over a sequence of poses (each seeing the same obstacles) with the
    given time steps; per step (memory before, memory after, recall, visibility)."""
    road, sensor, mm = scene
    obs = _scene_obstacles(rows)
    memory, t, out = OcclusionMemory(), 0.0, []
    for (x, y, h), dt in zip(poses, dts, strict=True):
        t += dt
        vis = sensor.view(np.array([x, y]), h, obs)
        new, recall = remember(mm, memory, vis, obs, t, sensor.config)
        out.append((memory, new, recall, vis))
        memory = new
    return out


def _points_in(area, n: int, rng) -> np.ndarray:
    """Its vertices and n random points inside an area."""
    if area.is_empty:
        return np.zeros((0, 2))
    x0, y0, x1, y1 = area.bounds
    pts = rng.uniform([x0, y0], [x1, y1], size=(20 * n, 2))
    pts = pts[shapely.contains_xy(area, pts[:, 0], pts[:, 1])][:n]
    return np.vstack([shapely.get_coordinates(area), pts])


def _covered(iv: np.ndarray, a: float, b: float) -> bool:
    return bool(np.any((iv[:, 0] <= a + 1e-9) & (iv[:, 1] >= b - 1e-9)))


def _clear_upstream(mm, agent, prev: Stretches, lid: int, s: float, r: float) -> bool:
    """Independently: no point less than r upstream of (lid, s), along every way in, lies
    outside the previous stretches (and the way never leaves the map)."""
    iv = prev.on(lid)
    if s - r >= -1e-9:
        return _covered(iv, max(s - r, 0.0), s)
    if not _covered(iv, 0.0, s):
        return False
    ways = mm.preds[agent].get(lid, ())
    return bool(ways) and all(
        _clear_upstream(mm, agent, prev, p, mm.length_of[p], r - s) for p in ways
    )


def _check_physics(scene, steps, dts, seed: int) -> None:
    road, sensor, mm = scene
    rng = np.random.default_rng(seed)
    for (before, after, recall, vis), dt in zip(steps, dts, strict=True):
        if before.time is None:
            continue
        # pedestrians, any direction: what is remembered beyond the visible area lies at
        # least v * dt inside what was known empty (or a static obstacle) before
        # (0.1 mm inside: the set operations leave slivers of rounding width along edges)
        kept = shapely.buffer(shapely.difference(after.pedestrian, vis.visible), -1e-4)
        # (closed by 1 um: where the visible area meets an obstacle, rounding leaves cracks)
        known = shapely.buffer(before.free, 1e-6)
        pts = _points_in(kept, 60, rng)
        if len(pts):
            p = shapely.points(pts)
            assert shapely.distance(known, p).max() <= TOL  # inside (up to overlay rounding)
            d = shapely.distance(shapely.boundary(known), p)
            assert d.min() >= V_PED * dt - 2 * TOL
        # bicycles and cars, along their lanelets: a remembered centre position was known
        # empty all the way upstream for as far as one drives in dt
        for agent in LANE_TYPES:
            now = after.stretches(agent)
            r = mm.speed[agent] * dt
            for lid in np.unique(now.lanelet).tolist():
                for a, b in subtract(now.on(lid), recall.seen.on(lid)):
                    for s in np.linspace(a, b, 5):
                        ok = _clear_upstream(mm, agent, before.stretches(agent), lid, s, r)
                        assert ok, (agent, lid, s)


@FAST
@given(
    poses=st.lists(street_pose, min_size=2, max_size=4),
    rows=st.lists(street_obstacle, max_size=4),
    dts=st.lists(st.floats(0.0, 1.5), min_size=4, max_size=4),
)
def test_street_memory_never_claims_what_a_road_user_could_reach(poses, rows, dts):
    dts = dts[: len(poses)]
    _check_physics(_street(), _steps(_street(), poses, rows, dts), dts, len(rows))


@FAST
@given(
    poses=st.lists(crossing_pose, min_size=2, max_size=4),
    rows=st.lists(
        st.tuples(st.floats(-30, 30), st.sampled_from([-1.75, 1.75]), st.just(0.0), st.just(6.0)),
        max_size=3,
    ),
    dts=st.lists(st.floats(0.05, 1.0), min_size=4, max_size=4),
)
def test_crossing_memory_never_claims_what_a_road_user_could_reach(poses, rows, dts):
    """The same on a lanelet graph: stretches refill through the lanelets leading in."""
    dts = dts[: len(poses)]
    _check_physics(_crossing(), _steps(_crossing(), poses, rows, dts), dts, len(poses))


@FAST
@given(
    poses=st.lists(street_pose, min_size=1, max_size=4),
    rows=st.lists(street_obstacle, max_size=4),
    dts=st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4),
)
def test_what_it_remembers_was_once_visible(poses, rows, dts):
    """A subset of what was ever visible (lanelet stretches: visible or under a detected
    static obstacle; the sensor drops overlay slivers below 1e-3 m^2 from every area)."""
    scene = _street()
    road, sensor, mm = scene
    steps = _steps(scene, poses, rows, dts[: len(poses)])
    ever = shapely.union_all([vis.visible for _, _, _, vis in steps])
    static = shapely.union_all([after.static for _, after, _, _ in steps])
    for _, after, _, _ in steps:
        assert shapely.difference(after.pedestrian, ever).area <= TOL
        for agent in LANE_TYPES:
            strips = mm.area_of(agent, after.stretches(agent))
            assert shapely.difference(strips, shapely.union(ever, static)).area <= 1e-2


def test_a_static_obstacle_no_longer_detected_is_no_longer_known_free():
    """A parked car's footprint counts as free of pedestrians while it is detected; once a
    truck (9 x 3.5 m at x = 12.5) hides it, it is not known free any more (the memory holds
    only what was seen)."""
    road, sensor, mm = _street()
    car = _scene_obstacles([(20.0, -2.75, 0.0, 0.0)])
    vis = sensor.view(np.array([5.0, 0.0]), 0.0, car)
    first, _ = remember(mm, OcclusionMemory(), vis, car, 0.0, sensor.config)
    fp = car.footprints[0]
    assert shapely.difference(fp, first.free).area < 1e-6  # known free: a car stands there
    truck = obstacles([(7, 12.5, -2.75, 0.0, 5.0, 9.0, 3.5, False)])
    vis2 = sensor.view(np.array([5.0, 0.0]), 0.0, truck)
    assert shapely.intersection(vis2.visible, fp).area < 1e-9  # the car is out of sight
    later, _ = remember(mm, first, vis2, truck, 0.1, sensor.config)
    assert shapely.intersection(later.free, fp).area < 1e-6
    ever = shapely.union(vis.visible, vis2.visible)
    assert shapely.difference(later.pedestrian, ever).area <= TOL


@FAST
@given(pose=street_pose, rows=st.lists(street_obstacle, max_size=4))
def test_without_memory_nothing_and_a_fresh_memory_places_the_same_phantoms(pose, rows):
    road = build_street()
    observer = Observer(road, ReferencePath.from_polyline(road.lanelets[1].center))
    ego = EgoState(pose[0], pose[1], pose[2], 5.0)
    obs = _scene_obstacles(rows)
    off = observer.observe(ego, obs)
    assert off.memory is None and off.recall is None and "memory" not in off.timings
    on = observer.observe(ego, obs, memory=OcclusionMemory())
    assert on.memory is not None and "memory" in on.timings
    # what is seen now the memoryless method leaves out already
    for name in ("kind", "agent", "cause", "lanelet"):
        np.testing.assert_array_equal(getattr(on.spawn, name), getattr(off.spawn, name))
    for name in ("x", "y", "heading"):
        np.testing.assert_allclose(getattr(on.spawn, name), getattr(off.spawn, name), atol=1e-9)


def test_the_closed_loop_carries_no_memory_unless_asked():
    from occluscope.core.simulation import SimConfig, simulate
    from occluscope.scenarios.generate import build

    run = simulate(build("parked-cars-pedestrian"), SimConfig(max_time=0.5))
    assert all(f.recall is None and "memory" not in f.timings for f in run.frames)
    with pytest.raises(ValueError, match="occlusion module"):
        SimConfig(occlusion=False, memory=True)


@FAST
@given(h=st.floats(-np.pi, np.pi), r=st.floats(5.0, 80.0))
def test_the_pedestrian_area_is_only_cut_behind_the_ego_or_beyond_the_range(h, r):
    """What the memory keeps of its pedestrian area (`_ahead`): all that lies within the
    sensor range and no more than KEEP_BEHIND behind the ego, along its heading."""
    from occluscope.core.memory import KEEP_BEHIND, _ahead

    class Pose:  # the two fields _ahead reads of a Visibility
        origin, heading = np.array([3.0, -2.0]), h

    big = shapely.box(-200, -200, 200, 200)
    kept = _ahead(big, Pose, SensorConfig(radius=r))
    rng = np.random.default_rng(0)
    p = Pose.origin + rng.uniform(-r, r, size=(2000, 2))
    d = p - Pose.origin
    inside = (np.hypot(*d.T) <= r) & (d @ [np.cos(h), np.sin(h)] >= -KEEP_BEHIND)
    assert shapely.covers(kept, shapely.points(p[inside])).all()
    assert kept.area < big.area  # it does cut


@FAST
@given(
    a=st.lists(st.tuples(st.integers(1, 3), st.floats(0, 50), st.floats(0, 10)), max_size=6),
    b=st.lists(st.tuples(st.integers(1, 3), st.floats(0, 50), st.floats(0, 10)), max_size=6),
)
def test_stretch_union_and_difference_are_the_set_operations(a, b):
    def make(rows):
        rows = sorted((lid, s, s + w) for lid, s, w in rows)
        return union(Stretches(), Stretches(*(np.array(c) for c in zip(*rows, strict=True))))

    sa = make(a) if a else Stretches()
    sb = make(b) if b else Stretches()
    u = union(sa, sb)
    probe = np.linspace(-1, 61, 311)
    for lid in (1, 2, 3):
        ids = np.full(probe.shape, lid)
        inside_a, inside_b = sa.covers(ids, probe), sb.covers(ids, probe)
        np.testing.assert_array_equal(u.covers(ids, probe), inside_a | inside_b)
        d = subtract(u.on(lid), sb.on(lid))
        rest = Stretches(np.full(len(d), lid), d[:, 0], d[:, 1]) if len(d) else Stretches()
        inner = ~np.isin(np.round(probe, 9), np.round(sb.on(lid).ravel(), 9))
        np.testing.assert_array_equal(rest.covers(ids, probe)[inner], (inside_a & ~inside_b)[inner])
    assert np.all(np.diff(u.start)[np.diff(u.lanelet) == 0] > 0)


# ------------------------------------------------------------ hand case: a parked gap
#
# The street of roadkit (driving lane 1, y in [-1.75, 1.75]; parking lane 3, y in
# [-3.75, -1.75], the kerb at y = -3.75), two parked cars 4.5 x 2 m filling the parking
# lane: A at x = 30 (x in [27.75, 32.25]) and B at x = 37.25 (x in [35, 39.5]); the gap
# between them x in [32.25, 35], 2 m deep. Seen whole from beside it (33.6, 0) at t = 0.
# From (20, 0) car A hides the gap but for a sliver along the lane: the line across the
# path behind car A, x = 33, is visible down to y = -1.857; the memoryless pedestrian
# stands half a width below that, y = -2.107.

KERB = -3.75
GAP = shapely.box(32.25, KERB, 35.0, -1.75)
LINE_X = 32.25 + 0.5 + PED.width / 2  # the static spawn line behind car A


@cache
def _gap_street():
    road = build_street()
    observer = Observer(road, ReferencePath.from_polyline(road.lanelets[1].center))
    cars = obstacles([(1, 30.0, -2.75, 0.0, 0.0, 4.5, 2.0), (2, 37.25, -2.75, 0.0, 0.0, 4.5, 2.0)])
    seen = observer.observe(EgoState(33.6, 0.0, 0.0, 5.0), cars, memory=OcclusionMemory())
    return observer, cars, seen


def _from_behind(t: float, memory: bool = True):
    observer, cars, seen = _gap_street()
    ego = EgoState(20.0, 0.0, 0.0, 5.0, time=t)
    return observer.observe(ego, cars, memory=seen.memory if memory else None)


def _in_gap(spawn) -> np.ndarray:
    return np.flatnonzero(
        (spawn.kind == SpawnKind.STATIC) & shapely.contains_xy(GAP, spawn.x, spawn.y)
    )


def test_gap_seen_whole_from_beside_it():
    _, _, seen = _gap_street()
    assert shapely.difference(GAP, seen.visibility.visible).area < 1e-6
    assert shapely.difference(GAP, seen.recall.pedestrian_clear).area < 1e-6


def test_memoryless_pedestrian_stands_at_the_visible_edge():
    sp = _from_behind(1.0, memory=False).spawn
    (i,) = _in_gap(sp)
    assert sp.x[i] == pytest.approx(LINE_X)
    assert sp.y[i] == pytest.approx(-1.75 - 1.75 * 0.75 / 12.25 - PED.width / 2, abs=1e-3)


@pytest.mark.parametrize("t", [0.3, 0.7, 1.0, 1.3])
def test_gap_stays_clear_from_the_kerb_up_at_pedestrian_speed(t):
    """At t the hidden part of the gap may hold a pedestrian only within v t of the kerb
    (the sidewalk): nobody can have walked farther in since it was seen empty."""
    obs = _from_behind(t)
    clear, visible = obs.recall.pedestrian_clear, obs.visibility.visible
    hidden = shapely.difference(GAP, visible)
    front = KERB + V_PED * t
    reachable = shapely.intersection(hidden, shapely.box(0, -10, 100, front - TOL))
    beyond = shapely.intersection(hidden, shapely.box(0, front + TOL, 100, 10))
    assert shapely.intersection(reachable, clear).area < 1e-6
    assert shapely.difference(beyond, clear).area < 1e-6
    assert beyond.area > 0.1  # the memory holds something here


def test_gap_refills_after_its_depth_over_pedestrian_speed():
    depth = 2.0  # kerb to lane edge
    before = _from_behind(depth / V_PED - 0.1)  # a 0.14 m strip along the lane is left
    after = _from_behind(depth / V_PED + 0.05)
    hidden = shapely.difference(GAP, before.visibility.visible)
    assert shapely.intersection(hidden, before.recall.pedestrian_clear).area > 0.03
    assert shapely.intersection(hidden, after.recall.pedestrian_clear).area < 1e-6


def test_phantom_comes_back_into_the_gap_from_the_kerb():
    """Too soon for a pedestrian to fit (0.5 m of it): the phantom goes behind the next car
    instead; then it stands where one could have got to, half a width inside; once the
    gap could be full again, where the memoryless method puts it."""
    early = _from_behind(0.2).spawn
    assert not len(_in_gap(early))
    assert np.any(early.x > 39.5)  # behind car B
    for t in (0.7, 1.0):
        sp = _from_behind(t).spawn
        (i,) = _in_gap(sp)
        assert sp.x[i] == pytest.approx(LINE_X)
        assert sp.y[i] == pytest.approx(KERB + V_PED * t - PED.width / 2, abs=1e-6)
    late, memoryless = _from_behind(2.0).spawn, _from_behind(2.0, memory=False).spawn
    np.testing.assert_allclose(late.x, memoryless.x, atol=1e-9)
    np.testing.assert_allclose(late.y, memoryless.y, atol=1e-9)


@pytest.mark.parametrize("y", [-3.5, -3.0, KERB + V_PED * 1.0 - PED.length / 2])
def test_a_pedestrian_hidden_where_one_could_have_come_is_still_covered(y):
    """At t = 1 s a real pedestrian waits in the part of the gap it could have reached
    (the last one right at the front): it is not detected, the memory does not claim its
    footprint, and the phantom stands at least as near to the path as it does (the near
    edges: the phantom's centre is half its width inside the area that could hold one)."""
    observer, cars, _ = _gap_street()
    kind, static = np.array([int(AgentType.PEDESTRIAN)]), np.array([False])
    walker = ObstacleSet.from_arrays(
        [9], [33.8], [y], [np.pi / 2], [0.0], PED.length, PED.width, kind, static
    )
    truth = ObstacleSet.concat([cars, walker])
    _, _, seen_mask = observer.detect(EgoState(20.0, 0.0, 0.0, 5.0, time=1.0), truth)
    assert not seen_mask[-1]
    obs = _from_behind(1.0)
    fp = walker.footprints[0]
    assert shapely.intersection(fp, obs.recall.pedestrian_clear).area < 1e-9
    (i,) = _in_gap(obs.spawn)
    near_edge = float(obs.spawn.y[i]) + PED.width / 2
    assert near_edge >= fp.bounds[3] - 1e-6


# ------------------------------------------------------ hand case: a lane refills
#
# Eastbound lanelets 1 (x in [0, 60]) -> 2 (x in [60, 120]), centre y = 0 (lanelet 1 enters
# the map); the ego drives the westbound lanelet 3 (y = 3.5). The memory cuts lanelets
# into 1 m cells and counts a cell in range when a disc around it (radius
# sqrt(0.5^2 + 1.75^2) = 1.82 m about its centre) is: a 20 m sensor at (60, 3.5) sees
# lanelet 1 from s = 42 (cell [42, 43]: sqrt(17.5^2 + 3.5^2) + 1.82 = 19.67 m) and
# lanelet 2 up to s = 18 (cell [17, 18]); from (110, 3.5) nothing of lanelet 1.


@cache
def _lane_road():
    lls = {
        1: make_lanelet(1, straight((0.0, 0.0), 0.0, 60.0), LANE),
        2: make_lanelet(2, straight((60.0, 0.0), 0.0, 60.0), LANE),
        3: make_lanelet(3, straight((120.0, 3.5), np.pi, 120.0), LANE),
    }
    connect(lls, [(1, 2)])
    road = road_map(lls)
    cfg = OcclusionConfig(sensor=SensorConfig(radius=20.0))
    observer = Observer(road, ReferencePath.from_polyline(lls[3].center), cfg)
    none = ObstacleSet.empty()
    first = observer.observe(EgoState(60.0, 3.5, np.pi, 8.0), none, memory=OcclusionMemory())
    return observer, first


def _lane_after(t: float):
    observer, first = _lane_road()
    ego = EgoState(110.0, 3.5, np.pi, 8.0, time=t)
    return observer.observe(ego, ObstacleSet.empty(), memory=first.memory)


def test_lane_seen_stretches():
    _, first = _lane_road()
    for agent in LANE_TYPES:
        s = first.memory.stretches(agent)
        np.testing.assert_allclose(s.on(1), [[42.0, 60.0]])
        np.testing.assert_allclose(s.on(2), [[0.0, 18.0]])


@pytest.mark.parametrize("t", [0.5, 1.0, 1.5, 2.5])
def test_lane_blind_spot_refills_from_upstream_at_the_phantom_speed(t):
    """Upstream of s = 42 on lanelet 1 anything may be: a car (10 m/s) or a bicycle
    (5 m/s) comes in from there, so the stretch loses v t at its upstream end; lanelet 2's
    stretch starts losing only once that front has crossed into it."""
    mem = _lane_after(t).memory
    for agent in LANE_TYPES:
        v = DEFAULT_AGENTS[agent].speed
        front = 42.0 + v * t
        s = mem.stretches(agent)
        want1 = [[front, 60.0]] if front < 60.0 else np.zeros((0, 2))
        np.testing.assert_allclose(s.on(1), want1)
        # (from (110, 3.5) it sees lanelet 2 from s = 32 on: a stretch of its own)
        np.testing.assert_allclose(s.on(2), [[max(0.0, front - 60.0), 18.0], [32.0, 60.0]])
        assert not mem.may_hold(agent, [1], [60.0])[0] or front >= 60.0
        assert mem.may_hold(agent, [1], [front - 0.01])[0]


def test_lane_entry_refills_even_when_seen_from_its_start():
    """A lanelet that nothing leads into (a map entry) loses from s = 0 too."""
    observer, _ = _lane_road()
    none = ObstacleSet.empty()
    near = observer.observe(EgoState(5.0, 3.5, np.pi, 8.0), none, memory=OcclusionMemory())
    start = near.memory.stretches(AgentType.CAR).on(1)
    assert start[0, 0] == 0.0
    later = observer.observe(EgoState(110.0, 3.5, np.pi, 8.0, time=0.4), none, memory=near.memory)
    assert later.memory.stretches(AgentType.CAR).on(1)[0, 0] == pytest.approx(4.0)


def test_memory_from_the_future_is_refused():
    observer, first = _lane_road()
    with pytest.raises(ValueError, match="newer"):
        observer.observe(
            EgoState(60.0, 3.5, np.pi, 8.0, time=-1.0), ObstacleSet.empty(), memory=first.memory
        )
