"""What layers produce and sinks render: plain, batched, renderer-neutral drawables.

Coordinates are map metres (x, y) with a z for stacking order; colours are sRGB floats in
[0, 1]. Every drawable has a `name`, a path such as "visibility/visible", used as the
viser scene-node name and the rerun entity path, so a user finds the same thing under the
same name in both. One drawable is one batched scene call (never one per trajectory).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shapely.geometry.base import BaseGeometry

Color = tuple[float, float, float]


def hex_color(h: str) -> Color:
    h = h.lstrip("#")
    return (int(h[0:2], 16) / 255, int(h[2:4], 16) / 255, int(h[4:6], 16) / 255)


# The paper's palette.
VISIBLE = hex_color("81AF82")
OCCLUDED_OBSTACLE = hex_color("DC8282")
OCCLUDED_BOUNDARY = hex_color("DBBC82")
ROAD = hex_color("D9D9D9")
ROAD_EDGE = hex_color("5A5A5A")
REFERENCE = hex_color("0065BD")
EGO = hex_color("0065BD")
OBSTACLE = hex_color("4D4D4D")  # dark grey: never confused with the ego's blue
HIDDEN = hex_color("00C2FF")  # bright cyan, drawn on top: the road user the car cannot see
PHANTOM = hex_color("E37222")
VALID = hex_color("2E9E3E")
INVALID_OCCLUSION = hex_color("C0392B")
INFEASIBLE = hex_color("B0B0B0")
COLLIDING = hex_color("7D3C98")
CHOSEN = hex_color("000000")
GOAL = hex_color("A2AD00")
PICKED = hex_color("FFD400")  # the candidate picked in the inspector
COLLISION = hex_color("FF00FF")  # magenta: the collision disc, used for nothing else
CONFLICT = hex_color("8C2D19")  # dark brick: conflict zones, where the ego must not stand
SEEN_EMPTY = hex_color("B8A9E0")  # lavender: occluded now, but the memory knows it is empty
COULD_HOLD = hex_color("7A1F5C")  # plum outline: occluded, and a hidden road user could be there


@dataclass(frozen=True)
class Polygons:
    """Filled (multi)polygons, holes respected, in one colour; optional outline."""

    name: str
    geometry: BaseGeometry
    color: Color
    opacity: float = 1.0
    z: float = 0.0
    outline: Color | None = None


@dataclass(frozen=True)
class Lines:
    """Polylines, one colour each: strips is a list of (K, 2) arrays; colors (L, 3) or one
    colour; width in screen pixels."""

    name: str
    strips: tuple[np.ndarray, ...]
    colors: np.ndarray | Color
    width: float = 2.0
    z: float = 0.0


@dataclass(frozen=True)
class Points:
    """Points (N, 2), per-point colours (N, 3) or one colour; size in m."""

    name: str
    xy: np.ndarray
    colors: np.ndarray | Color
    size: float = 0.5
    z: float = 0.0


@dataclass(frozen=True)
class Boxes:
    """Oriented rectangles: centres (N, 2), heading (N,), length and width (N,)."""

    name: str
    xy: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    width: np.ndarray
    colors: np.ndarray | Color
    opacity: float = 1.0
    z: float = 0.0
    height: float = 0.3


@dataclass(frozen=True)
class Ellipses:
    """Uncertainty ellipses: centres (N, 2), half axes (N, 2) in m, angle (N,) rad."""

    name: str
    xy: np.ndarray
    half_axes: np.ndarray
    angle: np.ndarray
    colors: np.ndarray | Color
    opacity: float = 0.35
    z: float = 0.0


@dataclass(frozen=True)
class Labels:
    """Text labels at points (N, 2)."""

    name: str
    xy: np.ndarray
    texts: tuple[str, ...]
    z: float = 0.0


Drawable = Polygons | Lines | Points | Boxes | Ellipses | Labels
