"""Vectorised oriented-rectangle kernels shared by the metrics.

A rectangle is given by its centre, heading as (cos, sin) and half-length a / half-width b.
All functions take flat, broadcast-compatible float64 arrays and never loop in Python.
"""

from __future__ import annotations

import numpy as np


def circumradius(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Radius of the circle around a rectangle with half-sides a, b (centred)."""
    return np.hypot(a, b)


def inradius(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Radius of the largest centred disc inside a rectangle with half-sides a, b."""
    return np.minimum(a, b)


def _projections(dx, dy, c1, s1, c2, s2):
    """Centre offset (dx, dy) = centre2 - centre1 in both frames, and |cos|, |sin| of the
    relative heading."""
    ct = c1 * c2 + s1 * s2
    st = c1 * s2 - s1 * c2
    x1 = dx * c1 + dy * s1
    y1 = dy * c1 - dx * s1
    x2 = dx * c2 + dy * s2
    y2 = dy * c2 - dx * s2
    return x1, y1, x2, y2, ct, st


def rect_overlap(dx, dy, c1, s1, a1, b1, c2, s2, a2, b2) -> np.ndarray:
    """True where two closed rectangles intersect (touching counts), by the separating
    axis theorem on the four edge normals. (dx, dy) = centre2 - centre1."""
    x1, y1, x2, y2, ct, st = _projections(dx, dy, c1, s1, c2, s2)
    act = np.abs(ct)
    ast = np.abs(st)
    ok = np.abs(x1) <= a1 + a2 * act + b2 * ast
    ok &= np.abs(y1) <= b1 + a2 * ast + b2 * act
    ok &= np.abs(x2) <= a2 + a1 * act + b1 * ast
    ok &= np.abs(y2) <= b2 + a1 * ast + b1 * act
    return ok


def _corner_box_distance(x, y, ct, st, a_box, b_box, a, b) -> np.ndarray:
    """Smallest distance from the 4 corners of rectangle (centre x, y; heading ct, st;
    half-sides a, b), given in the frame of an axis-aligned box with half-sides
    a_box, b_box, to that (filled) box."""
    u = (a * ct)[..., None] * np.array([1.0, 1.0, -1.0, -1.0])
    v = (b * st)[..., None] * np.array([1.0, -1.0, 1.0, -1.0])
    w = (a * st)[..., None] * np.array([1.0, 1.0, -1.0, -1.0])
    z = (b * ct)[..., None] * np.array([1.0, -1.0, 1.0, -1.0])
    qx = np.maximum(np.abs(x[..., None] + u - v) - a_box[..., None], 0.0)
    qy = np.maximum(np.abs(y[..., None] + w + z) - b_box[..., None], 0.0)
    return np.sqrt(qx * qx + qy * qy).min(axis=-1)


def rect_distance(dx, dy, c1, s1, a1, b1, c2, s2, a2, b2) -> np.ndarray:
    """Euclidean distance between two closed rectangles, 0 where they touch or overlap.

    For disjoint convex polygons the closest pair includes a vertex of one of them, so the
    distance is the smallest corner-to-rectangle distance taken both ways.
    """
    dx, dy, c1, s1, a1, b1, c2, s2, a2, b2 = np.broadcast_arrays(
        dx, dy, c1, s1, a1, b1, c2, s2, a2, b2
    )
    x1, y1, x2, y2, ct, st = _projections(dx, dy, c1, s1, c2, s2)
    d12 = _corner_box_distance(x1, y1, ct, st, a1, b1, a2, b2)
    d21 = _corner_box_distance(-x2, -y2, ct, -st, a2, b2, a1, b1)
    dist = np.minimum(d12, d21)
    return np.where(rect_overlap(dx, dy, c1, s1, a1, b1, c2, s2, a2, b2), 0.0, dist)
