"""Log drawables to a rerun (0.41) recording stream; entity paths = drawable names.

Filled polygons become a Mesh3D at the name with their outline as LineStrips3D at
"<name>/outline" (the same child the viser sink draws); lines LineStrips3D, points
Points3D, boxes rotated Boxes3D, ellipses flat Ellipsoids3D, labels Points3D with labels.
An empty drawable is logged as an empty archetype, so it clears what an earlier step
showed under that name.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import rerun as rr

from ._mesh import color_array, outline_strips, to_3d, triangulate
from .drawables import Boxes, Drawable, Ellipses, Labels, Lines, Points, Polygons

OUTLINE_WIDTH = 1.0
LABEL_RADIUS = 0.15


def _u8(c: np.ndarray) -> np.ndarray:
    return (np.clip(np.asarray(c, dtype=float), 0, 1) * 255 + 0.5).astype(np.uint8)


def _rgba(color, opacity: float = 1.0) -> np.ndarray:
    rgb = _u8(np.asarray(color, dtype=float).reshape(-1)[:3])
    return np.concatenate([rgb, [int(round(np.clip(opacity, 0, 1) * 255))]]).astype(np.uint8)


def _colors(colors, n: int, opacity: float = 1.0) -> np.ndarray:
    rgb = _u8(color_array(colors, n))
    a = np.full((rgb.shape[0], 1), int(round(np.clip(opacity, 0, 1) * 255)), np.uint8)
    return np.hstack([rgb, a])


def _strips3(strips, z: float) -> list[np.ndarray]:
    return [to_3d(s, z).astype(np.float32) for s in strips if len(s) >= 2]


def _strip_batch(strips: list[np.ndarray], z: float):
    """Strips for LineStrips3D: one (L, K, 3) array when all have K points (rerun's fast
    path: a single arrow conversion instead of one per strip), else a list."""
    if strips and all(len(s) == len(strips[0]) for s in strips):
        a = np.stack(strips).astype(np.float32)
        return np.concatenate([a, np.full(a.shape[:2] + (1,), z, np.float32)], axis=2)
    return [to_3d(s, z).astype(np.float32) for s in strips]


def _yaw_quat_xyzw(yaw: np.ndarray) -> np.ndarray:
    yaw = np.asarray(yaw, dtype=float).reshape(-1)
    z = np.zeros_like(yaw)
    return np.column_stack([z, z, np.sin(yaw / 2), np.cos(yaw / 2)]).astype(np.float32)


def archetypes(d: Drawable) -> list[tuple[str, Any]]:
    """(entity path, archetype) pairs for one drawable."""
    if isinstance(d, Polygons):
        v, f = triangulate(d.geometry)
        mesh = rr.Mesh3D(
            vertex_positions=to_3d(v, d.z).astype(np.float32),
            triangle_indices=f.astype(np.uint32),
            albedo_factor=_rgba(d.color, d.opacity),
        )
        out = [(d.name, mesh)]
        if d.outline is not None:
            strips = _strips3(outline_strips(d.geometry), d.z + 0.001)
            out.append(
                (
                    f"{d.name}/outline",
                    rr.LineStrips3D(
                        strips,
                        colors=_colors(d.outline, len(strips)),
                        radii=rr.Radius.ui_points(OUTLINE_WIDTH),
                    ),
                )
            )
        return out
    if isinstance(d, Lines):
        strips = [np.asarray(s, dtype=float).reshape(-1, 2) for s in d.strips]
        keep = [i for i, s in enumerate(strips) if len(s) >= 2]
        cols = color_array(d.colors, len(strips))[keep] if strips else np.zeros((0, 3))
        return [
            (
                d.name,
                rr.LineStrips3D(
                    _strip_batch([strips[i] for i in keep], d.z),
                    colors=_colors(cols, len(keep)),
                    radii=rr.Radius.ui_points(float(d.width)),
                ),
            )
        ]
    if isinstance(d, Points):
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        return [
            (
                d.name,
                rr.Points3D(
                    to_3d(xy, d.z).astype(np.float32),
                    colors=_colors(d.colors, xy.shape[0]),
                    radii=float(d.size) / 2,
                ),
            )
        ]
    if isinstance(d, Boxes):
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        n = xy.shape[0]
        half = np.column_stack(
            [
                np.asarray(d.length, float).reshape(-1) / 2,
                np.asarray(d.width, float).reshape(-1) / 2,
                np.full(n, d.height / 2),
            ]
        )
        return [
            (
                d.name,
                rr.Boxes3D(
                    centers=to_3d(xy, d.z + d.height / 2).astype(np.float32),
                    half_sizes=half.astype(np.float32),
                    quaternions=_yaw_quat_xyzw(d.heading),
                    colors=_colors(d.colors, n, d.opacity),
                    fill_mode="solid",
                ),
            )
        ]
    if isinstance(d, Ellipses):
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        n = xy.shape[0]
        half = np.column_stack([np.asarray(d.half_axes, float).reshape(-1, 2), np.full(n, 0.01)])
        return [
            (
                d.name,
                rr.Ellipsoids3D(
                    centers=to_3d(xy, d.z).astype(np.float32),
                    half_sizes=half.astype(np.float32),
                    quaternions=_yaw_quat_xyzw(d.angle),
                    colors=_colors(d.colors, n, d.opacity),
                    fill_mode="solid",
                ),
            )
        ]
    if isinstance(d, Labels):
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        n = min(xy.shape[0], len(d.texts))
        return [
            (
                d.name,
                rr.Points3D(
                    to_3d(xy[:n], d.z).astype(np.float32),
                    labels=[str(t) for t in d.texts[:n]],
                    radii=LABEL_RADIUS,
                    colors=np.full((n, 3), 40, np.uint8),
                    show_labels=True,
                ),
            )
        ]
    raise TypeError(f"not a drawable: {d!r}")


def entity_paths(drawables: Iterable[Drawable]) -> list[str]:
    """The entity paths `log_drawables` writes for these drawables."""
    return [p for d in drawables for p, _ in archetypes(d)]


def log_drawables(
    rec: rr.RecordingStream, drawables: Iterable[Drawable], static: bool = False
) -> list[str]:
    """Log every drawable at the stream's current time (or as static); returns the
    entity paths written."""
    paths = []
    for d in drawables:
        for path, arch in archetypes(d):
            rec.log(path, arch, static=static)
            paths.append(path)
    return paths
