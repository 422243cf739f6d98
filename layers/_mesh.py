"""Geometry shared by the sinks: polygon triangulation, outlines, colour arrays.

Pure numpy/shapely; no renderer imports.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from occluscope.core.shapes import polygon_parts

from .drawables import Color


def triangulate(geom: BaseGeometry | None) -> tuple[np.ndarray, np.ndarray]:
    """(V, 2) vertices and (F, 3) faces of a (multi)polygon, holes respected."""
    parts = polygon_parts(geom)
    if not parts:
        return np.zeros((0, 2)), np.zeros((0, 3), dtype=np.uint32)
    tris = shapely.constrained_delaunay_triangles(shapely.MultiPolygon(parts))
    coords = shapely.get_coordinates(tris)
    if coords.shape[0] == 0:
        return np.zeros((0, 2)), np.zeros((0, 3), dtype=np.uint32)
    v = coords.reshape(-1, 4, 2)[:, :3].reshape(-1, 2)
    f = np.arange(v.shape[0], dtype=np.uint32).reshape(-1, 3)
    return v, f


def outline_strips(geom: BaseGeometry | None) -> tuple[np.ndarray, ...]:
    """Closed rings (exteriors and holes) of a (multi)polygon as (K, 2) arrays."""
    out = []
    for p in polygon_parts(geom):
        out.append(np.asarray(p.exterior.coords)[:, :2])
        out.extend(np.asarray(r.coords)[:, :2] for r in p.interiors)
    return tuple(out)


def color_array(colors: np.ndarray | Color, n: int) -> np.ndarray:
    """(n, 3) float sRGB colours from one colour or per-item colours."""
    c = np.asarray(colors, dtype=float)
    if c.ndim == 1:
        return np.broadcast_to(c[:3], (n, 3)).copy()
    c = c.reshape(-1, 3)[:n]
    if c.shape[0] < n:  # too few colours: pad with the last one (grey when there is none)
        last = c[-1] if c.shape[0] else np.full(3, 0.5)
        c = np.vstack([c, np.broadcast_to(last, (n - c.shape[0], 3))])
    return c


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.clip(np.asarray(c, dtype=float), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def to_3d(xy: np.ndarray, z: float) -> np.ndarray:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.column_stack([xy, np.full(xy.shape[0], z)])


def yaw_wxyz(yaw: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (w, x, y, z) of rotations about +z."""
    yaw = np.asarray(yaw, dtype=float).reshape(-1)
    z = np.zeros_like(yaw)
    return np.column_stack([np.cos(yaw / 2), z, z, np.sin(yaw / 2)])


def unit_box() -> tuple[np.ndarray, np.ndarray]:
    """A 1 x 1 x 1 cube centred at the origin: (8, 3) vertices, (12, 3) faces."""
    v = np.array([[x, y, z] for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)])
    f = np.array(
        [
            [0, 2, 1],
            [1, 2, 3],  # bottom
            [4, 5, 6],
            [5, 7, 6],  # top
            [0, 1, 4],
            [1, 5, 4],  # -y
            [2, 6, 3],
            [3, 6, 7],  # +y
            [0, 4, 2],
            [2, 4, 6],  # -x
            [1, 3, 5],
            [3, 7, 5],  # +x
        ],
        dtype=np.uint32,
    )
    return v.astype(np.float32), f


def unit_disc(n: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """A unit disc in the xy plane as a triangle fan: (n+1, 3) vertices, (n, 3) faces."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.vstack([[0.0, 0.0, 0.0], np.column_stack([np.cos(a), np.sin(a), np.zeros(n)])])
    i = np.arange(n)
    f = np.column_stack([np.zeros(n, int), 1 + i, 1 + (i + 1) % n]).astype(np.uint32)
    return v.astype(np.float32), f


def ellipse_rings(
    xy: np.ndarray, half_axes: np.ndarray, angle: np.ndarray, n: int = 32
) -> np.ndarray:
    """(N, n+1, 2) closed outlines of ellipses."""
    a = np.linspace(0, 2 * np.pi, n + 1)
    ex = half_axes[:, 0:1] * np.cos(a)[None, :]
    ey = half_axes[:, 1:2] * np.sin(a)[None, :]
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return np.stack([xy[:, 0:1] + c * ex - s * ey, xy[:, 1:2] + s * ex + c * ey], axis=-1)
