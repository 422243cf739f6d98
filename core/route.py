"""Route over the lanelet graph, the reference path and its Frenet frame.

The reference path is a smooth polyline resampled at a fixed arc-length spacing, with
heading and curvature per vertex. Conversions between Cartesian (x, y) and Frenet (s, d)
are vectorised over arrays of points; d is positive to the left of the path.
"""

from __future__ import annotations

import heapq
import warnings
from dataclasses import dataclass

import numpy as np
import shapely

from . import frenet_kernels
from .metrics import _jit
from .shapes import wrap_angle
from .types import _arr
from .world import Goal, RoadMap

START_TOLERANCE = 0.5  # m: how far off every lanelet a start may lie and still use it
GOAL_MIN_OVERLAP = 0.05  # m^2: a goal area must cover more of a lanelet to make it a goal
GOAL_SHARE = 0.2  # ... and at least this share of the largest overlap of any lanelet


class RouteWarning(UserWarning):
    """A route was found, but not the one asked for (e.g. the goal is unreachable)."""


class RouteError(ValueError):
    """No route or reference path can be built."""


def _resample(xy: np.ndarray, spacing: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    xy = xy[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    if s[-1] <= spacing:
        raise RouteError(f"reference path is too short ({s[-1]:.2f} m)")
    n = int(np.ceil(s[-1] / spacing)) + 1
    si = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(si, s, xy[:, 0]), np.interp(si, s, xy[:, 1])])


def _smooth(xy: np.ndarray, sigma_pts: float) -> np.ndarray:
    """Gaussian smoothing of a polyline's vertices with its end points held fixed."""
    if sigma_pts <= 0:
        return xy
    half = int(np.ceil(3 * sigma_pts))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma_pts) ** 2)
    k /= k.sum()
    # Reflect about the end points (point reflection) so straight ends stay straight.
    head = 2 * xy[0] - xy[1 : half + 1][::-1]
    tail = 2 * xy[-1] - xy[-half - 1 : -1][::-1]
    padded = np.vstack([head, xy, tail])
    out = np.column_stack([np.convolve(padded[:, i], k, mode="valid") for i in range(2)])
    out[0], out[-1] = xy[0], xy[-1]
    return out


_BLOCK = 16  # segments per block of to_frenet's nearest-segment search


def _run_starts(a: np.ndarray) -> np.ndarray:
    """(K,) True where a run of equal values of a (K,) begins."""
    new = np.empty(a.shape, dtype=bool)
    if a.size:
        new[0] = True
        np.not_equal(a[1:], a[:-1], out=new[1:])
    return new


def _segment_blocks(xy: np.ndarray) -> tuple[np.ndarray, ...]:
    """Bounding discs of runs of _BLOCK consecutive segments of the polyline xy (M, 2):
    centres x, y, radii, first segment and segment count per block."""
    m = len(xy) - 1
    start = np.arange(0, m, _BLOCK)
    count = np.minimum(start + _BLOCK, m) - start
    # each block's vertices: start .. start + count (inclusive), padded with its last one
    width = min(_BLOCK, m)
    k = np.minimum(start[:, None] + np.arange(width + 1)[None], (start + count)[:, None])
    vx, vy = xy[k, 0], xy[k, 1]
    cx = 0.5 * (vx.min(axis=1) + vx.max(axis=1))
    cy = 0.5 * (vy.min(axis=1) + vy.max(axis=1))
    rad = np.sqrt(np.max((vx - cx[:, None]) ** 2 + (vy - cy[:, None]) ** 2, axis=1))
    return cx, cy, rad, start, count


def _writable(a: np.ndarray) -> np.ndarray:
    """a as a writable C-contiguous float64 array (a copy only if it is not one)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


@dataclass(frozen=True)
class ReferencePath:
    """A resampled reference path.

    xy: (M, 2) vertices in m; s: (M,) arc length in m (s[0] = 0); heading: (M,) rad;
    kappa: (M,) curvature in 1/m (positive turning left); dkappa: (M,) in 1/m^2.
    """

    xy: np.ndarray
    s: np.ndarray
    heading: np.ndarray
    kappa: np.ndarray
    dkappa: np.ndarray

    def __post_init__(self) -> None:
        xy = _arr("xy", self.xy, ndim=2)
        m = xy.shape[0]
        if xy.shape[1] != 2 or m < 3:
            raise RouteError("reference path needs at least 3 points")
        object.__setattr__(self, "xy", xy)
        for name in ("s", "heading", "kappa", "dkappa"):
            object.__setattr__(self, name, _arr(name, getattr(self, name), shape=(m,)))
        if np.any(np.diff(self.s) <= 0):
            raise RouteError("reference path arc length must increase strictly")
        # Derived once: every sample() interpolates the continuous heading.
        hu = _arr("heading", np.unwrap(self.heading))
        object.__setattr__(self, "_heading_unwrapped", hu)
        object.__setattr__(self, "_heading_rate", np.diff(hu) / np.diff(self.s))
        abx, aby = np.diff(xy[:, 0]), np.diff(xy[:, 1])
        ab2 = abx * abx + aby * aby
        inv_ab2 = 1.0 / np.where(ab2 > 0.0, ab2, 1.0)
        segments = (xy[:-1, 0], xy[:-1, 1], abx, aby, inv_ab2, np.sqrt(ab2))
        object.__setattr__(self, "_segments", segments)
        object.__setattr__(self, "_blocks", _segment_blocks(xy))
        # writable contiguous copies for the kernels (numba compiles read-only arrays apart)
        path = (xy[:, 0], xy[:, 1], hu, self.s, self._heading_rate)
        object.__setattr__(self, "_kernel_path", tuple(np.array(a) for a in path))
        search = tuple(np.array(a) for a in segments + self._blocks)
        object.__setattr__(self, "_kernel_search", search)
        object.__setattr__(self, "_kernel_curvature", (np.array(self.kappa), np.array(self.dkappa)))

    @staticmethod
    def from_polyline(
        xy: np.ndarray, spacing: float = 0.5, smoothing: float = 1.0
    ) -> ReferencePath:
        """Resample a polyline (K, 2) at `spacing` m and smooth it with a Gaussian of
        `smoothing` m standard deviation; compute heading and curvature."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 2:
            raise RouteError(f"a polyline of shape (K>=2, 2) is needed, got {xy.shape}")
        if not np.all(np.isfinite(xy)):
            raise RouteError("reference polyline has non-finite coordinates")
        pts = _resample(xy, spacing)
        pts = _smooth(pts, smoothing / spacing)
        pts = _resample(pts, spacing)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        dx = np.gradient(pts[:, 0], s)
        dy = np.gradient(pts[:, 1], s)
        heading = np.unwrap(np.arctan2(dy, dx))
        kappa = np.gradient(heading, s)
        kappa = _smooth(np.column_stack([kappa, kappa]), 1.0)[:, 0] if kappa.size > 8 else kappa
        dkappa = np.gradient(kappa, s)
        return ReferencePath(pts, s, wrap_angle(heading), kappa, dkappa)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @property
    def linestring(self) -> shapely.LineString:
        return shapely.LineString(self.xy)

    def sample(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """Interpolated (x, y, heading, kappa, dkappa) at arc lengths s (any shape); beyond
        the ends the path is extended along its end tangents."""
        s = np.asarray(s, dtype=np.float64)
        sc = np.clip(s, self.s[0], self.s[-1])
        x, y, h = self._pose(sc)
        over = s - sc
        x = x + over * np.cos(h)
        y = y + over * np.sin(h)
        k = np.interp(sc, self.s, self.kappa)
        dk = np.interp(sc, self.s, self.dkappa)
        return x, y, wrap_angle(h), k, dk

    def to_cartesian(self, s: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Points (..., 2) at Frenet coordinates s, d (same shape)."""
        x, y, h, _, _ = self.sample(s)
        d = np.asarray(d, dtype=np.float64)
        return np.stack([x - d * np.sin(h), y + d * np.cos(h)], axis=-1)

    def to_frenet(
        self, xy: np.ndarray, max_distance: float = np.inf, chunk: int = 256
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project points (..., 2) onto the path.

        Returns s, d (shape xy.shape[:-1]) and a mask `inside`, False where the foot of the
        perpendicular falls before the start or past the end of the path, or where |d|
        exceeds max_distance. Outside points still get the nearest-point values. Compiled
        (core.frenet_kernels), or its numpy twin `to_frenet_numpy` when kernels are off
        (which works on `chunk` points at a time).
        """
        if not _jit.enabled():
            return self.to_frenet_numpy(xy, max_distance, chunk)
        pts = np.asarray(xy, dtype=np.float64)
        shape = pts.shape[:-1]
        pts = _writable(pts.reshape(-1, 2))
        s, d, inside = frenet_kernels.project_kernel(*self._kernel_path, *self._kernel_search, pts)
        inside &= np.abs(d) <= max_distance
        return s.reshape(shape), d.reshape(shape), inside.reshape(shape)

    def to_frenet_numpy(
        self, xy: np.ndarray, max_distance: float = np.inf, chunk: int = 256
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Twin of to_frenet's kernel, vectorised over chunks of points."""
        pts = np.asarray(xy, dtype=np.float64)
        shape = pts.shape[:-1]
        pts = pts.reshape(-1, 2)
        ax, ay, abx, aby, inv_ab2, seglen = self._segments
        last = len(ax) - 1
        bcx, bcy, brad, bstart, bcount = self._blocks
        s_out = np.empty(len(pts))
        d_out = np.empty(len(pts))
        inside = np.empty(len(pts), dtype=bool)
        for i in range(0, len(pts), chunk):  # chunks bound memory, not a per-point loop
            px, py = pts[i : i + chunk, 0], pts[i : i + chunk, 1]
            # Blocks of segments whose bounding disc may hold the nearest point: nearer
            # than the best upper bound over all blocks (plus rounding slack). Every other
            # segment is farther than the nearest one, so the choice (the first segment of
            # smallest distance) is the same as over all segments.
            dbx = px[:, None] - bcx[None]
            dby = py[:, None] - bcy[None]
            db = np.sqrt(dbx * dbx + dby * dby)
            ub = np.min(db + brad[None], axis=1)
            qb, kb = np.nonzero(db - brad[None] <= (ub + 1e-6 * (1.0 + ub))[:, None])
            cnt = bcount[kb]
            total = int(cnt.sum())
            q = np.repeat(qb, cnt)
            j = np.repeat(bstart[kb] - (np.cumsum(cnt) - cnt), cnt) + np.arange(total)
            apx = px[q] - ax[j]
            apy = py[q] - ay[j]
            u = (apx * abx[j] + apy * aby[j]) * inv_ab2[j]
            uc = np.clip(u, 0.0, 1.0)
            fx = apx - uc * abx[j]
            fy = apy - uc * aby[j]
            dist2 = fx * fx + fy * fy
            jb = np.zeros(len(px), dtype=np.int64)  # no candidate (NaN point): segment 0
            if total:
                new = _run_starts(q)
                best = np.minimum.reduceat(dist2, np.flatnonzero(new))
                at_min = np.flatnonzero(dist2 == best[np.cumsum(new) - 1])
                first = at_min[_run_starts(q[at_min])]
                jb[q[first]] = j[first]
            # the chosen segment's values, by the same arithmetic as above
            apx = px - ax[jb]
            apy = py - ay[jb]
            uj = (apx * abx[jb] + apy * aby[jb]) * inv_ab2[jb]
            ucj = np.clip(uj, 0.0, 1.0)
            fx = apx - ucj * abx[jb]
            fy = apy - ucj * aby[jb]
            cross = abx[jb] * apy - aby[jb] * apx
            s_out[i : i + chunk] = self.s[jb] + np.clip(uj, 0, 1) * seglen[jb]
            d_out[i : i + chunk] = np.sign(cross) * np.sqrt(fx * fx + fy * fy)
            before = (jb == 0) & (uj < 0)
            after = (jb == last) & (uj > 1)
            inside[i : i + chunk] = ~(before | after)
        # The nearest point on the polyline is the foot of a segment's normal, but
        # to_cartesian offsets along the normal of the heading interpolated between
        # vertices; on a curve the two differ by d times half a segment's turn. Refine s
        # (Newton steps on (p - c(s)) . t(s) = 0) so that the conversions invert each other.
        m = inside
        if np.any(m):
            s_m, d_m = self.refine_numpy(pts[m], s_out[m])
            s_out[m], d_out[m] = s_m, d_m
        inside &= np.abs(d_out) <= max_distance
        return s_out.reshape(shape), d_out.reshape(shape), inside.reshape(shape)

    def _pose(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x, y and unwrapped heading at arc lengths s inside [s[0], s[-1]]."""
        return (
            np.interp(s, self.s, self.xy[:, 0]),
            np.interp(s, self.s, self.xy[:, 1]),
            np.interp(s, self.s, self._heading_unwrapped),
        )

    def refine(self, p: np.ndarray, s: np.ndarray, iters: int = 4) -> tuple[np.ndarray, ...]:
        """Newton steps on (p - c(s)) . t(s) = 0 from arc lengths s (K,) for points p (K, 2)
        inside the path's span, until converged or `iters` steps: (s, d) such that
        to_cartesian(s, d) gives p back. Compiled, or `refine_numpy` when kernels are off."""
        if not _jit.enabled():
            return self.refine_numpy(p, s, iters)
        p, s = _writable(p), _writable(s)
        return frenet_kernels.refine_kernel(*self._kernel_path, p, s, int(iters))

    def refine_numpy(self, p: np.ndarray, s: np.ndarray, iters: int = 4) -> tuple[np.ndarray, ...]:
        """Twin of refine's kernel."""
        dh = self._heading_rate
        last = len(dh) - 1
        lo, hi = self.s[0], self.s[-1]
        px, py = p[:, 0], p[:, 1]
        for _ in range(iters):
            x, y, h = self._pose(s)
            c, sn = np.cos(h), np.sin(h)
            rx, ry = px - x, py - y
            along = rx * c + ry * sn
            if np.max(np.abs(along)) < 1e-12:  # converged: further steps change nothing
                break
            d = ry * c - rx * sn
            k = dh[np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, last)]
            s = np.clip(s + along / np.maximum(1.0 - k * d, 0.1), lo, hi)
        x, y, h = self._pose(s)
        d = (py - y) * np.cos(h) - (px - x) * np.sin(h)
        return s, d


# ---------------------------------------------------------------------------------------
# Routing on the lanelet graph


def start_lanelets(road: RoadMap, xy: np.ndarray, heading: float) -> list[int]:
    """Every lanelet that could hold the start: those containing xy (or, when none does,
    those within START_TOLERANCE m of it) whose direction there differs from heading by
    less than 90 degrees, best heading match first."""
    cands = road.lanelets_at(xy)
    if not cands:
        pt = shapely.Point(float(xy[0]), float(xy[1]))
        cands = [
            lid for lid, ll in road.lanelets.items() if ll.polygon.distance(pt) <= START_TOLERANCE
        ]
    if not cands:
        raise RouteError(f"position ({xy[0]:.2f}, {xy[1]:.2f}) is not on any lanelet")
    err = {
        lid: abs(float(wrap_angle(_lanelet_heading_at(road.lanelets[lid].center, xy) - heading)))
        for lid in cands
    }
    ahead = sorted((lid for lid in cands if err[lid] < np.pi / 2), key=lambda i: err[i])
    return ahead or [min(cands, key=lambda i: err[i])]


def start_lanelet(road: RoadMap, xy: np.ndarray, heading: float) -> int:
    """The lanelet containing xy whose direction best matches heading."""
    return start_lanelets(road, xy, heading)[0]


def _lanelet_heading_at(center: np.ndarray, xy: np.ndarray) -> float:
    d = np.linalg.norm(center - xy, axis=1)
    i = int(np.clip(np.argmin(d), 0, len(center) - 2))
    v = center[i + 1] - center[i]
    return float(np.arctan2(v[1], v[0]))


def goal_lanelets(road: RoadMap, goal: Goal) -> set[int]:
    """Lanelets that satisfy the goal's position part (empty when the goal is time-only):
    the goal's own lanelets when it names them, else those that hold a fair share of the
    goal area (at least GOAL_SHARE of the largest overlap of any lanelet): a lanelet that
    only shares a boundary or a sliver with the area is not where the goal is."""
    ids = {lid for lid in goal.lanelets if lid in road.lanelets}
    if ids or goal.area is None or goal.area.is_empty:
        return ids
    overlap = {
        lid: ll.polygon.intersection(goal.area).area
        for lid, ll in road.lanelets.items()
        if ll.polygon.intersects(goal.area)
    }
    if not overlap:
        return ids
    need = max(GOAL_MIN_OVERLAP, GOAL_SHARE * max(overlap.values()))
    return {lid for lid, a in overlap.items() if a >= need}


def plan_route(
    road: RoadMap,
    start: int | list[int],
    goals: set[int],
    lane_change_cost: float = 15.0,
) -> list[int]:
    """Cheapest lanelet sequence from a start lanelet (or the cheapest of several: an
    intersection entry split into left / straight / right lanelets) to any goal lanelet
    (Dijkstra). Edges: successors (cost = length of the lanelet left behind) and changes
    to a same-direction neighbour (a fixed cost). Without goal lanelets the route follows
    the straightest successors for up to 300 m. RouteError if no start reaches a goal."""
    starts = [start] if isinstance(start, int) else list(dict.fromkeys(start))
    if not goals:
        return _straight_ahead(road, starts[0], 300.0)
    for s0 in starts:
        if s0 in goals:
            return [s0]
    dist = dict.fromkeys(starts, 0.0)
    prev: dict[int, int] = {}
    # ties between starts go to the earlier one (the better heading match)
    heap = [(0.0, i, s0) for i, s0 in enumerate(starts)]
    heapq.heapify(heap)
    origin = {s0: s0 for s0 in starts}
    while heap:
        c, order, lid = heapq.heappop(heap)
        if lid in goals:
            path = [lid]
            while path[-1] != origin[lid]:
                path.append(prev[path[-1]])
            return path[::-1]
        if c > dist.get(lid, np.inf):
            continue
        ll = road.lanelets[lid]
        edges = [(n, ll.length) for n in ll.successors]
        edges += [
            (n, lane_change_cost) for n in (ll.left_neighbor, ll.right_neighbor) if n is not None
        ]
        for n, w in edges:
            if n not in road.lanelets:
                continue
            nc = c + w
            if nc < dist.get(n, np.inf):
                dist[n] = nc
                prev[n] = lid
                origin[n] = origin[lid]
                heapq.heappush(heap, (nc, order, n))
    what = f"lanelet {starts[0]}" if len(starts) == 1 else f"lanelets {starts}"
    raise RouteError(f"the goal cannot be reached from {what} over the lanelet graph")


def _straight_ahead(road: RoadMap, start: int, length: float) -> list[int]:
    route = [start]
    total = road.lanelets[start].length
    while total < length:
        ll = road.lanelets[route[-1]]
        succ = [n for n in ll.successors if n in road.lanelets and n not in route]
        if not succ:
            break
        h_end = _end_heading(ll.center)
        nxt = min(
            succ, key=lambda n: abs(wrap_angle(_start_heading(road.lanelets[n].center) - h_end))
        )
        route.append(nxt)
        total += road.lanelets[nxt].length
    return route


def _end_heading(c: np.ndarray) -> float:
    v = c[-1] - c[-2]
    return float(np.arctan2(v[1], v[0]))


def _start_heading(c: np.ndarray) -> float:
    v = c[1] - c[0]
    return float(np.arctan2(v[1], v[0]))


def route_polyline(road: RoadMap, route: list[int], extend: float = 30.0) -> np.ndarray:
    """Centre-line polyline along a route. A lane change runs along the first lane for
    half its length and continues on the neighbour; the path is extended past the end
    along straightest successors by `extend` m (or straight on where there are none)."""
    pts: list[np.ndarray] = []
    i = 0
    while i < len(route):
        ll = road.lanelets[route[i]]
        c = ll.center
        nxt = route[i + 1] if i + 1 < len(route) else None
        if nxt is not None and nxt in (ll.left_neighbor, ll.right_neighbor):
            half = ll.length / 2.0
            a = c[ll.center_s <= half]
            nb = road.lanelets[nxt]
            b = nb.center[nb.center_s >= half]
            pts.append(a)
            pts.append(b)
            i += 2  # the neighbour's remaining centre line is already in
            continue
        pts.append(c)
        i += 1
    xy = np.vstack(pts)
    # Extension beyond the last lanelet.
    tail: list[np.ndarray] = []
    last = route[-1]
    ext = _straight_ahead(road, last, road.lanelets[last].length + extend)[1:]
    for lid in ext:
        tail.append(road.lanelets[lid].center)
    if tail:
        xy = np.vstack([xy, *tail])
    else:
        h = _end_heading(xy)
        xy = np.vstack([xy, xy[-1] + extend * np.array([np.cos(h), np.sin(h)])])
    return xy


def reference_path_for(
    road: RoadMap,
    start_xy: np.ndarray,
    start_heading: float,
    goal: Goal,
    spacing: float = 0.5,
    smoothing: float = 1.0,
    back: float = 10.0,
) -> tuple[list[int], ReferencePath]:
    """Route and reference path from a start pose to the goal.

    Every lanelet that holds the start is tried, and every goal lanelet (by id or by
    the goal area); when no route reaches the goal, the route goes straight ahead (with a
    RouteWarning) and the run can only end at its time limit. The path starts `back` m
    behind the start (along the start lanelet's predecessors, or straight back) so that
    the start lies well inside the projection domain.
    """
    starts = start_lanelets(road, np.asarray(start_xy, float), start_heading)
    goals = goal_lanelets(road, goal)
    try:
        route = plan_route(road, starts, goals)
    except RouteError as e:
        warnings.warn(f"{e}; driving straight ahead instead", RouteWarning, stacklevel=2)
        route = plan_route(road, starts[0], set())
    xy = route_polyline(road, route)
    ll = road.lanelets[route[0]]
    preds = [p for p in ll.predecessors if p in road.lanelets]
    if preds:
        pc = road.lanelets[preds[0]]
        xy = np.vstack([pc.center[pc.center_s >= pc.length - back], xy])
    else:
        h = _start_heading(xy)
        xy = np.vstack([xy[0] - back * np.array([np.cos(h), np.sin(h)]), xy])
    return route, ReferencePath.from_polyline(xy, spacing=spacing, smoothing=smoothing)


@dataclass(frozen=True)
class LaneOffsets:
    """Where the neighbouring lanes of a route lie across the reference path: points of
    the centre lines of the route lanelets' same-direction neighbours, as Frenet s, d (m)
    with the neighbour lanelet's id. The planner samples these offsets too, so that it can
    change lanes or pass a blocked lane, not only drift within its own."""

    s: np.ndarray
    d: np.ndarray
    lanelet: np.ndarray

    @staticmethod
    def of(road: RoadMap, route: list[int] | tuple[int, ...], ref: ReferencePath) -> LaneOffsets:
        own = set(route)
        ids = []
        for lid in route:
            ll = road.lanelets[lid]
            for n in (ll.left_neighbor, ll.right_neighbor):
                if n is not None and n in road.lanelets and n not in own and n not in ids:
                    ids.append(n)
        if not ids:
            return LaneOffsets(np.zeros(0), np.zeros(0), np.zeros(0, np.int64))
        pts = [road.lanelets[i].center for i in ids]
        owner = np.concatenate([np.full(len(p), i) for p, i in zip(pts, ids, strict=True)])
        s, d, inside = ref.to_frenet(np.vstack(pts))
        return LaneOffsets(s[inside], d[inside], owner[inside])

    def around(self, s0: float, ahead: float, beyond: float) -> np.ndarray:
        """Lateral offsets (m) of the neighbouring lanes over [s0, s0 + ahead] that lie
        more than `beyond` m off the path (nearer ones the configured grid covers), one
        per lanelet (its median), rounded to 5 cm."""
        sel = (self.s >= s0) & (self.s <= s0 + ahead) & (np.abs(self.d) > beyond)
        if not np.any(sel):
            return np.zeros(0)
        out = [np.median(self.d[sel & (self.lanelet == i)]) for i in np.unique(self.lanelet[sel])]
        return np.unique(np.round(np.asarray(out) / 0.05) * 0.05)
