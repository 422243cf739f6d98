"""Occlusion memory: a blind spot that was seen empty stays empty until a hidden road user
could have reached it (after Foresee the Unseen, Sanchez et al. 2022, whose per-lane
shadows grow back only at the speed a hidden road user could move).

The paper's method is memoryless: every step it assumes the worst in every blind spot,
even one the ego looked into a moment ago. The memory is a value carried from step to step
(`OcclusionMemory`, passed in and returned, never held by an object): what was seen empty,
shrunk at every step by how far a hidden road user could have come since, at the phantom
speeds, from wherever one could have been:

- pedestrians, in any direction: from everything outside the remembered area, so from the
  unseen road (behind obstacles, behind the road boundary, beyond the sensor range), from
  off the road (the sidewalks and buildings that line it, which the road boundary hides:
  the paper's assumption) and from the detected road users (somebody may step out of a
  car); only the footprints of detected static obstacles are no source (nobody stands
  inside a parked car). Kept as an area.
- bicycles and cars, along their lanelets in the direction of travel: from every stretch
  of lanelet not known empty, through the lanelets leading in, and from the map's entries
  (a lanelet that no lanelet of the type leads into). Kept per lanelet as stretches of arc
  length where no hidden road user of the type travelling along the lanelet has its
  centre. Like the phantoms, they keep to their lanelets (no lane changes).

Seen empty means: with the default detection rule (any part of a road user touching the
visible area is detected), no part of a hidden road user lies in the visible area, so a
stretch of lanelet is seen empty where all of it is visible or covered by a detected static
obstacle. With `SensorConfig.min_visible_fraction` above 0 a road user may be partly
visible and still undetected: then what is seen counts only as far as such a road user
cannot reach into the visible area (its half-diagonal).

    memory = OcclusionMemory()                                     # nothing seen yet
    memory, recall = remember(mm, memory, visibility, detected, t)  # every step

`recall` tells the spawn search (`core.spawn`) where a road user of each type could be now,
and the view what the memory gains (`Recall.seen_empty`, the layer "memory").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from .sensor import SensorConfig, Visibility
from .shapes import EMPTY, overlay_polygons
from .spawn import _NOT_FOR_BICYCLES, _NOT_FOR_CARS, DEFAULT_AGENTS, AgentParams
from .types import AgentType, ObstacleSet
from .world import RoadMap

LANE_TYPES = (AgentType.BICYCLE, AgentType.CAR)
_POSE = ("ids", "x", "y", "heading", "length", "width")
MEMORY_TYPES = (AgentType.PEDESTRIAN, *LANE_TYPES)
_EPS = 1e-9  # m: stretches closer than this touch
KEEP_BEHIND = 10.0  # m: the pedestrian area is kept no farther behind the ego than this


@dataclass(frozen=True)
class Stretches:
    """Stretches of lanelets, K of them: lanelet (K,) ids, start and end (K,) arc lengths in
    m along each lanelet's centre line; sorted by lanelet, then start; disjoint."""

    lanelet: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    start: np.ndarray = field(default_factory=lambda: np.zeros(0))
    end: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        for name in ("lanelet", "start", "end"):
            a = np.asarray(getattr(self, name), dtype=np.int64 if name == "lanelet" else float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n(self) -> int:
        return self.lanelet.shape[0]

    @classmethod
    def _of(cls, lanelet: np.ndarray, start: np.ndarray, end: np.ndarray) -> Stretches:
        """From arrays already of the right types (no copies or checks: the hot path)."""
        out = object.__new__(cls)
        for name, a in (("lanelet", lanelet), ("start", start), ("end", end)):
            a.setflags(write=False)
            object.__setattr__(out, name, a)
        return out

    def on(self, lanelet: int) -> np.ndarray:
        """(k, 2) [start, end] rows of one lanelet."""
        at = self.lanelet == int(lanelet)
        return np.column_stack([self.start[at], self.end[at]])

    def covers(self, lanelet: np.ndarray, s: np.ndarray) -> np.ndarray:
        """(Q,) whether arc length s (Q,) m on lanelet (Q,) ids lies in a stretch."""
        lanelet = np.asarray(lanelet, dtype=np.int64).reshape(-1)
        s = np.asarray(s, dtype=float).reshape(-1)
        if not self.n:
            return np.zeros(lanelet.shape, bool)
        order = np.lexsort((self.start, self.lanelet))  # already sorted; kept for safety
        ln, st, en = self.lanelet[order], self.start[order], self.end[order]
        j = np.searchsorted(ln, lanelet, side="right") - 1  # last row of a lanelet <= id
        lo = np.searchsorted(ln, lanelet, side="left")
        out = np.zeros(lanelet.shape, bool)
        has = (j >= lo) & (j >= 0)
        for q in np.flatnonzero(has):  # a few phantom positions per step
            rows = slice(lo[q], j[q] + 1)
            k = np.searchsorted(st[rows], s[q], side="right") - 1
            out[q] = k >= 0 and s[q] <= en[rows][k]
        return out


@dataclass(frozen=True)
class OcclusionMemory:
    """What the ego has seen empty, as of `time` (s; None: nothing seen yet).

    free: the area that holds no part of a hidden pedestrian: seen empty, or covered by a
    detected static obstacle (nobody hides inside a parked car, so it is no source either);
    static: the footprints of the static obstacles detected at `time`, static_key: which
    ones, as (id, x, y, heading, length, width) rows (static obstacles never move: the same
    rows, the same footprints); lanes: per lane type (bicycle, car) the Stretches where no
    hidden road user of the type travelling along that lanelet has its centre.
    """

    time: float | None = None
    free: BaseGeometry = EMPTY
    static: BaseGeometry = EMPTY
    lanes: Mapping[AgentType, Stretches] = field(default_factory=dict)
    static_key: tuple = ()

    @property
    def pedestrian(self) -> BaseGeometry:
        """The area seen empty of pedestrians (`free` without the static obstacles): a
        subset of what was ever visible."""
        if self.static.is_empty:
            return self.free
        return overlay_polygons(shapely.difference(self.free, self.static))

    def stretches(self, agent: AgentType) -> Stretches:
        """The seen-empty stretches of a lane type (none if it has none)."""
        return self.lanes.get(AgentType(agent), Stretches())

    def may_hold(self, agent: AgentType, lanelet: np.ndarray, s: np.ndarray) -> np.ndarray:
        """(Q,) whether a hidden road user of a lane type could have its centre at arc
        length s (Q,) m along lanelet (Q,) ids now."""
        return ~self.stretches(agent).covers(lanelet, s)


@dataclass(frozen=True, eq=False)
class MemoryMap:
    """What the memory needs of a road map, built once per map (`MemoryMap.of`).

    speed: m/s per type, how fast a hidden one moves (its phantom speed; cars at the highest
    speed limit of the map where that is faster and `use_speed_limit`); reach: per type
    the half-diagonal of its phantom (m).

    Lanelets (those a bicycle or a car may use): ids (L,) sorted, lengths (L,); per lane
    type the ids it may use (`lanelets`), their predecessors among those (`preds`) and the
    union of their polygons (`area`); overlaps: per lanelet id, the ids of the lanelets
    whose polygons overlap its own (at intersections). Cells: each lanelet cut at
    cross-sections at most `step` m apart into pieces that together are its polygon: cells
    (C,) polygons in an STRtree, cell_lanelet (C,) position of the lanelet in ids, cell_s
    (C, 2) arc lengths (m) of the two cross-sections, cell_centre (C, 2) and cell_radius
    (C,) a disc around each; a lanelet's cells are consecutive.
    """

    road: RoadMap
    speed: Mapping[AgentType, float]
    reach: Mapping[AgentType, float]
    ids: np.ndarray
    length: np.ndarray
    lanelets: Mapping[AgentType, frozenset[int]]
    preds: Mapping[AgentType, Mapping[int, tuple[int, ...]]]
    area: Mapping[AgentType, BaseGeometry]
    overlaps: Mapping[int, tuple[int, ...]]
    cells: np.ndarray
    cell_tree: shapely.STRtree
    cell_lanelet: np.ndarray
    cell_s: np.ndarray
    cell_centre: np.ndarray
    cell_radius: np.ndarray
    length_of: Mapping[int, float]
    lane_mask: Mapping[AgentType, np.ndarray]

    @staticmethod
    def of(
        road: RoadMap,
        agents: Mapping[AgentType, AgentParams] = DEFAULT_AGENTS,
        use_speed_limit: bool = True,
        step: float = 1.0,
    ) -> MemoryMap:
        excluded = {AgentType.BICYCLE: _NOT_FOR_BICYCLES, AgentType.CAR: _NOT_FOR_CARS}
        lanelets = {
            a: frozenset(
                i for i, ll in road.lanelets.items() if not set(ll.types) & set(excluded[a])
            )
            for a in LANE_TYPES
        }
        usable = sorted(lanelets[AgentType.BICYCLE] | lanelets[AgentType.CAR])
        ids = np.array(usable, dtype=np.int64)
        lls = [road.lanelets[i] for i in usable]
        speed = {a: float(agents[a].speed) for a in MEMORY_TYPES}
        limits = [road.lanelets[i].speed_limit or 0.0 for i in lanelets[AgentType.CAR]]
        if use_speed_limit and limits:
            speed[AgentType.CAR] = max(speed[AgentType.CAR], float(max(limits)))
        preds = {
            a: {
                i: tuple(p for p in road.lanelets[i].predecessors if p in lanelets[a])
                for i in lanelets[a]
            }
            for a in LANE_TYPES
        }
        area = {
            a: shapely.union_all([road.lanelets[i].polygon for i in sorted(lanelets[a])])
            for a in LANE_TYPES
        }
        reach = {a: 0.5 * float(np.hypot(agents[a].length, agents[a].width)) for a in MEMORY_TYPES}
        cells, cs, owner = [], [], []
        for k, ll in enumerate(lls):
            n = max(int(np.ceil(ll.length / step)), 1) + 1
            cuts = np.linspace(0.0, ll.length, n)
            cells += [_strip(ll, a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
            cs.append(np.column_stack([cuts[:-1], cuts[1:]]))
            owner.append(np.full(n - 1, k))
        cells_a = np.array(cells, dtype=object)
        xy, which = shapely.get_coordinates(cells_a, return_index=True)
        lo = np.column_stack([np.minimum.reduceat(xy[:, i], _firsts(which)) for i in (0, 1)])
        hi = np.column_stack([np.maximum.reduceat(xy[:, i], _firsts(which)) for i in (0, 1)])
        return MemoryMap(
            road=road,
            speed=speed,
            reach=reach,
            ids=ids,
            length=np.array([ll.length for ll in lls]),
            lanelets=lanelets,
            preds=preds,
            area=area,
            overlaps=_overlaps(ids, np.array([ll.polygon for ll in lls], dtype=object)),
            cells=cells_a,
            cell_tree=shapely.STRtree(cells_a),
            cell_lanelet=np.concatenate(owner) if owner else np.zeros(0, np.int64),
            cell_s=np.concatenate(cs) if cs else np.zeros((0, 2)),
            cell_centre=(lo + hi) / 2,
            cell_radius=np.hypot(*((hi - lo) / 2).T),
            length_of={int(i): ll.length for i, ll in zip(ids, lls, strict=True)},
            lane_mask={a: np.isin(ids, sorted(lanelets[a])) for a in LANE_TYPES},
        )

    def strip(self, lanelet: int, a: float, b: float) -> BaseGeometry:
        """The part of a lanelet (id) between its cross-sections at arc lengths a < b m."""
        return _strip(self.road.lanelets[int(lanelet)], a, b)

    def area_of(self, agent: AgentType, stretches: Stretches) -> BaseGeometry:
        """The stretches as one area (the strips of their lanelets)."""
        strips = [
            self.strip(lid, a, b)
            for lid, a, b in zip(stretches.lanelet, stretches.start, stretches.end, strict=True)
        ]
        return shapely.union_all(strips) if strips else EMPTY


def _firsts(which: np.ndarray) -> np.ndarray:
    """Where each run of equal values of a sorted index array starts."""
    if not len(which):
        return np.zeros(0, np.int64)
    return np.flatnonzero(np.concatenate([[True], which[1:] != which[:-1]]))


def _at(line: np.ndarray, cs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(n, 2) points of a boundary polyline (K, 2) at centre arc lengths s (n,), its
    vertices matched to the centre line's (cs, K)."""
    return np.column_stack([np.interp(s, cs, line[:, 0]), np.interp(s, cs, line[:, 1])])


def _strip(ll, a: float, b: float) -> BaseGeometry:
    """The part of a lanelet between the cross-sections at arc lengths a < b (m), its
    boundaries' vertices in between kept."""
    cs = ll.center_s
    s = np.concatenate([[a], cs[(cs > a + 1e-9) & (cs < b - 1e-9)], [b]])
    poly = shapely.Polygon(np.vstack([_at(ll.left, cs, s), _at(ll.right, cs, s)[::-1]]))
    return poly if poly.is_valid else shapely.make_valid(poly)


def _overlaps(ids: np.ndarray, polys: np.ndarray) -> dict[int, tuple[int, ...]]:
    """Per lanelet id, the lanelets whose polygons overlap its own by more than 1e-3 m^2."""
    if not len(polys):
        return {}
    pa, pb = shapely.STRtree(polys).query(polys, predicate="intersects")
    pa, pb = pa[pa < pb], pb[pa < pb]
    big = shapely.area(shapely.intersection(polys[pa], polys[pb])) > 1e-3
    out: dict[int, list[int]] = {}
    for u, v in zip(ids[pa[big]].tolist(), ids[pb[big]].tolist(), strict=True):
        out.setdefault(u, []).append(v)
        out.setdefault(v, []).append(u)
    return {k: tuple(v) for k, v in out.items()}


@dataclass(frozen=True, eq=False)
class Recall:
    """What the memory says at one step.

    pedestrian_clear: where no part of a hidden pedestrian can be (the memory's `free`
    area: the visible area, what was seen empty and the detected static obstacles);
    memory: the state after this step, which says where bicycles and cars could be
    (`OcclusionMemory.may_hold`); seen: the stretches seen empty at this step; map: the
    memory's map look-ups (for `seen_empty`).
    """

    pedestrian_clear: BaseGeometry
    memory: OcclusionMemory
    seen: Stretches
    map: MemoryMap

    def seen_empty(self, occluded: BaseGeometry, visible: BaseGeometry) -> BaseGeometry:
        """The part of the occluded area that holds no part of a hidden road user of any
        type now: what the memory gains over the memoryless method (for the view; a
        pure function of its inputs)."""
        out = overlay_polygons(shapely.intersection(occluded, self.pedestrian_clear))
        for agent in LANE_TYPES:
            if out.is_empty:
                return EMPTY
            reach = self.map.reach[agent]
            # where one could have its centre near here: on its lanelets, neither visible
            # nor remembered empty (unless an overlapping lanelet could hold one there);
            # its body reaches `reach` from there
            near = shapely.intersection(shapely.buffer(out, reach), self.map.area[agent])
            known = shapely.union(visible, self._remembered(agent))
            centres = shapely.difference(near, known)
            if not centres.is_empty:
                grown = shapely.buffer(centres, reach, join_style="mitre")
                out = overlay_polygons(shapely.difference(out, grown))
        return out

    def could_hold(self, occluded: BaseGeometry, visible: BaseGeometry) -> BaseGeometry:
        """The part of the occluded area where some hidden road user could be now."""
        return overlay_polygons(shapely.difference(occluded, self.seen_empty(occluded, visible)))

    def _remembered(self, agent: AgentType) -> BaseGeometry:
        """The lanelet strips known to hold no centre of a lane type beyond those seen now,
        less where an overlapping lanelet could hold one (a road user travelling along it)."""
        mm, now = self.map, self.memory.stretches(agent)
        seen = self.seen
        out = []
        for lid in np.unique(now.lanelet).tolist():
            for a, b in subtract(now.on(lid), seen.on(lid) if lid in mm.lanelets[agent] else _NO):
                strip = mm.strip(lid, a, b)
                for o in mm.overlaps.get(lid, ()):
                    if o in mm.lanelets[agent]:
                        full = np.array([[0.0, float(mm.road.lanelets[o].length)]])
                        for c, d in subtract(full, now.on(o)):
                            strip = shapely.difference(strip, mm.strip(o, c, d))
                out.append(strip)
        return shapely.union_all(out) if out else EMPTY


_NO = np.zeros((0, 2))


def subtract(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(k, 2) stretches a minus b, both (.., 2) sorted and disjoint, on one lanelet."""
    if not len(a) or not len(b):
        return a
    cut = b.tolist()
    out = []
    for s0, s1 in a.tolist():
        lo = s0
        for t0, t1 in cut:
            if t1 <= lo + _EPS or t0 >= s1 - _EPS:
                continue
            if t0 > lo + _EPS:
                out.append((lo, t0))
            lo = max(lo, t1)
            if lo >= s1 - _EPS:
                break
        if lo < s1 - _EPS:
            out.append((lo, s1))
    return np.array(out).reshape(-1, 2)


def union(a: Stretches, b: Stretches) -> Stretches:
    """The stretches covered by a or b (overlapping and touching ones joined). Plain
    Python: a step holds a few dozen stretches, too few for numpy to pay off."""
    rows = sorted(
        [*zip(a.lanelet.tolist(), a.start.tolist(), a.end.tolist(), strict=True)]
        + [*zip(b.lanelet.tolist(), b.start.tolist(), b.end.tolist(), strict=True)]
    )
    out: list[list] = []
    for lid, s0, s1 in rows:
        if s1 <= s0 + _EPS:
            continue
        if out and out[-1][0] == lid and s0 <= out[-1][2] + _EPS:
            if s1 > out[-1][2]:
                out[-1][2] = s1
        else:
            out.append([lid, s0, s1])
    return _rows(out)


def _rows(rows: list) -> Stretches:
    """Stretches from [lanelet, start, end] rows (sorted and disjoint)."""
    if not rows:
        return Stretches()
    ln, st, en = zip(*rows, strict=True)
    return Stretches._of(np.array(ln, np.int64), np.array(st), np.array(en))


# ----------------------------------------------------------------------------- update


def remember(
    mm: MemoryMap,
    memory: OcclusionMemory,
    vis: Visibility,
    detected: ObstacleSet,
    time: float,
    sensor: SensorConfig | None = None,
) -> tuple[OcclusionMemory, Recall]:
    """The memory at `time` (s) after seeing `vis` with the `detected` obstacles, from the
    memory of an earlier time: what it held, shrunk by how far a hidden road user could
    have come since, plus what is seen empty now; and what it says (`Recall`)."""
    sensor = sensor or SensorConfig()
    if memory.time is not None and time < memory.time - 1e-9:
        raise ValueError(f"memory of t = {memory.time:g} s is newer than the step at {time:g} s")
    dt = 0.0 if memory.time is None else max(time - memory.time, 0.0)
    fps = np.array(detected.footprints, dtype=object)
    still = detected.static
    key = tuple(map(tuple, np.column_stack([getattr(detected, a)[still] for a in _POSE]).tolist()))
    static = memory.static  # the same static obstacles: the same area, not rebuilt
    kept = _shrink(_ahead(memory.free, vis, sensor), mm.speed[AgentType.PEDESTRIAN] * dt)
    if key != memory.static_key:
        static = shapely.union_all(fps[still]) if still.any() else EMPTY
        if not memory.static.is_empty and not kept.is_empty:
            # what is no longer seen to be a static obstacle is no longer known free
            gone = shapely.difference(memory.static, static)
            kept = overlay_polygons(shapely.difference(kept, gone))
    # A partly visible road user may go undetected (min_visible_fraction > 0): then only
    # what lies deeper inside the visible area than it reaches counts as seen.
    partial = sensor.min_visible_fraction > 0
    seen_ped = _shrink(vis.visible, mm.reach[AgentType.PEDESTRIAN] if partial else 0.0)
    free = seen_ped if kept.is_empty else shapely.union(kept, seen_ped)
    if not static.is_empty:  # (one at a time: cheaper than all three at once)
        free = shapely.union(free, static)
    free = overlay_polygons(free)
    moving = fps[~detected.static] if detected.n else fps
    grow = max(mm.reach[a] for a in LANE_TYPES) if partial else 0.0
    seen, pos = _seen_stretches(mm, vis, moving, sensor, grow)
    lanes = {}
    for agent in LANE_TYPES:
        prev = memory.lanes.get(agent, Stretches())
        mine = mm.lane_mask[agent][pos]
        now = Stretches._of(seen.lanelet[mine], seen.start[mine], seen.end[mine])
        lanes[agent] = union(_erode_lanes(mm, agent, prev, mm.speed[agent] * dt), now)
    new = OcclusionMemory(time, free, static, lanes, key)
    return new, Recall(free, new, seen, mm)


def _ahead(area: BaseGeometry, vis: Visibility, sensor: SensorConfig) -> BaseGeometry:
    """The area within the box around what lies in the sensor's range and at most
    KEEP_BEHIND m behind the ego (along its heading): only there can a phantom still be
    placed, and leaving the rest out only forgets (and keeps the area small: what the ego
    drives away from piles up edges every step)."""
    if area.is_empty:
        return area
    (ox, oy), r, b = vis.origin, sensor.radius, KEEP_BEHIND
    c, s = math.cos(vis.heading), math.sin(vis.heading)
    # the disc's extreme points that lie ahead of the cut, and the cut's ends on the disc
    half = math.sqrt(max(r * r - b * b, 0.0))
    xs = [ox - b * c - half * s, ox - b * c + half * s]
    ys = [oy - b * s + half * c, oy - b * s - half * c]
    xs += [ox + r * e for e in (1, -1) if r * e * c >= -b]
    ys += [oy + r * e for e in (1, -1) if r * e * s >= -b]
    return shapely.clip_by_rect(area, min(xs), min(ys), max(xs), max(ys))


def _shrink(area: BaseGeometry, d: float) -> BaseGeometry:
    """The area shrunk by d m, never by less (mitre joins lie outside the true offset)."""
    if area.is_empty or d <= 0:
        return area
    return overlay_polygons(shapely.buffer(area, -d, join_style="mitre"))


def _erode_lanes(mm: MemoryMap, agent: AgentType, prev: Stretches, r: float) -> Stretches:
    """The seen-empty stretches after road users of a lane type travelled r m along the
    lanelets from wherever one could have been: each stretch loses r m at its upstream end,
    less at a lanelet's start where every lanelet leading in ends in an empty stretch."""
    if not prev.n or r <= 0:
        return prev
    rows = [*zip(prev.lanelet.tolist(), prev.start.tolist(), prev.end.tolist(), strict=True)]
    last = {lid: (s0, s1) for lid, s0, s1 in rows}  # rows are sorted: each lanelet's last
    preds = mm.preds[agent]
    length = mm.length_of

    def free_before(lid: int, need: float) -> float:
        """m known empty upstream of the lanelet's start on every way in (<= need)."""
        ways = preds.get(lid, ())
        if not ways:
            return 0.0  # a map entry: anyone may come in
        best = need
        for p in ways:
            tail = last.get(p)
            if tail is None or tail[1] < length[p] - _EPS:
                return 0.0
            run = length[p] - tail[0]
            if tail[0] <= _EPS and run < best:
                run += free_before(p, best - run)
            best = min(best, run)
        return best

    out = []
    for lid, s0, s1 in rows:
        start = max(0.0, r - free_before(lid, r)) if s0 <= _EPS else s0 + r
        if start < s1 - _EPS:
            out.append((lid, start, s1))
    return _rows(out)


def _seen_stretches(
    mm: MemoryMap, vis: Visibility, moving: np.ndarray, sensor: SensorConfig, grow: float
) -> tuple[Stretches, np.ndarray]:
    """The stretches seen empty of bicycle and car centres now, and the position of each
    one's lanelet in mm.ids: runs of cells inside the sensor range that meet no occluded
    area and no detected road user that may move (each grown by `grow` m)."""
    none = (Stretches(), np.zeros(0, np.int64))
    if not len(mm.cells) or vis.in_range.is_empty:
        return none
    d = mm.cell_centre - vis.origin
    ok = np.hypot(d[:, 0], d[:, 1]) + mm.cell_radius <= sensor.radius
    if not ok.any():
        return none
    parts = [*shapely.get_parts(vis.occluded_obstacles), *shapely.get_parts(vis.occluded_boundary)]
    parts += list(moving)
    if sensor.fov < 360:
        parts.append(_outside_sector(vis.origin, vis.heading, sensor))
    hidden = np.array([p for p in parts if not p.is_empty], dtype=object)
    if len(hidden):
        if grow > 0:
            hidden = shapely.buffer(hidden, grow, join_style="mitre")
        _, hit = mm.cell_tree.query(hidden, predicate="intersects")
        ok[hit] = False
    k = np.flatnonzero(ok)
    if not len(k):
        return none
    lane = mm.cell_lanelet[k]
    first = np.ones(len(k), bool)
    first[1:] = (np.diff(k) != 1) | (np.diff(lane) != 0)
    first = np.flatnonzero(first)
    last = np.append(first[1:] - 1, len(k) - 1)
    pos = lane[first]
    return Stretches._of(mm.ids[pos], mm.cell_s[k[first], 0], mm.cell_s[k[last], 1]), pos


def _outside_sector(origin: np.ndarray, heading: float, sensor: SensorConfig) -> BaseGeometry:
    """The part of the sensor's disc outside its opening angle."""
    half = np.radians(sensor.fov) / 2
    a = heading + np.linspace(half, 2 * np.pi - half, 64)
    arc = origin + 1.01 * sensor.radius * np.column_stack([np.cos(a), np.sin(a)])
    return shapely.Polygon(np.vstack([origin, arc]))
