"""Shapes that several rooms need, each defined once: lanelet polygons and their repair,
the drivable area, oriented boxes, polygonal parts of overlay results, placing a local
shape, and angle wrapping.

Pure numpy/shapely. Units: m, rad.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

EMPTY = shapely.Polygon()
AREA_EPS = 1e-6  # m^2: polygons below this area count as degenerate
SLIVER_BUFFER = 0.01  # m: closing buffer of the drivable area
SLIVER_HOLE_AREA = 0.1  # m^2: holes of the drivable area smaller than this are closed
MIN_PART_AREA = 1e-3  # m^2: overlay slivers along shared edges are far smaller


# ----------------------------------------------------------------------------- angles


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


# ------------------------------------------------------------------------ oriented boxes


def rect_corners(x, y, heading, length, width) -> np.ndarray:
    """(..., 4, 2) corners (counter-clockwise, front-left first) of rectangles centred at
    (x, y) with the given heading and full length / width (arrays broadcast)."""
    x, y, heading = np.asarray(x), np.asarray(y), np.asarray(heading)
    c, s = np.cos(heading), np.sin(heading)
    a, b = np.asarray(length) / 2, np.asarray(width) / 2
    sx = np.array([1.0, -1.0, -1.0, 1.0])
    sy = np.array([1.0, 1.0, -1.0, -1.0])
    px = x[..., None] + (a * c)[..., None] * sx - (b * s)[..., None] * sy
    py = y[..., None] + (a * s)[..., None] * sx + (b * c)[..., None] * sy
    return np.stack([px, py], axis=-1)


def rectangles(x, y, heading, length, width) -> np.ndarray:
    """(K,) oriented rectangles centred at (x, y) (each (K,)), as shapely polygons."""
    return shapely.polygons(rect_corners(np.asarray(x), np.asarray(y), heading, length, width))


def rectangle(x: float, y: float, heading: float, length: float, width: float) -> shapely.Polygon:
    """One oriented rectangle centred at (x, y)."""
    return rectangles(np.array([x]), np.array([y]), np.array([heading]), length, width)[0]


def oriented_box(geom: BaseGeometry) -> tuple[float, float, float]:
    """(heading of the long side in (-pi/2, pi/2], length, width) of the minimum rotated
    bounding rectangle of a geometry."""
    env = shapely.oriented_envelope(geom)
    if env.geom_type != "Polygon":
        b = geom.bounds
        return 0.0, float(b[2] - b[0]), float(b[3] - b[1])
    c = np.asarray(env.exterior.coords)
    e1, e2 = c[1] - c[0], c[2] - c[1]
    l1, l2 = float(np.hypot(*e1)), float(np.hypot(*e2))
    edge, length, width = (e1, l1, l2) if l1 >= l2 else (e2, l2, l1)
    h = math.atan2(edge[1], edge[0])
    if h <= -math.pi / 2:
        h += math.pi
    elif h > math.pi / 2:
        h -= math.pi
    return h, length, width


def place(local: BaseGeometry, x: float, y: float, heading: float) -> BaseGeometry:
    """A shape given in an object's own frame, rotated by heading and moved to (x, y)."""
    c, s = math.cos(heading), math.sin(heading)
    rot = np.array([[c, s], [-s, c]])  # row vectors: p @ rot == R p
    off = np.array([x, y])
    return shapely.transform(local, lambda p: p @ rot + off)


def to_local(geom: BaseGeometry, x: float, y: float, heading: float) -> BaseGeometry:
    """Inverse of `place`: a shape in the frame of an object at (x, y) with heading."""
    c, s = math.cos(heading), math.sin(heading)
    rot = np.array([[c, -s], [s, c]])
    off = np.array([x, y])
    return shapely.transform(geom, lambda p: (p - off) @ rot)


# ----------------------------------------------------------------------- polygonal parts


def polygon_parts(geom: BaseGeometry | None) -> list[shapely.Polygon]:
    """The non-empty polygons of any geometry, nested collections flattened (lines and
    points are dropped)."""
    if geom is None or geom.is_empty:
        return []
    out: list[shapely.Polygon] = []
    for p in shapely.get_parts(geom):
        if p.geom_type == "Polygon":
            if not p.is_empty:
                out.append(p)
        elif p.geom_type in ("MultiPolygon", "GeometryCollection"):
            out.extend(polygon_parts(p))
    return out


def polygonal(geom: BaseGeometry) -> BaseGeometry:
    """The polygonal part of a geometry: the union of its polygons (points and lines of
    collections dropped)."""
    if geom.geom_type in ("Polygon", "MultiPolygon"):
        return geom
    parts = [g for g in shapely.get_parts(geom) if g.geom_type in ("Polygon", "MultiPolygon")]
    return shapely.union_all(parts) if parts else shapely.Polygon()


def overlay_polygons(g: BaseGeometry, min_area: float = MIN_PART_AREA) -> BaseGeometry:
    """The polygons of one set-operation result, slivers below min_area dropped. Unlike
    `polygonal` it does not union the parts (the parts of one overlay result never
    overlap), which keeps it cheap on the sensor model's hot path."""
    if g.is_empty:
        return EMPTY
    if g.geom_type == "Polygon":
        return g if g.area >= min_area else EMPTY
    parts = shapely.get_parts(shapely.get_parts(g))  # collections may nest multipolygons
    parts = parts[shapely.get_type_id(parts) == 3]  # polygons
    parts = parts[shapely.area(parts) >= min_area]
    if len(parts) == 0:
        return EMPTY
    if len(parts) == 1:
        return parts[0]
    return shapely.multipolygons(parts)


# ------------------------------------------------------------------- lanelets and roads


def lanelet_polygon(left: np.ndarray, right: np.ndarray) -> shapely.Polygon:
    """The ring of a lanelet: its left boundary and its reversed right boundary (K, 2),
    both in driving direction. May be invalid (self-intersecting): see `repair_polygon`."""
    lft = np.asarray(left, dtype=np.float64)[:, :2]
    rgt = np.asarray(right, dtype=np.float64)[::-1, :2]
    return shapely.Polygon(np.concatenate([lft, rgt]))


def repair_polygon(poly: BaseGeometry) -> tuple[BaseGeometry | None, str]:
    """A valid polygonal version of poly and what was done ("" if nothing; None if the
    polygon has no area)."""
    if poly.is_valid and poly.area > AREA_EPS:
        return poly, ""
    fixed = polygonal(shapely.make_valid(poly))
    if fixed.is_empty or fixed.area <= AREA_EPS:
        return None, "zero area"
    return fixed, "self-intersecting polygon repaired"


def close_slivers(area: BaseGeometry) -> BaseGeometry:
    """Close thin gaps and tiny holes of a union of lanelet polygons (the union of real
    lanelet networks carries sliver holes)."""
    closed = area.buffer(SLIVER_BUFFER, join_style="mitre").buffer(
        -SLIVER_BUFFER, join_style="mitre"
    )
    polys = []
    for p in shapely.get_parts(polygonal(closed)):
        holes = [r for r in p.interiors if shapely.Polygon(r).area >= SLIVER_HOLE_AREA]
        polys.append(shapely.Polygon(p.exterior, holes))
    if not polys:
        return area
    return polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)


def drivable_area(polygons: Iterable[BaseGeometry]) -> BaseGeometry:
    """The drivable area: the union of lanelet polygons with slivers closed."""
    polys = [p for p in polygons if not p.is_empty]
    return close_slivers(shapely.union_all(np.array(polys, dtype=object)))
