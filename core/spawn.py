"""Critical blind spots and the spawn points of phantom agents.

Three kinds, after the paper's table of critical blind spots, gated by the ego's
intention (`ego_intention`: straight on, turning left or right, from the curvature of the
reference path ahead), as in the paper's reference implementation:

- STATIC (always): behind static obstacles. Perpendicular lines to the reference path
  just past the far end of each visible static obstacle; where a line leaves the visible
  area into the occluded one, a pedestrian may step out.
- TURN (turning left or right): behind the road's geometry. At the first hidden point of
  the path ahead, a pedestrian beside the path on the turn's side, pushed along the path
  until it is out of sight, who walks towards and across the path; not where the road
  there runs the ego's way (then the point is not behind a turn).
- DYNAMIC (straight on or turning left): behind moving vehicles near the ego's route.
  Around the centroid of the road the vehicle hides, a box of each phantom type (car,
  bicycle) is fitted on a lane; every type that fits gets a phantom.

Every spawn point lies on the road and does not overlap a visible obstacle.
"""

from __future__ import annotations

import enum
import heapq
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely

from .route import ReferencePath
from .sensor import Visibility
from .shapes import rect_corners, rectangles, wrap_angle
from .types import AgentType, Batched, ObstacleSet, _arr
from .world import RoadMap

if TYPE_CHECKING:
    from .memory import Recall


class Intention(enum.IntEnum):
    """What the ego is about to do, read from its reference path (see `ego_intention`)."""

    STRAIGHT = 0
    LEFT_TURN = 1
    RIGHT_TURN = 2

    @property
    def label(self) -> str:
        """Machine name: "straight", "left_turn" or "right_turn"."""
        return self.name.lower()

    @property
    def text(self) -> str:
        return {0: "going straight", 1: "turning left", 2: "turning right"}[int(self)]


def ego_intention(ref: ReferencePath, s: float, ahead: float, curvature: float = 0.1) -> Intention:
    """The ego's intention from the reference path's curvature over [s, s + ahead] (m): a
    left turn if it exceeds `curvature` (1/m) somewhere, else a right turn if it falls
    below -curvature somewhere, else straight on (the paper's reference implementation,
    with 0.1 1/m)."""
    lo = float(np.clip(s, ref.s[0], ref.s[-1]))
    hi = float(np.clip(s + max(ahead, 0.0), ref.s[0], ref.s[-1]))
    within = (ref.s > lo) & (ref.s < hi)
    k = np.concatenate([np.interp([lo, hi], ref.s, ref.kappa), ref.kappa[within]])
    if k.max() > curvature:
        return Intention.LEFT_TURN
    if k.min() < -curvature:
        return Intention.RIGHT_TURN
    return Intention.STRAIGHT


class SpawnKind(enum.IntEnum):
    STATIC = 0
    TURN = 1
    DYNAMIC = 2

    @property
    def label(self) -> str:
        return {0: "behind static obstacle", 1: "behind turn", 2: "behind moving obstacle"}[
            int(self)
        ]

    @property
    def source(self) -> str:
        """Machine name of the blind spot's cause: "static", "turn" or "moving"."""
        return ("static", "turn", "moving")[int(self)]


@dataclass(frozen=True)
class AgentParams:
    """Phantom agent type parameters: length, width (m), speed (m/s), required free area
    (m^2) to hide one behind a moving obstacle, position standard deviation at t=0 along
    and across the heading (m; used by PhantomConfig(covariance="heading"))."""

    length: float
    width: float
    speed: float
    area: float
    sigma_long: float
    sigma_lat: float


DEFAULT_AGENTS: dict[AgentType, AgentParams] = {
    AgentType.PEDESTRIAN: AgentParams(0.3, 0.5, 1.4, 0.15, 0.3, 0.3),
    AgentType.BICYCLE: AgentParams(2.0, 0.9, 5.0, 1.7, 0.5, 0.3),
    AgentType.CAR: AgentParams(4.8, 2.0, 10.0, 9.0, 0.8, 0.4),
}


OCCLUDER_TYPES = ("car", "truck", "bus", "motorcycle")


@dataclass(frozen=True)
class SpawnConfig:
    """Where phantoms may be placed. Defaults: the paper's reference implementation, where
    the paper leaves a value open.

    Intention and look-ahead: look_ahead = max(look_ahead_min, look_ahead_time x speed)
    (m; 25 m, 4 s); the ego turns left / right when the path's curvature within the
    look-ahead exceeds +turn_curvature / falls below -turn_curvature (1/m).

    Behind static obstacles: static_range: m, static obstacles farther than this (centre
    distance) are ignored; static_gap: m of clearance between an obstacle's far end and
    the pedestrian placed behind it (the perpendicular line runs through the pedestrian's
    centre); lateral_reach: m either side of the path the perpendicular lines extend;
    static_ahead: m, a blind spot counts only that far or farther ahead of the ego's
    centre along the path (half the ego's length: one beside the ego is one it is already
    passing, and stopping cannot keep it away from it); static_hidden: the pedestrian must
    fit wholly in the occluded area, hide_margin m clear of the visible area (the detection
    rule sees a road user once any part of it is within that margin): a blind spot that
    cannot hold a whole pedestrian out of sight holds none.

    Behind a turn (only when turning): the first hidden point of the path within the
    look-ahead, none if it lies less than turn_min_ahead m ahead of the ego; the
    pedestrian stands turn_lateral m beside the path there ((left turn, right turn), d
    positive to the left: the reference's offset_d + offset_ref = 1 + 3 m and -1 + 0 m),
    pushed on by turn_push m along the path while a disc of turn_clearance m around it
    touches the visible area (none if that takes it past the look-ahead); rejected where
    that disc touches a visible obstacle, or where the lanelet there runs within
    turn_min_angle degrees of the ego's lanelet.

    Behind moving obstacles (only when going straight or turning left): occluders are
    moving obstacles of the occluder_types, within dynamic_range m (d_max) of the ego, at
    least dynamic_min_ahead m ahead of it along the path and at most dynamic_lateral m
    beside it, on a lanelet relevant to the route (one the path runs over, a same-way
    neighbour of one, or one leading into those within relevant_upstream m); none when
    the area an occluder hides lies in front of it. Phantoms start on relevant lanelets
    whose direction is within dynamic_heading degrees of the occluder's heading
    (occluscope's reading of "behind": road users travelling with the occluder; 180
    allows any direction); cars not on bicycle lanes. moving_speed: m/s; a dynamic
    obstacle at least this fast counts as moving (0, the default: every dynamic
    obstacle, as in the paper, including one that waits). dynamic_agents: phantom types
    fitted behind each occluder; every one that fits gets a phantom.

    max_static / max_turn / max_dynamic: caps per step (max_dynamic counts occluders).
    """

    look_ahead_min: float = 25.0
    look_ahead_time: float = 4.0
    turn_curvature: float = 0.1
    static_range: float = 30.0
    static_gap: float = 0.5
    lateral_reach: float = 8.0
    static_ahead: float = 2.25
    static_hidden: bool = True
    hide_margin: float = 0.01
    turn_min_ahead: float = 3.0
    turn_lateral: tuple[float, float] = (4.0, -1.0)
    turn_clearance: float = 0.5
    turn_push: float = 0.5
    turn_min_angle: float = 45.0
    dynamic_range: float = 30.0
    dynamic_min_ahead: float = 3.0
    dynamic_lateral: float = 15.0
    relevant_upstream: float = 30.0
    dynamic_heading: float = 90.0
    occluder_types: tuple[str, ...] = OCCLUDER_TYPES
    moving_speed: float = 0.0
    dynamic_agents: tuple[str, ...] = ("bicycle", "car")
    max_static: int = 1
    max_turn: int = 1
    max_dynamic: int = 1

    def __post_init__(self) -> None:
        for name in (
            "look_ahead_min",
            "turn_curvature",
            "static_range",
            "lateral_reach",
            "turn_clearance",
            "turn_push",
            "dynamic_range",
            "dynamic_lateral",
        ):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"spawn {name} must be positive")
        for name in (
            "look_ahead_time",
            "static_gap",
            "static_ahead",
            "hide_margin",
            "turn_min_ahead",
            "dynamic_min_ahead",
            "relevant_upstream",
            "moving_speed",
        ):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"spawn {name} must not be negative")
        for name in ("turn_min_angle", "dynamic_heading"):
            if not 0 <= getattr(self, name) <= 180:
                raise ValueError(f"spawn {name} must be in [0, 180] degrees")
        if len(self.turn_lateral) != 2 or not all(np.isfinite(self.turn_lateral)):
            raise ValueError("spawn turn_lateral must be two offsets (left turn, right turn)")
        for name in ("max_static", "max_turn", "max_dynamic"):
            if getattr(self, name) < 0:
                raise ValueError(f"spawn {name} must not be negative")
        valid = {"bicycle", "car"}
        for a in self.dynamic_agents:
            if a not in valid:
                raise ValueError(f"unknown dynamic phantom type {a!r}; use {sorted(valid)}")
        for a in self.occluder_types:
            if a not in OCCLUDER_TYPES:
                raise ValueError(f"unknown occluder type {a!r}; use {list(OCCLUDER_TYPES)}")

    @property
    def dynamic_types(self) -> tuple[AgentType, ...]:
        return tuple(AgentType[a.upper()] for a in self.dynamic_agents)

    @property
    def occluder_codes(self) -> np.ndarray:
        return np.array([int(AgentType[a.upper()]) for a in self.occluder_types], dtype=int)

    def look_ahead(self, speed: float) -> float:
        """m of path ahead that the intention and the turn search look at."""
        return max(self.look_ahead_min, self.look_ahead_time * max(speed, 0.0))


@dataclass(frozen=True)
class SpawnPoints(Batched):
    """S spawn points. kind: (S,) SpawnKind codes; cause: (S,) id of the occluding
    obstacle, -1 for the road boundary; agent: (S,) AgentType codes; x, y (m), heading
    (rad) of the phantom; s, d (m): Frenet position on the reference path; lanelet: (S,)
    lanelet id the agent starts on (-1 for pedestrians)."""

    kind: np.ndarray
    cause: np.ndarray
    agent: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    s: np.ndarray
    d: np.ndarray
    lanelet: np.ndarray

    def __post_init__(self) -> None:
        n = np.asarray(self.x).reshape(-1).shape[0]
        for name in ("x", "y", "heading", "s", "d"):
            object.__setattr__(
                self, name, _arr(name, np.asarray(getattr(self, name)).reshape(-1), shape=(n,))
            )
        for name in ("kind", "cause", "agent", "lanelet"):
            a = np.asarray(getattr(self, name), dtype=np.int64).reshape(-1)
            if a.shape != (n,):
                raise ValueError(f"spawn points: {name} needs {n} entries")
            object.__setattr__(self, name, a)

    @property
    def n(self) -> int:
        return self.x.shape[0]

    def labels(self) -> list[str]:
        return [
            f"{AgentType(a).label} {SpawnKind(k).label}"
            for k, a in zip(self.kind, self.agent, strict=True)
        ]

    @classmethod
    def concat(cls, parts: list[SpawnPoints]) -> SpawnPoints:
        if not parts:
            return SpawnPoints(*(np.zeros(0) for _ in range(9)))
        return super().concat(parts)


def _one(kind, cause, agent, x, y, heading, s, d, lanelet) -> SpawnPoints:
    return SpawnPoints(*(np.array([v]) for v in (kind, cause, agent, x, y, heading, s, d, lanelet)))


def _footprint(x: float, y: float, h: float, p: AgentParams) -> shapely.Polygon:
    return shapely.Polygon(rect_corners(np.array(x), np.array(y), np.array(h), p.length, p.width))


@dataclass(frozen=True)
class LaneSamples:
    """Centre-line samples of every lanelet, for placing vehicles and cyclists:
    xy (Q, 2), heading (Q,), lanelet (Q,) id, s (Q,) arc length within the lanelet."""

    xy: np.ndarray
    heading: np.ndarray
    lanelet: np.ndarray
    s: np.ndarray

    @staticmethod
    def of(road: RoadMap, step: float = 1.0) -> LaneSamples:
        xy, hd, ids, ss = [], [], [], []
        for lid, ll in road.lanelets.items():
            n = max(int(ll.length / step), 1) + 1
            s = np.linspace(0.0, ll.length, n)
            c = ll.center
            xy.append(
                np.column_stack(
                    [np.interp(s, ll.center_s, c[:, 0]), np.interp(s, ll.center_s, c[:, 1])]
                )
            )
            seg = np.diff(c, axis=0)
            h_seg = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
            mids = (ll.center_s[:-1] + ll.center_s[1:]) / 2
            hd.append(np.interp(s, mids, h_seg) if len(mids) > 1 else np.full(n, h_seg[0]))
            ids.append(np.full(n, lid))
            ss.append(s)
        if not xy:
            return LaneSamples(np.zeros((0, 2)), np.zeros(0), np.zeros(0, int), np.zeros(0))
        return LaneSamples(
            np.vstack(xy), np.concatenate(hd), np.concatenate(ids), np.concatenate(ss)
        )


_NOT_FOR_CARS = ("bicycleLane", "sidewalk", "crosswalk")
_NOT_FOR_BICYCLES = ("sidewalk", "crosswalk")
_PATH_STEP = 0.5  # m: spacing of the path points searched for the first hidden one
_FIT_CANDIDATES = 40  # lane positions nearest the centroid tried per phantom type


def relevant_lanelets(road: RoadMap, ref: ReferencePath, upstream: float) -> frozenset[int]:
    """Lanelets relevant to the ego's route: those the reference path runs over (including
    the connectors it crosses at an intersection), their same-way neighbours, and the
    lanelets leading into any of these (over predecessors) whose end lies within
    `upstream` m of driving from them."""
    ids = np.array(list(road.lanelets), dtype=np.int64)
    polys = np.array([road.lanelets[i].polygon for i in ids], dtype=object)
    core = set(ids[shapely.intersects(polys, ref.linestring)].tolist())
    for lid in list(core):
        ll = road.lanelets[lid]
        core.update(n for n in (ll.left_neighbor, ll.right_neighbor) if n in road.lanelets)
    # Driving distance from each upstream lanelet's end to the nearest core lanelet.
    dist = dict.fromkeys(core, 0.0)
    heap = [(0.0, lid) for lid in core]
    heapq.heapify(heap)
    while heap:
        d, lid = heapq.heappop(heap)
        if d > dist[lid]:
            continue
        through = d + (0.0 if lid in core else road.lanelets[lid].length)
        for pr in road.lanelets[lid].predecessors:
            if pr in road.lanelets and through <= upstream and through < dist.get(pr, np.inf):
                dist[pr] = through
                heapq.heappush(heap, (through, pr))
    return frozenset(int(i) for i in dist)


@dataclass(frozen=True, eq=False)
class SpawnMap:
    """What the spawn-point search needs of the map and the route, built once per
    reference path: lane centre-line samples, the lanelet polygons, and per sample
    whether its lanelet is relevant to the route and which phantom types may start there.
    """

    road: RoadMap
    ref: ReferencePath
    lanes: LaneSamples
    ids: np.ndarray  # (L,) lanelet ids
    polygons: np.ndarray  # (L,) their polygons
    relevant: frozenset[int]
    sample_relevant: np.ndarray  # (Q,)
    allowed: dict[AgentType, np.ndarray]  # (Q,) per phantom type on wheels

    @staticmethod
    def of(road: RoadMap, ref: ReferencePath, cfg: SpawnConfig | None = None) -> SpawnMap:
        cfg = cfg or SpawnConfig()
        lanes = LaneSamples.of(road)
        ids = np.array(list(road.lanelets), dtype=np.int64)
        polys = np.array([road.lanelets[i].polygon for i in ids], dtype=object)
        shapely.prepare(polys)
        relevant = relevant_lanelets(road, ref, cfg.relevant_upstream)

        def lanes_without(types: tuple[str, ...]) -> np.ndarray:
            ok = [i for i in ids if not set(road.lanelets[i].types) & set(types)]
            return np.isin(lanes.lanelet, ok)

        allowed = {
            AgentType.CAR: lanes_without(_NOT_FOR_CARS),
            AgentType.BICYCLE: lanes_without(_NOT_FOR_BICYCLES),
        }
        rel = np.isin(lanes.lanelet, sorted(relevant))
        return SpawnMap(road, ref, lanes, ids, polys, relevant, rel, allowed)

    def lanelets_at(self, x: float, y: float) -> np.ndarray:
        """Ids of the lanelets whose polygon covers the point."""
        return self.ids[shapely.intersects_xy(self.polygons, x, y)]

    def lane_heading(self, x: float, y: float, prefer: float | None = None) -> float | None:
        """Direction (rad) of the lanelet at a point: of the nearest centre-line sample of
        a lanelet covering it, or with `prefer` (a heading) of the covering lanelet whose
        direction there is closest to it. None off every lanelet."""
        cover = self.lanelets_at(x, y)
        if not cover.size:
            return None
        lanes = self.lanes
        idx = np.flatnonzero(np.isin(lanes.lanelet, cover))
        d2 = (lanes.xy[idx, 0] - x) ** 2 + (lanes.xy[idx, 1] - y) ** 2
        if prefer is None:
            return float(lanes.heading[idx[np.argmin(d2)]])
        # the nearest sample of each covering lanelet, then the best-aligned of those
        order = np.lexsort((d2, lanes.lanelet[idx]))
        first = order[np.r_[True, np.diff(lanes.lanelet[idx][order]) != 0]]
        err = np.abs(wrap_angle(lanes.heading[idx[first]] - prefer))
        return float(lanes.heading[idx[first[np.argmin(err)]]])


def find_spawn_points(
    sm: SpawnMap,
    ego_xy: np.ndarray,
    ego_s: float,
    vis: Visibility,
    detected: ObstacleSet,
    cfg: SpawnConfig,
    agents: dict[AgentType, AgentParams] = DEFAULT_AGENTS,
    *,
    speed: float = 0.0,
    intention: Intention | None = None,
    recall: Recall | None = None,
) -> SpawnPoints:
    """All spawn points for one step (kinds in the order static, turn, dynamic), for the
    ego at ego_xy (arc length ego_s on the path, `speed` m/s) seeing `vis` with the
    `detected` obstacles as occluders. `intention` defaults to `ego_intention` over the
    look-ahead. With `recall` (the occlusion memory, `core.memory`) phantoms are placed
    only where a road user of their type could be now: in a blind spot's part that was
    not seen empty, at the point nearest to where the memoryless search puts them."""
    if intention is None:
        intention = ego_intention(sm.ref, ego_s, cfg.look_ahead(speed), cfg.turn_curvature)
    occluded = vis.occluded
    if occluded.is_empty:
        return SpawnPoints.concat([])
    shapely.prepare(occluded)
    clear = None if recall is None else recall.pedestrian_clear  # the memory: no pedestrian
    blockers = np.array(detected.footprints, dtype=object)
    union = shapely.union_all(blockers) if len(blockers) else None
    if union is not None:
        shapely.prepare(union)
    moving = (~detected.static) & (detected.v >= cfg.moving_speed)
    ped = agents[AgentType.PEDESTRIAN]
    parts = []
    parts += _behind_static(
        sm.road, sm.ref, ego_xy, ego_s, vis, occluded, detected, ~moving, blockers, cfg, ped, clear
    )
    parts += _behind_turn(
        sm, ego_xy, ego_s, speed, intention, vis, occluded, union, cfg, ped, clear
    )
    parts += _behind_moving(
        sm, ego_xy, ego_s, intention, vis, occluded, detected, moving, union, cfg, agents, recall
    )
    return SpawnPoints.concat(parts)


def _clear_of(fp: shapely.Polygon, road: RoadMap, blockers: np.ndarray, centre) -> bool:
    if not road.drivable.covers(shapely.Point(centre)):
        return False
    return not (len(blockers) and np.any(shapely.intersects(blockers, fp)))


def _behind_static(road, ref, ego_xy, ego_s, vis, occluded, obs, mask, blockers, cfg, ped, clear):
    idx = np.flatnonzero(mask)
    if not idx.size or cfg.max_static == 0:
        return []
    dist = np.hypot(obs.x[idx] - ego_xy[0], obs.y[idx] - ego_xy[1])
    idx = idx[np.argsort(dist)]
    dist = np.sort(dist)
    idx = idx[dist <= cfg.static_range]
    out = []
    # where a whole pedestrian may stand hidden: out of sight, and with the memory not
    # where none can be now
    room = (
        occluded if clear is None or not cfg.static_hidden else shapely.difference(occluded, clear)
    )
    # every candidate's corners in one projection
    fps = np.empty(len(idx), dtype=object)
    fps[:] = [obs.footprints[i] for i in idx]
    corners, owner = shapely.get_coordinates(fps, return_index=True)
    cs_all, cd_all, _ = ref.to_frenet(corners)
    for k, i in enumerate(idx):  # a handful of visible static obstacles per step
        cs, cd = cs_all[owner == k], cd_all[owner == k]
        # The pedestrian faces across the path: along it, it is `width` wide.
        s_far = float(cs.max()) + cfg.static_gap + ped.width / 2
        if s_far <= ego_s + cfg.static_ahead or s_far > ref.length:
            continue
        side = 1.0 if float(np.mean(cd)) >= 0 else -1.0
        dd = np.linspace(0.0, side * cfg.lateral_reach, 2)
        line = shapely.LineString(ref.to_cartesian(np.full(2, s_far), dd))
        hidden = shapely.intersection(line, occluded)
        if clear is not None:  # the memory: not where no pedestrian can be now
            hidden = shapely.difference(hidden, clear)
        if hidden.is_empty:
            continue
        segs = [g for g in shapely.get_parts(hidden) if g.geom_type == "LineString"]
        _, _, h_path, _, _ = ref.sample(np.array(s_far))
        heading = float(h_path) - side * np.pi / 2  # walking towards the path
        best = None
        for g in segs:
            if g.length < ped.width:
                continue  # too narrow to hide a pedestrian
            pts = np.asarray(g.coords)
            _, pd, _ = ref.to_frenet(pts)
            d_sp = _hidden_spot(
                ref, s_far, pd, side, heading, ped, room, cfg
            )  # nearest to the path where a whole pedestrian stays out of sight
            if d_sp is not None and (best is None or abs(d_sp) < abs(best)):
                best = d_sp
        if best is None:
            continue
        x, y = ref.to_cartesian(np.array(s_far), np.array(best))
        fp = _footprint(float(x), float(y), heading, ped)
        if not _clear_of(fp, road, blockers, (float(x), float(y))):
            continue
        out.append(
            _one(SpawnKind.STATIC, obs.ids[i], AgentType.PEDESTRIAN, x, y, heading, s_far, best, -1)
        )
        if len(out) >= cfg.max_static:
            break
    return out


def _hidden_spot(ref, s_far, pd, side, heading, ped, occluded, cfg) -> float | None:
    """Lateral offset d of the pedestrian on a hidden piece of the line at s_far (its
    offsets pd): half a pedestrian into it from the end nearer the path, or, with
    static_hidden, the first position from there on (steps of 5 cm) where its whole
    footprint lies in the occluded area hide_margin clear of the visible area; None if
    there is none."""
    near, far = (pd.min(), pd.max()) if side > 0 else (pd.max(), pd.min())
    first = near + side * ped.width / 2
    if not cfg.static_hidden:
        return float(first)
    d = np.arange(abs(first - near), abs(far - near) + 1e-9, 0.05) * side + near
    if d.size == 0:
        return None
    xy = ref.to_cartesian(np.full(d.shape, s_far), d)
    corners = rect_corners(xy[:, 0], xy[:, 1], np.full(d.shape, heading), ped.length, ped.width)
    fps = shapely.buffer(shapely.polygons(corners), cfg.hide_margin, join_style="mitre")
    inside = np.flatnonzero(shapely.contains(occluded, fps))
    return float(d[inside[0]]) if inside.size else None


def _behind_turn(sm, ego_xy, ego_s, speed, intention, vis, occluded, blockers, cfg, ped, clear):
    """The pedestrian behind a turn (see SpawnConfig), or nothing; `clear`: where the
    memory knows no pedestrian can be (None: without memory, where it is visible)."""
    if cfg.max_turn == 0 or intention == Intention.STRAIGHT:
        return []
    ref = sm.ref
    reach = min(ego_s + cfg.look_ahead(speed), ref.length)
    s = np.arange(ego_s, reach + 1e-9, _PATH_STEP)
    if not s.size:
        return []
    x, y, _, _, _ = ref.sample(s)
    hidden = shapely.contains_xy(occluded, x, y)
    if clear is not None:
        hidden &= ~shapely.contains_xy(clear, x, y)
    hits = np.flatnonzero(hidden)
    if not hits.size or s[hits[0]] < ego_s + cfg.turn_min_ahead:
        return []
    left = intention == Intention.LEFT_TURN
    side = 1.0 if left else -1.0
    d = float(cfg.turn_lateral[0 if left else 1])
    # Pushed on along the path while it might still be seen, within the look-ahead.
    sk = np.arange(s[hits[0]], reach + 1e-9, cfg.turn_push)
    pts = ref.to_cartesian(sk, np.full(sk.shape, d))
    seen = vis.visible if clear is None else clear
    shows = shapely.dwithin(seen, shapely.points(pts), cfg.turn_clearance)
    free = np.flatnonzero(~shows)
    if not free.size:
        return []
    sc = float(sk[free[0]])
    px, py = (float(v) for v in pts[free[0]])
    pt = shapely.Point(px, py)
    if not sm.road.drivable.covers(pt):
        return []
    if blockers is not None and shapely.dwithin(blockers, pt, cfg.turn_clearance):
        return []
    # Where the road runs the ego's way, the point is not behind a turn.
    _, _, h_at_ego, _, _ = ref.sample(np.array(ego_s))
    h_ego = sm.lane_heading(float(ego_xy[0]), float(ego_xy[1]), prefer=vis.heading)
    h_ego = float(h_at_ego) if h_ego is None else h_ego
    h_here = sm.lane_heading(px, py)
    if h_here is None or abs(wrap_angle(h_here - h_ego)) < np.radians(cfg.turn_min_angle):
        return []
    _, _, h_path, _, _ = ref.sample(np.array(sc))
    heading = float(h_path) - side * np.pi / 2  # towards the path, then across it
    boundary = bool(shapely.contains_xy(vis.occluded_boundary, px, py))
    cause = -1 if boundary else _shadow_owner(vis, px, py)
    return [_one(SpawnKind.TURN, cause, AgentType.PEDESTRIAN, px, py, heading, sc, d, -1)]


def _shadow_owner(vis: Visibility, x: float, y: float) -> int:
    for oid, sh in zip(vis.obstacle_ids, vis.shadows, strict=True):
        if not sh.is_empty and shapely.contains_xy(sh, x, y):
            return int(oid)
    return -1


def _behind_moving(
    sm, ego_xy, ego_s, intention, vis, occluded, obs, moving, blockers, cfg, agents, recall=None
):
    """Phantom cars and bicycles behind the nearest moving vehicles (see SpawnConfig)."""
    if cfg.max_dynamic == 0 or intention == Intention.RIGHT_TURN or not len(sm.lanes.heading):
        return []
    idx = np.flatnonzero(moving & np.isin(obs.kind, cfg.occluder_codes))
    if not idx.size:
        return []
    dist = np.hypot(obs.x[idx] - ego_xy[0], obs.y[idx] - ego_xy[1])
    so, do, on_path = sm.ref.to_frenet(np.column_stack([obs.x[idx], obs.y[idx]]))
    keep = (dist <= cfg.dynamic_range) & on_path
    keep &= (so - ego_s >= cfg.dynamic_min_ahead) & (np.abs(do) <= cfg.dynamic_lateral)
    keep &= np.array(
        [bool(sm.relevant.intersection(sm.lanelets_at(obs.x[i], obs.y[i]).tolist())) for i in idx]
    )
    idx, dist = idx[keep], dist[keep]
    out: list[SpawnPoints] = []
    used = 0
    for i in idx[np.argsort(dist, kind="stable")]:  # a few vehicles near the ego
        if used >= cfg.max_dynamic:
            break
        found = _fit_behind(sm, obs, int(i), vis, occluded, blockers, cfg, agents, recall)
        out += found
        used += bool(found)
    return out


def _fit_behind(sm, obs, i, vis, occluded, blockers, cfg, agents, recall=None) -> list[SpawnPoints]:
    """The phantoms hidden behind occluder i: around the centroid of the road it hides on
    the lanes a phantom may take, the lane position nearest that centroid where each
    type's box lies in the occluded area (its required area of it) clear of obstacles;
    with the memory (`recall`), among the positions where one could have its centre now."""
    shadow = vis.shadow_of(int(obs.ids[i]))
    if shadow.is_empty:
        return []
    ox, oy, oh = float(obs.x[i]), float(obs.y[i]), float(obs.heading[i])
    c = shadow.centroid
    if (c.x - ox) * np.cos(oh) + (c.y - oy) * np.sin(oh) > float(obs.length[i]) / 2:
        return []  # what it hides lies ahead of it
    lanes = sm.lanes
    along = np.cos(lanes.heading - oh) >= np.cos(np.radians(cfg.dynamic_heading)) - 1e-9
    cand = np.flatnonzero(sm.sample_relevant & along)
    cand = cand[shapely.contains_xy(shadow, lanes.xy[cand, 0], lanes.xy[cand, 1])]
    if not cand.size:
        return []
    lane_polys = sm.polygons[np.isin(sm.ids, np.unique(lanes.lanelet[cand]))]
    area = shapely.intersection(shadow, shapely.union_all(lane_polys))
    if area.is_empty:
        return []
    centre = area.centroid
    out = []
    for agent in cfg.dynamic_types:
        p = agents[agent]
        q = cand[sm.allowed[agent][cand]]
        if recall is not None:
            q = q[recall.memory.may_hold(agent, lanes.lanelet[q], lanes.s[q])]
        if area.area < p.area or not q.size:
            continue
        near = np.hypot(lanes.xy[q, 0] - centre.x, lanes.xy[q, 1] - centre.y)
        q = q[np.argsort(near, kind="stable")[:_FIT_CANDIDATES]]
        qx, qy, qh = lanes.xy[q, 0], lanes.xy[q, 1], lanes.heading[q]
        boxes = rectangles(qx, qy, qh, p.length, p.width)
        fits = shapely.area(shapely.intersection(boxes, occluded)) >= p.area
        fits &= shapely.intersects_xy(sm.road.drivable, qx, qy)
        if blockers is not None:
            fits &= ~shapely.intersects(blockers, boxes)
        j = np.flatnonzero(fits)
        if not j.size:
            continue
        k = int(q[j[0]])
        x, y, h = float(lanes.xy[k, 0]), float(lanes.xy[k, 1]), float(lanes.heading[k])
        ks, kd, _ = sm.ref.to_frenet(np.array([x, y]))
        out.append(_one(SpawnKind.DYNAMIC, obs.ids[i], agent, x, y, h, ks, kd, lanes.lanelet[k]))
    return out
