"""Building lanelet networks from simple pieces: straight lanes, circular arcs, links.

Used by the scenario generator and by hand-built test roads; pure numpy/shapely.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace

import numpy as np
import shapely

from .shapes import drivable_area, lanelet_polygon, repair_polygon
from .world import Lanelet, RoadMap


def make_lanelet(
    lid: int,
    center: np.ndarray,
    width: float,
    *,
    types: tuple[str, ...] = ("urban",),
    speed_limit: float | None = None,
) -> Lanelet:
    """A lanelet of constant width around a centre polyline (K, 2)."""
    center = np.asarray(center, dtype=np.float64)
    t = np.gradient(center, axis=0, edge_order=2 if len(center) > 2 else 1)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    n = np.column_stack([-t[:, 1], t[:, 0]])
    left = center + n * width / 2
    right = center - n * width / 2
    return Lanelet(
        id=lid,
        left=left,
        right=right,
        center=center,
        polygon=repair_polygon(lanelet_polygon(left, right))[0] or shapely.Polygon(),
        types=types,
        speed_limit=speed_limit,
    )


def straight(start: tuple[float, float], heading: float, length: float, step: float = 1.0):
    """Centre polyline of a straight piece."""
    n = max(int(np.ceil(length / step)), 1) + 1
    u = np.linspace(0.0, length, n)
    return np.column_stack([start[0] + u * np.cos(heading), start[1] + u * np.sin(heading)])


def arc(start: tuple[float, float], heading: float, radius: float, angle: float, step: float = 0.5):
    """Centre polyline of a circular arc starting at `start` with `heading`, turning by
    `angle` rad (positive: left) on `radius` m."""
    n = max(int(np.ceil(abs(angle) * radius / step)), 2) + 1
    sign = np.sign(angle)
    cx = start[0] - sign * radius * np.sin(heading)
    cy = start[1] + sign * radius * np.cos(heading)
    phi0 = heading - sign * np.pi / 2
    phi = phi0 + np.linspace(0.0, angle, n)
    return np.column_stack([cx + radius * np.cos(phi), cy + radius * np.sin(phi)])


def connect(lanelets: dict[int, Lanelet], pairs: Iterable[tuple[int, int]]) -> None:
    """Add successor/predecessor links (in place on the dict)."""
    for a, b in pairs:
        la, lb = lanelets[a], lanelets[b]
        lanelets[a] = replace(la, successors=tuple(dict.fromkeys(la.successors + (b,))))
        lanelets[b] = replace(lb, predecessors=tuple(dict.fromkeys(lb.predecessors + (a,))))


def neighbours(lanelets: dict[int, Lanelet], left_of: Iterable[tuple[int, int]]) -> None:
    """Mark same-direction neighbours: (a, b) means b is the left neighbour of a."""
    for a, b in left_of:
        lanelets[a] = replace(lanelets[a], left_neighbor=b)
        lanelets[b] = replace(lanelets[b], right_neighbor=a)


def road_map(lanelets: dict[int, Lanelet]) -> RoadMap:
    """A road map of the lanelets with their drivable area."""
    return RoadMap(
        lanelets=dict(lanelets), drivable=drivable_area(ll.polygon for ll in lanelets.values())
    )
