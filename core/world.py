"""The static world a scenario describes, in the project's own types.

Only `core.commonroad` builds these from CommonRoad; everything else reads them.
Coordinates in m (map frame), angles in rad, times in s (the scenario's time step k sits
at k * dt).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from .shapes import place, rectangle, rectangles, to_local, wrap_angle
from .types import AgentType, ObstacleSet, PhantomPredictions, _arr


@dataclass(frozen=True)
class Lanelet:
    """One lanelet.

    left, right: (K, 2) boundary polylines in driving direction; center: (K, 2).
    successors/predecessors: lanelet ids. left/right: the same-direction neighbour id or
    None. types: CommonRoad lanelet type names (e.g. "urban", "crosswalk", "bicycleLane").
    speed_limit: m/s or None.
    """

    id: int
    left: np.ndarray
    right: np.ndarray
    center: np.ndarray
    polygon: BaseGeometry
    successors: tuple[int, ...] = ()
    predecessors: tuple[int, ...] = ()
    left_neighbor: int | None = None
    right_neighbor: int | None = None
    types: tuple[str, ...] = ()
    speed_limit: float | None = None

    def __post_init__(self) -> None:
        for name in ("left", "right", "center"):
            a = _arr(f"lanelet {self.id} {name}", getattr(self, name), ndim=2)
            if a.shape[1] != 2 or a.shape[0] < 2:
                raise ValueError(f"lanelet {self.id}: {name} needs at least 2 points (K, 2)")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"lanelet {self.id}: {name} has non-finite coordinates")
            object.__setattr__(self, name, a)

    @cached_property
    def center_s(self) -> np.ndarray:
        """(K,) arc length along the centre line in m."""
        seg = np.linalg.norm(np.diff(self.center, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def length(self) -> float:
        return float(self.center_s[-1])


@dataclass(frozen=True)
class RoadMap:
    """The lanelet network and its drivable area (union of lanelet polygons, sliver holes
    closed)."""

    lanelets: Mapping[int, Lanelet]
    drivable: BaseGeometry

    def __post_init__(self) -> None:
        shapely.prepare(self.drivable)

    def lanelets_at(self, xy: np.ndarray) -> list[int]:
        """Ids of the lanelets whose polygon contains the point xy (2,)."""
        pt = shapely.Point(float(xy[0]), float(xy[1]))
        return [lid for lid, ll in self.lanelets.items() if ll.polygon.covers(pt)]

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        return tuple(float(b) for b in self.drivable.bounds)  # type: ignore[return-value]


@dataclass(frozen=True)
class Obstacle:
    """A ground-truth obstacle.

    kind: AgentType (STATIC for parked vehicles, buildings, road boundaries and the like;
    see `role` for the CommonRoad type name). static: never moves. length, width in m
    (for non-rectangular shapes: of the oriented bounding box).
    t0: first time step index with a state. states: (K, 5) per step from t0:
    x, y, heading, v, a. footprints: None for rectangles (placed from the state), else one
    polygon per step (set-based predictions, polygon or circle shapes).
    """

    id: int
    kind: AgentType
    role: str
    static: bool
    length: float
    width: float
    t0: int
    states: np.ndarray
    footprints: tuple[BaseGeometry, ...] | None = None

    def __post_init__(self) -> None:
        st = _arr(f"obstacle {self.id} states", self.states, ndim=2)
        if st.shape[1] != 5 or st.shape[0] < 1:
            raise ValueError(f"obstacle {self.id}: states must be (K>=1, 5), got {st.shape}")
        if not np.all(np.isfinite(st)):
            raise ValueError(f"obstacle {self.id}: states contain NaN or infinite values")
        if not (np.isfinite(self.length) and np.isfinite(self.width)):
            raise ValueError(f"obstacle {self.id}: size must be finite")
        if self.length <= 0 or self.width <= 0:
            raise ValueError(
                f"obstacle {self.id}: size must be positive, got {self.length} x {self.width} m"
            )
        if self.footprints is not None and len(self.footprints) != st.shape[0]:
            raise ValueError(f"obstacle {self.id}: one footprint per state expected")
        object.__setattr__(self, "states", st)

    def state_at(self, step: int) -> np.ndarray | None:
        """(5,) state at the scenario time step, or None before it appears. After its last
        state a dynamic obstacle has left the scenario (None); a static one stays."""
        k = step - self.t0
        if k < 0:
            return None
        if k >= self.states.shape[0]:
            if self.static or self.states.shape[0] == 1:
                return self.states[-1]
            return None
        return self.states[k]

    def footprint_at(self, step: int) -> BaseGeometry | None:
        """The footprint polygon at a time step, or None when absent."""
        st = self.state_at(step)
        if st is None:
            return None
        k = min(step - self.t0, self.states.shape[0] - 1)
        if self.footprints is not None:
            return self.footprints[k]
        return self._rectangles[k]

    def pose_at(self, k: float) -> tuple[np.ndarray, BaseGeometry] | None:
        """(5,) state and footprint at a fractional time step k (in the scenario's steps),
        or None when absent. Between two steps the state is interpolated linearly (the
        heading along the shorter turn) and the footprint moved rigidly with it; at a
        whole step it is exactly that step's."""
        lo = math.floor(k + 1e-9)
        frac = k - lo
        if frac < 1e-9:
            st = self.state_at(lo)
            return None if st is None else (st, self.footprint_at(lo))
        a, b = self.state_at(lo), self.state_at(lo + 1)
        if a is None or b is None:  # appears or leaves in between: present at the nearer step
            near = lo if frac < 0.5 else lo + 1
            st = self.state_at(near)
            return None if st is None else (st, self.footprint_at(near))
        st = a + frac * (b - a)
        st[2] = a[2] + frac * float(wrap_angle(b[2] - a[2]))
        if self.footprints is None:
            fp = rectangle(st[0], st[1], st[2], self.length, self.width)
        else:
            fp = place(to_local(self.footprint_at(lo), a[0], a[1], a[2]), st[0], st[1], st[2])
        return st, fp

    def states_over(self, k: np.ndarray) -> np.ndarray:
        """(T, 5) states at fractional time steps k (T,), interpolated as in `pose_at`;
        a dynamic obstacle's rows after its last state are NaN in x, y (it has left),
        before its first state it holds the first (the caller asks only while present)."""
        n = self.states.shape[0]
        rel = np.asarray(k, dtype=np.float64) - self.t0
        lo = np.floor(rel + 1e-9)
        frac = np.where(rel - lo < 1e-9, 0.0, rel - lo)
        i0 = np.clip(lo, 0, n - 1).astype(np.int64)
        i1 = np.minimum(i0 + 1, n - 1)
        a, b = self.states[i0], self.states[i1]
        st = a + frac[:, None] * (b - a)
        st[:, 2] = a[:, 2] + frac * wrap_angle(b[:, 2] - a[:, 2])
        if not self.static and n > 1:
            st[rel > n - 1 + 1e-9, :2] = np.nan
        return st

    @cached_property
    def _rectangles(self) -> np.ndarray:
        """(K,) footprint rectangles of all states, built once (a pure memo)."""
        return rectangles(
            self.states[:, 0], self.states[:, 1], self.states[:, 2], self.length, self.width
        )


@dataclass(frozen=True)
class Goal:
    """Goal of a planning problem. Any of the parts may be missing.

    area: goal region polygon (union of shapes) or None; lanelets: goal lanelet ids;
    time: (start, end) in s or None; velocity: (min, max) in m/s or None.
    """

    area: BaseGeometry | None = None
    lanelets: tuple[int, ...] = ()
    time: tuple[float, float] | None = None
    velocity: tuple[float, float] | None = None


@dataclass(frozen=True)
class PlanningProblem:
    """The ego's task: initial state (EgoState fields as floats) and goal."""

    id: int
    x: float
    y: float
    heading: float
    v: float
    time: float
    goal: Goal = field(default_factory=Goal)


@dataclass(frozen=True)
class World:
    """Everything a scenario file holds that the method needs. dt: the file's time step
    (s); time t corresponds to the fractional step t / dt."""

    scenario_id: str
    source: str
    dt: float
    road: RoadMap
    obstacles: tuple[Obstacle, ...]
    problem: PlanningProblem

    @cached_property
    def obstacle_by_id(self) -> dict[int, Obstacle]:
        return {o.id: o for o in self.obstacles}

    def obstacles_at(self, time: float) -> ObstacleSet:
        """Ground-truth obstacles present at `time` (s), interpolated between the file's
        time steps (exactly the file's states at its steps)."""
        k = time / self.dt
        rows = []
        for o in self.obstacles:
            pose = o.pose_at(k)
            if pose is not None:
                rows.append((o, *pose))
        if not rows:
            return ObstacleSet.empty()
        st = np.array([r[1] for r in rows])
        return ObstacleSet(
            np.array([o.id for o, _, _ in rows]),
            np.array([int(o.kind) for o, _, _ in rows]),
            np.array([o.static for o, _, _ in rows]),
            st[:, 0],
            st[:, 1],
            st[:, 2],
            st[:, 3],
            np.array([o.length for o, _, _ in rows]),
            np.array([o.width for o, _, _ in rows]),
            tuple(fp for _, _, fp in rows),
        )

    @cached_property
    def _state_table(self) -> tuple:
        """Every obstacle's states in one (S, 5) array, for the batched states_over: the
        table, each obstacle's first row and row count, t0 and static flag, and the row of
        each id in those arrays."""
        obs = self.obstacles
        counts = np.array([o.states.shape[0] for o in obs], dtype=np.int64)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        table = np.concatenate([o.states for o in obs]) if obs else np.zeros((0, 5))
        t0 = np.array([float(o.t0) for o in obs])
        static = np.array([o.static for o in obs], dtype=bool)
        row = {o.id: j for j, o in enumerate(obs)}
        return table, first, counts, t0, static, row

    def states_over(self, ids: tuple[int, ...], k: np.ndarray) -> np.ndarray:
        """(len(ids), T, 5) Obstacle.states_over of the obstacles `ids` at the fractional
        steps k (T,), in one compiled pass (core.frenet_kernels.states_over_kernel, the
        same arithmetic), or obstacle by obstacle when kernels are off."""
        obs = [self.obstacle_by_id[i] for i in ids]
        k = np.ascontiguousarray(k, dtype=np.float64)
        from .metrics import _jit

        if not _jit.enabled():
            return np.array([o.states_over(k) for o in obs])
        from .frenet_kernels import states_over_kernel

        table, first, counts, t0, static, row = self._state_table
        which = np.array([row[i] for i in ids], dtype=np.int64)
        return states_over_kernel(table, first, counts, t0, static, which, k)

    def predict(self, ids: tuple[int, ...], time: float, t: np.ndarray) -> PhantomPredictions:
        """The obstacles' future over a planner's time grid t (s from `time`), from the
        scenario's own trajectories (the planner's prediction of what it sees), with a
        small fixed uncertainty (0.1 m standard deviation)."""
        t = np.asarray(t, dtype=np.float64)
        if not ids:
            return PhantomPredictions.empty(t)
        obs = [self.obstacle_by_id[i] for i in ids]
        k = (time + t) / self.dt
        st = self.states_over(ids, k)
        p, steps = len(ids), t.shape[0]
        cov = np.zeros((p, steps, 2, 2))
        cov[..., 0, 0] = cov[..., 1, 1] = 0.1**2
        length = np.array([o.length for o in obs])
        width = np.array([o.width for o in obs])
        return PhantomPredictions(
            t=t,
            agent=np.array(ids),
            spawn=np.full(p, -1),
            kind=np.array([int(o.kind) for o in obs]),
            length=length,
            width=width,
            x=st[..., 0],
            y=st[..., 1],
            heading=st[..., 2],
            v=st[..., 3],
            cov=cov,
            occ_length=np.repeat(length[:, None], steps, 1),
            occ_width=np.repeat(width[:, None], steps, 1),
        )
