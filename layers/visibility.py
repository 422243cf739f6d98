"""The visibility layer: what the sensor sees (green), what obstacles hide (red), what the
road boundary hides (orange), after the paper's figure colours, and the sensor range."""

from __future__ import annotations

import numpy as np
import shapely

from occluscope.core.sensor import Visibility

from .drawables import (
    OCCLUDED_BOUNDARY,
    OCCLUDED_OBSTACLE,
    VISIBLE,
    Drawable,
    Lines,
    Polygons,
)

Z_VISIBLE = 0.02
Z_OCCLUDED = 0.03
RANGE_COLOR = (0.35, 0.55, 0.36)


def _darker(c, f: float = 0.7):
    return (c[0] * f, c[1] * f, c[2] * f)


def range_outline(
    origin: np.ndarray, heading: float, radius: float, fov_deg: float = 360.0, n: int = 96
) -> np.ndarray:
    """(K, 2) outline of the sensor sector (a closed circle for a full 360 deg sensor)."""
    o = np.asarray(origin, dtype=float)
    if fov_deg >= 360:
        a = heading + np.linspace(-np.pi, np.pi, n + 1)
        return o + radius * np.column_stack([np.cos(a), np.sin(a)])
    half = np.radians(fov_deg) / 2
    a = heading + np.linspace(-half, half, max(int(n * fov_deg / 360), 2) + 1)
    arc = o + radius * np.column_stack([np.cos(a), np.sin(a)])
    return np.vstack([o, arc, o])


def _rings(geom) -> tuple[np.ndarray, ...]:
    out = []
    for p in shapely.get_parts(geom):
        if p.geom_type != "Polygon" or p.is_empty:
            continue
        out.append(np.asarray(p.exterior.coords)[:, :2])
    return tuple(out)


def visibility_drawables(
    vis: Visibility, radius: float | None = None, fov_deg: float = 360.0
) -> list[Drawable]:
    """Visible / occluded areas by cause and the sensor range outline (the full sector
    when `radius` is known, else the outline of what lies in range on the road)."""
    if radius is not None:
        strips = (range_outline(vis.origin, vis.heading, radius, fov_deg),)
    else:
        strips = _rings(vis.in_range)
    return [
        Polygons(
            "visibility/visible",
            vis.visible,
            VISIBLE,
            opacity=0.55,
            z=Z_VISIBLE,
            outline=_darker(VISIBLE),
        ),
        Polygons(
            "visibility/occluded_obstacles",
            vis.occluded_obstacles,
            OCCLUDED_OBSTACLE,
            opacity=0.55,
            z=Z_OCCLUDED,
            outline=_darker(OCCLUDED_OBSTACLE),
        ),
        Polygons(
            "visibility/occluded_boundary",
            vis.occluded_boundary,
            OCCLUDED_BOUNDARY,
            opacity=0.55,
            z=Z_OCCLUDED,
            outline=_darker(OCCLUDED_BOUNDARY),
        ),
        Lines("visibility/range", strips, RANGE_COLOR, width=1.5, z=Z_OCCLUDED),
    ]
