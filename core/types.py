"""The nouns of the pipeline: frozen dataclasses over numpy arrays, validated once.

Units: metres, seconds, radians, m/s, m/s^2. Angles are yaw in the map frame
(counter-clockwise from +x). Batched arrays are (trajectories N x timesteps T) for ego
candidates and (predictions P x timesteps T) for phantom agents; both share one time grid.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


class AgentType(enum.IntEnum):
    """Road-user classes used for phantoms, obstacles and the harm model."""

    PEDESTRIAN = 0
    BICYCLE = 1
    CAR = 2
    TRUCK = 3
    BUS = 4
    MOTORCYCLE = 5
    STATIC = 6  # parked vehicles, buildings, road boundaries, construction zones

    @property
    def label(self) -> str:
        return self.name.lower()

    @property
    def unprotected(self) -> bool:
        """Vulnerable road users use the unprotected injury model."""
        return self in (AgentType.PEDESTRIAN, AgentType.BICYCLE, AgentType.MOTORCYCLE)


def _arr(name: str, value, ndim: int | None = None, shape: tuple | None = None) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if ndim is not None and a.ndim != ndim:
        raise ValueError(f"{name}: expected {ndim} dimensions, got shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class EgoParams:
    """Ego vehicle parameters.

    length, width, wheelbase in m; max_accel and max_decel (both positive) in m/s^2;
    max_curvature in 1/m; max_curvature_rate in 1/(m s); max_yaw_rate in rad/s; max_speed in m/s;
    max_lat_accel (v^2 kappa) in m/s^2.

    max_decel is the vehicle's largest deceleration: the a_max of the brake threat number, the
    planner's feasibility limit and the deceleration of its emergency stop. The default 11.5
    m/s^2 is that of the paper's vehicle (CommonRoad vehicle model 2).
    """

    length: float = 4.5
    width: float = 1.8
    wheelbase: float = 2.7
    max_accel: float = 3.0
    max_decel: float = 11.5
    max_curvature: float = 0.3
    max_curvature_rate: float = 0.4
    max_yaw_rate: float = 1.2
    max_speed: float = 20.0
    max_lat_accel: float = 5.0

    def __post_init__(self) -> None:
        for name in (
            "length",
            "width",
            "wheelbase",
            "max_accel",
            "max_decel",
            "max_curvature",
            "max_curvature_rate",
            "max_yaw_rate",
            "max_speed",
            "max_lat_accel",
        ):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"ego parameter {name} must be a positive number, got {v!r}")

    @property
    def mass(self) -> float:
        """Mass in kg from the harm model's car formula."""
        return car_mass(self.length, self.width)


def car_mass(length: float | np.ndarray, width: float | np.ndarray) -> float | np.ndarray:
    """Vehicle mass in kg from footprint, after the harm model: -1333.5 + 526.9 (l w)^0.8."""
    return np.maximum(-1333.5 + 526.9 * (np.asarray(length) * np.asarray(width)) ** 0.8, 100.0)


@dataclass(frozen=True)
class EgoState:
    """Ego state at one instant: x, y (m), heading (rad), v (m/s), a (m/s^2), time (s)."""

    x: float
    y: float
    heading: float
    v: float
    a: float = 0.0
    time: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "heading", "v", "a", "time"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"ego state {name} must be finite, got {getattr(self, name)!r}")

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])


@dataclass(frozen=True)
class TrajectoryBatch:
    """N candidate ego trajectories on a shared time grid.

    t: (T,) s from the planning instant (t[0] = 0). x, y (m), heading (rad), v (m/s),
    a (m/s^2), kappa (1/m): (N, T). s, d (m, Frenet coordinates along the reference path)
    are optional (N, T); library users may leave them None.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    v: np.ndarray
    a: np.ndarray
    kappa: np.ndarray | None = None
    s: np.ndarray | None = None
    d: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = _arr("t", self.t, ndim=1)
        object.__setattr__(self, "t", t)
        x = _arr("x", self.x, ndim=2)
        if x.shape[1] != t.shape[0]:
            raise ValueError(f"x: expected {t.shape[0]} timesteps, got shape {x.shape}")
        object.__setattr__(self, "x", x)
        for name in ("y", "heading", "v", "a"):
            object.__setattr__(self, name, _arr(name, getattr(self, name), shape=x.shape))
        kappa = self.kappa if self.kappa is not None else np.zeros(x.shape)
        object.__setattr__(self, "kappa", _arr("kappa", kappa, shape=x.shape))
        for name in ("s", "d"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _arr(name, getattr(self, name), shape=x.shape))

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def steps(self) -> int:
        return self.x.shape[1]

    def take(self, index: np.ndarray | list[int] | slice) -> TrajectoryBatch:
        """A sub-batch of the given trajectory indices."""

        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[index]

        return TrajectoryBatch(
            t=self.t,
            x=self.x[index],
            y=self.y[index],
            heading=self.heading[index],
            v=self.v[index],
            a=self.a[index],
            kappa=pick(self.kappa),
            s=pick(self.s),
            d=pick(self.d),
        )


@dataclass(frozen=True)
class PhantomPredictions:
    """Predicted motion of P phantom-agent traces on the time grid t (T,).

    One agent may have several traces (one per route). agent: (P,) int agent id;
    spawn: (P,) int index of the spawn point it came from; kind: (P,) int AgentType codes.
    length, width: (P,) nominal footprint in m. x, y (m), heading (rad), v (m/s): (P, T);
    NaN after a trace leaves the road network (those steps are ignored by the metrics).
    cov: (P, T, 2, 2) position covariance in m^2 (map frame).
    occ_length, occ_width: (P, T) inflated footprint in m that covers the prediction
    uncertainty (worst case); always >= the nominal size.
    route: (P,) tuple of lanelet ids per trace (empty for pedestrians).
    """

    t: np.ndarray
    agent: np.ndarray
    spawn: np.ndarray
    kind: np.ndarray
    length: np.ndarray
    width: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    v: np.ndarray
    cov: np.ndarray
    occ_length: np.ndarray
    occ_width: np.ndarray
    route: tuple[tuple[int, ...], ...] = field(default=())

    def __post_init__(self) -> None:
        t = _arr("t", self.t, ndim=1)
        object.__setattr__(self, "t", t)
        x = _arr("x", self.x, ndim=2)
        p = x.shape[0]
        if x.shape[1] != t.shape[0]:
            raise ValueError(f"x: expected {t.shape[0]} timesteps, got shape {x.shape}")
        object.__setattr__(self, "x", x)
        for name in ("y", "heading", "v", "occ_length", "occ_width"):
            object.__setattr__(self, name, _arr(name, getattr(self, name), shape=x.shape))
        for name in ("length", "width"):
            object.__setattr__(self, name, _arr(name, getattr(self, name), shape=(p,)))
        object.__setattr__(self, "cov", _arr("cov", self.cov, shape=x.shape + (2, 2)))
        for name in ("agent", "spawn", "kind"):
            a = np.asarray(getattr(self, name), dtype=np.int64)
            if a.shape != (p,):
                raise ValueError(f"{name}: expected shape {(p,)}, got {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        route = tuple(tuple(int(i) for i in r) for r in self.route) if self.route else ((),) * p
        if len(route) != p:
            raise ValueError(f"route: expected {p} entries, got {len(route)}")
        object.__setattr__(self, "route", route)

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @staticmethod
    def empty(t: np.ndarray) -> PhantomPredictions:
        """No phantoms on the time grid t."""
        t = np.asarray(t, dtype=np.float64)
        z = np.zeros((0, t.shape[0]))
        return PhantomPredictions(
            t=t,
            agent=np.zeros(0, int),
            spawn=np.zeros(0, int),
            kind=np.zeros(0, int),
            length=np.zeros(0),
            width=np.zeros(0),
            x=z,
            y=z,
            heading=z,
            v=z,
            cov=np.zeros((0, t.shape[0], 2, 2)),
            occ_length=z,
            occ_width=z,
            route=(),
        )


@dataclass(frozen=True)
class ObstacleSet:
    """K obstacles at one instant, as the sensor model and spawn-point search see them.

    ids: (K,) int; kind: (K,) AgentType codes; static: (K,) bool; x, y (m), heading (rad),
    v (m/s), length, width (m): (K,). footprints: K shapely polygons (oriented rectangles
    unless the obstacle has another shape).
    """

    ids: np.ndarray
    kind: np.ndarray
    static: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    v: np.ndarray
    length: np.ndarray
    width: np.ndarray
    footprints: tuple = ()

    def __post_init__(self) -> None:
        ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        k = ids.shape[0]
        ids.setflags(write=False)
        object.__setattr__(self, "ids", ids)
        for name in ("x", "y", "heading", "v", "length", "width"):
            a = _arr(name, getattr(self, name), shape=(k,))
            if not np.all(np.isfinite(a)):
                raise ValueError(f"obstacles: {name} must be finite")
            object.__setattr__(self, name, a)
        if np.any(self.length <= 0) or np.any(self.width <= 0):
            raise ValueError("obstacles: length and width must be positive")
        kind = np.asarray(self.kind, dtype=np.int64).reshape(k)
        static = np.asarray(self.static, dtype=bool).reshape(k)
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "static", static)
        fps = tuple(self.footprints)
        if not fps and k:
            import shapely

            fps = tuple(
                shapely.polygons(
                    _rect_corners(self.x, self.y, self.heading, self.length, self.width)
                )
            )
        if len(fps) != k:
            raise ValueError(f"obstacles: expected {k} footprints, got {len(fps)}")
        object.__setattr__(self, "footprints", fps)

    @property
    def n(self) -> int:
        return self.ids.shape[0]

    @staticmethod
    def empty() -> ObstacleSet:
        z = np.zeros(0)
        return ObstacleSet(
            np.zeros(0, int), np.zeros(0, int), np.zeros(0, bool), z, z, z, z, z, z, ()
        )

    @staticmethod
    def from_arrays(ids, x, y, heading, v, length, width, kind=None, static=None) -> ObstacleSet:
        """Rectangular obstacles from plain arrays (kind defaults to CAR, static to v == 0)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        k = ids.shape[0]
        v = np.broadcast_to(np.asarray(v, dtype=float), (k,))
        kind = np.full(k, int(AgentType.CAR)) if kind is None else kind
        static = (v == 0) if static is None else static
        return ObstacleSet(
            ids,
            kind,
            static,
            x,
            y,
            heading,
            v,
            np.broadcast_to(np.asarray(length, float), (k,)),
            np.broadcast_to(np.asarray(width, float), (k,)),
        )

    def subset(self, mask_or_index) -> ObstacleSet:
        idx = np.arange(self.n)[mask_or_index]
        return ObstacleSet(
            self.ids[idx],
            self.kind[idx],
            self.static[idx],
            self.x[idx],
            self.y[idx],
            self.heading[idx],
            self.v[idx],
            self.length[idx],
            self.width[idx],
            tuple(self.footprints[i] for i in idx),
        )


def _rect_corners(x, y, heading, length, width) -> np.ndarray:
    """(K, 4, 2) corners of oriented rectangles (counter-clockwise)."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = np.asarray(length) / 2, np.asarray(width) / 2
    lx = np.stack([hl, -hl, -hl, hl], axis=-1)
    ly = np.stack([hw, hw, -hw, -hw], axis=-1)
    px = np.asarray(x)[..., None] + lx * c[..., None] - ly * s[..., None]
    py = np.asarray(y)[..., None] + lx * s[..., None] + ly * c[..., None]
    return np.stack([px, py], axis=-1)
