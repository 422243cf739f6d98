"""The nouns of the pipeline: frozen dataclasses over numpy arrays, validated once.

Units: metres, seconds, radians, m/s, m/s^2. Angles are yaw in the map frame
(counter-clockwise from +x). Batched arrays are (trajectories N x timesteps T) for ego
candidates and (predictions P x timesteps T) for phantom agents; both share one time grid.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Self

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


class Batched:
    """Field-wise `take` and `concat` for frozen batches: every field holds one entry per
    element along axis 0 (an array, a tuple, a nested batch, or a mapping of arrays),
    except the fields named in
    `shared` (such as the common time grid), which are the batch's own; None fields stay
    None."""

    shared: ClassVar[tuple[str, ...]] = ()

    def take(self, index: Any) -> Self:
        """The elements at `index` (indices, a boolean mask or a slice), in that order."""

        def pick(name: str, v: Any) -> Any:
            if v is None or name in self.shared:
                return v
            if isinstance(v, Batched):
                return v.take(index)
            if isinstance(v, Mapping):
                return {k: a[index] for k, a in v.items()}
            if isinstance(v, tuple):
                return tuple(v[i] for i in np.arange(len(v))[index].reshape(-1))
            return v[index]

        return type(self)(**{f.name: pick(f.name, getattr(self, f.name)) for f in fields(self)})

    @classmethod
    def concat(cls, parts: Sequence[Self]) -> Self:
        """One batch of the elements of `parts` (at least one), in order; shared fields are
        taken from the first part."""
        if not parts:
            raise ValueError(f"{cls.__name__}.concat needs at least one part")
        out: dict[str, Any] = {}
        for f in fields(cls):  # type: ignore[arg-type]
            vals = [getattr(p, f.name) for p in parts]
            if f.name in cls.shared:
                out[f.name] = vals[0]
            elif any(v is None for v in vals):
                out[f.name] = None
            elif isinstance(vals[0], Batched):
                out[f.name] = type(vals[0]).concat(vals)
            elif isinstance(vals[0], Mapping):
                keys = set(vals[0]).intersection(*vals[1:])
                out[f.name] = {
                    k: np.concatenate([v[k] for v in vals]) for k in vals[0] if k in keys
                }
            elif isinstance(vals[0], tuple):
                out[f.name] = tuple(x for v in vals for x in v)
            else:
                out[f.name] = np.concatenate(vals)
        return cls(**out)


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
    max_speed: float = 50.8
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
class TrajectoryBatch(Batched):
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

    shared: ClassVar[tuple[str, ...]] = ("t",)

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


@dataclass(frozen=True)
class PhantomPredictions(Batched):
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

    shared: ClassVar[tuple[str, ...]] = ("t",)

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
class ObstacleSet(Batched):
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

            from .shapes import rect_corners

            fps = tuple(
                shapely.polygons(
                    rect_corners(self.x, self.y, self.heading, self.length, self.width)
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
        """The obstacles selected by a boolean mask or an index array."""
        return self.take(mask_or_index)
