"""The static world a scenario describes, in the project's own types.

Only `core.commonroad` builds these from CommonRoad; everything else reads them.
Coordinates in m (map frame), angles in rad, times in s (the scenario's time step k sits
at k * dt).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from .shapes import rectangles
from .types import AgentType, _arr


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
    """Everything a scenario file holds that the method needs."""

    scenario_id: str
    source: str
    dt: float
    road: RoadMap
    obstacles: tuple[Obstacle, ...]
    problem: PlanningProblem

    @cached_property
    def obstacle_by_id(self) -> dict[int, Obstacle]:
        return {o.id: o for o in self.obstacles}
