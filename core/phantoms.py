"""Phantom agents at spawn points and the prediction of their motion.

Pedestrians walk straight across the road, orthogonal to the reference path. Cyclists and
vehicles follow their lane and every route through the lanelet successors (straight, left,
right) that the horizon reaches, at constant speed (type default, vehicles at the speed
limit where one is known). Position covariance grows geometrically each step and the
occupied footprint is inflated (see `PhantomConfig`: both default to the paper's
reference implementation).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .spawn import DEFAULT_AGENTS, AgentParams, SpawnPoints
from .types import AgentType, PhantomPredictions
from .world import RoadMap

COVARIANCE_MODELS = ("isotropic", "heading")
INFLATION_MODELS = ("per_type", "ramp")


@dataclass(frozen=True)
class PhantomConfig:
    """How phantoms are predicted.

    horizon (s) and dt (s) of the prediction grid; max_routes: cap of traces per agent;
    use_speed_limit: vehicles drive at the lane's speed limit where one is known;
    agents: type parameters.

    Position covariance, multiplied by cov_growth at every step:
    - "isotropic" (default, the paper's reference implementation): initial_variance m^2
      in x and in y, no correlation;
    - "heading": the agent type's (sigma_long, sigma_lat) along and across its heading,
      rotated with it (occluscope's own model: vehicles are less sure of how far they get
      than of their lane).

    Occupancy footprint (occ_length x occ_width; it enters wttc, the collision probability
    and the harm model's mass of a phantom car), from length_scale and width_scale, each
    (short-term, long-term):
    - "per_type" (default, the reference): a fixed factor per type, the long-term one for
      bicycles and the short-term one for every other type;
    - "ramp": from the short-term factor at t = 0 to the long-term one at the horizon, for
      every type (the footprint grows with the prediction's age).
    """

    horizon: float = 3.0
    dt: float = 0.1
    cov_growth: float = 1.05
    covariance: str = "isotropic"
    initial_variance: float = 0.1
    inflation: str = "per_type"
    length_scale: tuple[float, float] = (1.2, 1.4)
    width_scale: tuple[float, float] = (1.3, 2.5)
    max_routes: int = 6
    use_speed_limit: bool = True
    agents: dict[AgentType, AgentParams] = field(default_factory=lambda: dict(DEFAULT_AGENTS))

    def __post_init__(self) -> None:
        if not (self.horizon > 0 and self.dt > 0 and self.horizon >= self.dt):
            raise ValueError("phantom horizon and dt must be positive, horizon >= dt")
        if not self.cov_growth >= 1:
            raise ValueError("cov_growth must be >= 1 (uncertainty never shrinks)")
        if self.covariance not in COVARIANCE_MODELS:
            raise ValueError(f"covariance must be one of {COVARIANCE_MODELS}")
        if not (np.isfinite(self.initial_variance) and self.initial_variance > 0):
            raise ValueError("initial_variance must be a positive number of m^2")
        if self.inflation not in INFLATION_MODELS:
            raise ValueError(f"inflation must be one of {INFLATION_MODELS}")
        for lo, hi in (self.length_scale, self.width_scale):
            if not 1 <= lo <= hi:
                raise ValueError("footprint inflation factors must satisfy 1 <= short <= long")
        if self.max_routes < 1:
            raise ValueError("max_routes must be at least 1")

    @property
    def times(self) -> np.ndarray:
        return np.arange(int(round(self.horizon / self.dt)) + 1) * self.dt


class RouteCache:
    """Successor routes of the lanelet graph and their centre-line polylines, memoised
    per road map (a pure function of the map; the cache never changes results)."""

    def __init__(self, road: RoadMap) -> None:
        self.road = road
        self.routes = lru_cache(maxsize=4096)(self._routes)
        self.polyline = lru_cache(maxsize=4096)(self._polyline)

    def _routes(self, start: int, need: float, cap: int) -> tuple[tuple[int, ...], ...]:
        """Every successor sequence from `start` that covers `need` m (or ends at a dead
        end), depth-first, at most `cap` of them."""
        out: list[tuple[int, ...]] = []
        stack = [((start,), self.road.lanelets[start].length)]
        while stack and len(out) < cap:
            route, length = stack.pop()
            succ = [
                n
                for n in self.road.lanelets[route[-1]].successors
                if n in self.road.lanelets and n not in route
            ]
            if length >= need or not succ:
                out.append(route)
                continue
            for n in reversed(succ):
                stack.append((route + (n,), length + self.road.lanelets[n].length))
        return tuple(out)

    def _polyline(self, route: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        pts = [self.road.lanelets[route[0]].center]
        for lid in route[1:]:
            pts.append(self.road.lanelets[lid].center[1:])
        xy = np.vstack(pts)
        seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-9])
        xy = xy[keep]
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        return xy, s


def predict(
    spawn: SpawnPoints,
    cfg: PhantomConfig,
    routes: RouteCache,
) -> PhantomPredictions:
    """Predictions for all spawn points: one trace per pedestrian, one per route for
    cyclists and vehicles. Agent ids are the spawn-point indices."""
    t = cfg.times
    T = t.shape[0]
    rows: dict[str, list] = {
        k: []
        for k in ("agent", "spawn", "kind", "length", "width", "x", "y", "heading", "v", "route")
    }
    for i in range(spawn.n):  # a few spawn points per step
        kind = AgentType(int(spawn.agent[i]))
        p = cfg.agents[kind]
        if kind == AgentType.PEDESTRIAN:
            h = float(spawn.heading[i])
            x = spawn.x[i] + p.speed * t * np.cos(h)
            y = spawn.y[i] + p.speed * t * np.sin(h)
            _append(rows, i, kind, p, x, y, np.full(T, h), np.full(T, p.speed), ())
            continue
        lid = int(spawn.lanelet[i])
        ll = routes.road.lanelets[lid]
        speed = p.speed
        if cfg.use_speed_limit and kind == AgentType.CAR and ll.speed_limit:
            speed = float(ll.speed_limit)
        s0 = _arc_position(ll.center, ll.center_s, np.array([spawn.x[i], spawn.y[i]]))
        need = s0 + speed * cfg.horizon + 1.0
        for route in routes.routes(lid, need, cfg.max_routes):
            xy, s = routes.polyline(route)
            st = s0 + speed * t
            x = np.interp(st, s, xy[:, 0])
            y = np.interp(st, s, xy[:, 1])
            seg = np.diff(xy, axis=0)
            hs = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
            h = np.interp(st, (s[:-1] + s[1:]) / 2, hs)
            beyond = st > s[-1] + 1e-9  # the route ends (dead end): the trace stops there
            x[beyond] = np.nan
            y[beyond] = np.nan
            h[beyond] = np.nan
            v = np.where(beyond, np.nan, speed)
            _append(rows, i, kind, p, x, y, h, v, route)
    P = len(rows["x"])
    if P == 0:
        return PhantomPredictions.empty(t)
    x = np.array(rows["x"])
    heading = np.array(rows["heading"])
    kind = np.array(rows["kind"])
    cov = _covariance(cfg, kind, heading, T)
    length = np.array(rows["length"])
    width = np.array(rows["width"])
    ls, ws = _inflation(cfg, kind, t)
    return PhantomPredictions(
        t=t,
        agent=np.array(rows["agent"]),
        spawn=np.array(rows["spawn"]),
        kind=kind,
        length=length,
        width=width,
        x=x,
        y=np.array(rows["y"]),
        heading=heading,
        v=np.array(rows["v"]),
        cov=cov,
        occ_length=length[:, None] * ls,
        occ_width=width[:, None] * ws,
        route=tuple(rows["route"]),
    )


def _covariance(cfg: PhantomConfig, kind: np.ndarray, heading: np.ndarray, T: int) -> np.ndarray:
    """(P, T, 2, 2) position covariance of the configured model."""
    growth = cfg.cov_growth ** np.arange(T)
    P = kind.shape[0]
    cov = np.zeros((P, T, 2, 2))
    if cfg.covariance == "isotropic":
        cov[..., 0, 0] = cov[..., 1, 1] = cfg.initial_variance * growth
        return cov
    sl = np.array([cfg.agents[AgentType(k)].sigma_long for k in kind])
    sw = np.array([cfg.agents[AgentType(k)].sigma_lat for k in kind])
    hh = np.where(np.isfinite(heading), heading, 0.0)
    c, s = np.cos(hh), np.sin(hh)
    a = (sl**2)[:, None] * growth
    b = (sw**2)[:, None] * growth
    cov[..., 0, 0] = a * c * c + b * s * s
    cov[..., 1, 1] = a * s * s + b * c * c
    cov[..., 0, 1] = cov[..., 1, 0] = (a - b) * c * s
    return cov


def _inflation(
    cfg: PhantomConfig, kind: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(P, T) factors on the nominal length and width of the configured model."""
    (l0, l1), (w0, w1) = cfg.length_scale, cfg.width_scale
    if cfg.inflation == "per_type":
        bike = (kind == int(AgentType.BICYCLE))[:, None]
        shape = (kind.shape[0], t.shape[0])
        return (
            np.broadcast_to(np.where(bike, l1, l0), shape),
            np.broadcast_to(np.where(bike, w1, w0), shape),
        )
    frac = t / t[-1] if t[-1] > 0 else np.zeros_like(t)
    ramp = np.broadcast_to(frac[None], (kind.shape[0], t.shape[0]))
    return l0 + (l1 - l0) * ramp, w0 + (w1 - w0) * ramp


def _arc_position(c: np.ndarray, cs: np.ndarray, p: np.ndarray) -> float:
    """Arc length along the polyline c (K, 2) (vertex arc lengths cs) of its point
    nearest p: where the spawn point lies, not the nearest vertex."""
    a, ab = c[:-1], np.diff(c, axis=0)
    ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    u = np.clip(np.einsum("ij,ij->i", p - a, ab) / ab2, 0.0, 1.0)
    k = int(np.argmin(np.linalg.norm(a + u[:, None] * ab - p, axis=1)))
    return float(cs[k] + u[k] * np.sqrt(ab2[k]))


def _append(rows, i, kind, p, x, y, h, v, route) -> None:
    rows["agent"].append(i)
    rows["spawn"].append(i)
    rows["kind"].append(int(kind))
    rows["length"].append(p.length)
    rows["width"].append(p.width)
    rows["x"].append(x)
    rows["y"].append(y)
    rows["heading"].append(h)
    rows["v"].append(v)
    rows["route"].append(route)
