"""Critical blind spots and the spawn points of phantom agents.

Three kinds, after the paper's table of blind spots:
- STATIC: behind static obstacles. Perpendicular lines to the reference path just past
  the far end of each visible static obstacle; where a line leaves the visible area into
  the occluded one, a pedestrian may step out.
- TURN: behind the road's geometry (and anything else hiding the path): the first point
  of the reference path ahead that lies in the occluded area; a pedestrian may cross there.
- DYNAMIC: behind moving obstacles within d_max of the ego: where the occluded area behind
  the obstacle holds a bicycle's or a car's footprint, such an agent may be hidden.
Every spawn point lies on the road and does not overlap a visible obstacle.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import shapely

from .route import ReferencePath
from .sensor import Visibility
from .shapes import rect_corners
from .types import AgentType, Batched, ObstacleSet, _arr
from .world import RoadMap


class SpawnKind(enum.IntEnum):
    STATIC = 0
    TURN = 1
    DYNAMIC = 2

    @property
    def label(self) -> str:
        return {0: "behind static obstacle", 1: "behind turn", 2: "behind moving obstacle"}[
            int(self)
        ]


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


@dataclass(frozen=True)
class SpawnConfig:
    """Where phantoms may be placed.

    static_range: m, static obstacles farther than this (centre distance) are ignored;
    static_gap: m of clearance between an obstacle's far end and the pedestrian placed
    behind it (the perpendicular line runs through the pedestrian's centre);
    lateral_reach: m either side of the path the perpendicular lines extend;
    turn_min_ahead: m, the path must be occluded at least this far ahead of the ego;
    dynamic_range (d_max): m, moving obstacles farther than this are ignored;
    moving_speed: m/s; a dynamic (not static) obstacle at least this fast counts as moving
    (0, the default: every dynamic obstacle, as in the paper, including one that waits);
    dynamic_agents: phantom types tried behind moving obstacles, in order;
    max_static / max_turn / max_dynamic: caps per step.
    """

    static_range: float = 30.0
    static_gap: float = 0.5
    lateral_reach: float = 8.0
    turn_min_ahead: float = 2.0
    dynamic_range: float = 40.0
    moving_speed: float = 0.0
    dynamic_agents: tuple[str, ...] = ("bicycle", "car")
    max_static: int = 1
    max_turn: int = 1
    max_dynamic: int = 1

    def __post_init__(self) -> None:
        for name in ("static_range", "lateral_reach", "dynamic_range"):
            if not getattr(self, name) > 0:
                raise ValueError(f"spawn {name} must be positive")
        for name in ("static_gap", "turn_min_ahead", "moving_speed"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"spawn {name} must not be negative")
        for name in ("max_static", "max_turn", "max_dynamic"):
            if getattr(self, name) < 0:
                raise ValueError(f"spawn {name} must not be negative")
        valid = {"bicycle", "car"}
        for a in self.dynamic_agents:
            if a not in valid:
                raise ValueError(f"unknown dynamic phantom type {a!r}; use {sorted(valid)}")

    @property
    def dynamic_types(self) -> tuple[AgentType, ...]:
        return tuple(AgentType[a.upper()] for a in self.dynamic_agents)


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


def find_spawn_points(
    road: RoadMap,
    ref: ReferencePath,
    lanes: LaneSamples,
    ego_xy: np.ndarray,
    ego_s: float,
    vis: Visibility,
    detected: ObstacleSet,
    cfg: SpawnConfig,
    agents: dict[AgentType, AgentParams] = DEFAULT_AGENTS,
) -> SpawnPoints:
    """All spawn points for one step (kinds in the order static, turn, dynamic)."""
    occluded = vis.occluded
    if occluded.is_empty:
        return SpawnPoints.concat([])
    shapely.prepare(occluded)
    blockers = np.array(detected.footprints, dtype=object)
    moving = (~detected.static) & (detected.v >= cfg.moving_speed)
    parts = []
    parts += _behind_static(
        road,
        ref,
        ego_xy,
        ego_s,
        vis,
        occluded,
        detected,
        ~moving,
        blockers,
        cfg,
        agents[AgentType.PEDESTRIAN],
    )
    parts += _behind_turn(
        road, ref, ego_s, vis, occluded, blockers, cfg, agents[AgentType.PEDESTRIAN]
    )
    parts += _behind_moving(road, ref, lanes, ego_xy, vis, detected, moving, blockers, cfg, agents)
    return SpawnPoints.concat(parts)


def _clear_of(fp: shapely.Polygon, road: RoadMap, blockers: np.ndarray, centre) -> bool:
    if not road.drivable.covers(shapely.Point(centre)):
        return False
    return not (len(blockers) and np.any(shapely.intersects(blockers, fp)))


def _behind_static(road, ref, ego_xy, ego_s, vis, occluded, obs, mask, blockers, cfg, ped):
    idx = np.flatnonzero(mask)
    if not idx.size or cfg.max_static == 0:
        return []
    dist = np.hypot(obs.x[idx] - ego_xy[0], obs.y[idx] - ego_xy[1])
    idx = idx[np.argsort(dist)]
    dist = np.sort(dist)
    idx = idx[dist <= cfg.static_range]
    out = []
    # every candidate's corners in one projection
    fps = np.empty(len(idx), dtype=object)
    fps[:] = [obs.footprints[i] for i in idx]
    corners, owner = shapely.get_coordinates(fps, return_index=True)
    cs_all, cd_all, _ = ref.to_frenet(corners)
    for k, i in enumerate(idx):  # a handful of visible static obstacles per step
        cs, cd = cs_all[owner == k], cd_all[owner == k]
        # The pedestrian faces across the path: along it, it is `width` wide.
        s_far = float(cs.max()) + cfg.static_gap + ped.width / 2
        if s_far <= ego_s or s_far > ref.length:
            continue
        side = 1.0 if float(np.mean(cd)) >= 0 else -1.0
        dd = np.linspace(0.0, side * cfg.lateral_reach, 2)
        line = shapely.LineString(ref.to_cartesian(np.full(2, s_far), dd))
        hidden = shapely.intersection(line, occluded)
        if hidden.is_empty:
            continue
        segs = [g for g in shapely.get_parts(hidden) if g.geom_type == "LineString"]
        best = None
        for g in segs:
            if g.length < ped.width:
                continue  # too narrow to hide a pedestrian
            pts = np.asarray(g.coords)
            _, pd, _ = ref.to_frenet(pts)
            j = int(np.argmin(np.abs(pd)))
            # Step half a pedestrian into the hidden part, so the phantom is hidden.
            d_sp = pd[j] + side * ped.width / 2
            if best is None or abs(d_sp) < abs(best):
                best = d_sp
        if best is None:
            continue
        x, y = ref.to_cartesian(np.array(s_far), np.array(best))
        _, _, h_path, _, _ = ref.sample(np.array(s_far))
        heading = float(h_path) - side * np.pi / 2  # walking towards the path
        fp = _footprint(float(x), float(y), heading, ped)
        if not _clear_of(fp, road, blockers, (float(x), float(y))):
            continue
        out.append(
            _one(SpawnKind.STATIC, obs.ids[i], AgentType.PEDESTRIAN, x, y, heading, s_far, best, -1)
        )
        if len(out) >= cfg.max_static:
            break
    return out


def _behind_turn(road, ref, ego_s, vis, occluded, blockers, cfg, ped):
    if cfg.max_turn == 0:
        return []
    s = np.arange(ego_s + cfg.turn_min_ahead, min(ego_s + vis_radius(vis), ref.length), 0.5)
    if not s.size:
        return []
    x, y, h, _, _ = ref.sample(s)
    inside = shapely.contains_xy(occluded, x, y)
    hits = np.flatnonzero(inside)
    out = []
    shapely.prepare(vis.occluded_boundary)
    for j in hits:  # the first few hidden path points; usually the first one is taken
        px, py, ph = float(x[j]), float(y[j]), float(h[j])
        # Walk in from the side that is hidden (right side if both or neither are).
        probe = np.array(
            [[px - 2 * np.sin(ph), py + 2 * np.cos(ph)], [px + 2 * np.sin(ph), py - 2 * np.cos(ph)]]
        )
        hid = shapely.contains_xy(occluded, probe[:, 0], probe[:, 1])
        from_left = bool(hid[0] and not hid[1])
        heading = ph - np.pi / 2 if from_left else ph + np.pi / 2
        fp = _footprint(px, py, heading, ped)
        if not _clear_of(fp, road, blockers, (px, py)):
            continue
        boundary = bool(shapely.contains_xy(vis.occluded_boundary, px, py))
        cause = -1 if boundary else _shadow_owner(vis, px, py)
        out.append(
            _one(SpawnKind.TURN, cause, AgentType.PEDESTRIAN, px, py, heading, float(s[j]), 0.0, -1)
        )
        if len(out) >= cfg.max_turn:
            break
    return out


def vis_radius(vis: Visibility) -> float:
    if vis.in_range.is_empty:
        return 0.0
    b = vis.in_range.bounds
    return float(
        max(
            abs(b[0] - vis.origin[0]),
            abs(b[2] - vis.origin[0]),
            abs(b[1] - vis.origin[1]),
            abs(b[3] - vis.origin[1]),
        )
    )


def _shadow_owner(vis: Visibility, x: float, y: float) -> int:
    for oid, sh in zip(vis.obstacle_ids, vis.shadows, strict=True):
        if not sh.is_empty and shapely.contains_xy(sh, x, y):
            return int(oid)
    return -1


def _behind_moving(road, ref, lanes, ego_xy, vis, obs, moving, blockers, cfg, agents):
    idx = np.flatnonzero(moving)
    if not idx.size or cfg.max_dynamic == 0 or not len(lanes.heading):
        return []
    dist = np.hypot(obs.x[idx] - ego_xy[0], obs.y[idx] - ego_xy[1])
    order = np.argsort(dist)
    idx, dist = idx[order], dist[order]
    idx = idx[dist <= cfg.dynamic_range]
    out: list[SpawnPoints] = []
    for i in idx:
        shadow = vis.shadow_of(int(obs.ids[i]))
        if shadow.is_empty:
            continue
        shapely.prepare(shadow)
        inside = np.flatnonzero(shapely.contains_xy(shadow, lanes.xy[:, 0], lanes.xy[:, 1]))
        if not inside.size:
            continue
        # Nearest lane positions to the occluder first: the most critical hiding place.
        d_obs = np.hypot(lanes.xy[inside, 0] - obs.x[i], lanes.xy[inside, 1] - obs.y[i])
        inside = inside[np.argsort(d_obs)]
        for agent in cfg.dynamic_types:
            if len(out) >= cfg.max_dynamic:
                return out
            p = agents[agent]
            if shadow.area < p.area:
                continue
            for q in inside[:40]:
                qx, qy, qh = lanes.xy[q, 0], lanes.xy[q, 1], lanes.heading[q]
                fp = _footprint(qx, qy, qh, p)
                if shapely.area(shapely.intersection(fp, shadow)) < p.area:
                    continue
                if not _clear_of(fp, road, blockers, (qx, qy)):
                    continue
                qs, qd, _ = ref.to_frenet(np.array([qx, qy]))
                out.append(
                    _one(SpawnKind.DYNAMIC, obs.ids[i], agent, qx, qy, qh, qs, qd, lanes.lanelet[q])
                )
                break
    return out
