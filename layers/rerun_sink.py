"""Log drawables to a rerun (0.41) recording stream; entity paths = drawable names.

Filled polygons become a Mesh3D at the name with their outline as LineStrips3D at
"<name>/outline" (the same child the viser sink draws); lines LineStrips3D, points
Points3D, boxes rotated Boxes3D, ellipses flat Ellipsoids3D, labels Points3D with labels.
An empty drawable is logged as an empty archetype, so it clears what an earlier step
showed under that name.

Two ways in: `log_drawables` logs at the stream's current time (one call per entity), and
`ColumnLog` gathers many steps and sends each entity as columns at the end (one call per
entity and field for the whole run, which is what keeps recording cheap).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from ._mesh import color_array, outline_strips, to_3d, triangulate
from .drawables import Boxes, Drawable, Ellipses, Labels, Lines, Points, Polygons

OUTLINE_WIDTH = 1.0
LABEL_RADIUS = 0.15
# Fields holding one value per row (rerun splats them over the row's instances); their
# archetype constructors take a single value.
MONO = {"albedo_factor", "fill_mode", "show_labels"}


def _u8(c: np.ndarray) -> np.ndarray:
    return (np.clip(np.asarray(c, dtype=float), 0, 1) * 255 + 0.5).astype(np.uint8)


def _alpha(opacity: float) -> int:
    return int(round(float(np.clip(opacity, 0, 1)) * 255))


def _colors(colors, n: int, opacity: float = 1.0) -> np.ndarray:
    """(n, 4) RGBA, or (1, 4) for a single colour (splat over the row)."""
    single = np.asarray(colors).ndim == 1
    rgb = _u8(color_array(colors, 1 if single else n))
    a = np.full((rgb.shape[0], 1), _alpha(opacity), np.uint8)
    return np.hstack([rgb, a])


def _strips3(strips: Iterable[np.ndarray], z: float) -> list[np.ndarray]:
    return [to_3d(s, z).astype(np.float32) for s in strips if len(s) >= 2]


def _yaw_quat_xyzw(yaw: np.ndarray) -> np.ndarray:
    yaw = np.asarray(yaw, dtype=float).reshape(-1)
    z = np.zeros_like(yaw)
    return np.column_stack([z, z, np.sin(yaw / 2), np.cos(yaw / 2)]).astype(np.float32)


def _radius(width: float) -> np.ndarray:
    return np.array([rr.Radius.ui_points(float(width))], np.float32)


Fields = dict[str, Any]


def _line_fields(d: Lines) -> Fields:
    per_strip = np.asarray(d.colors).ndim > 1
    n = len(d.strips)
    uniform = n > 0 and all(len(s) == len(d.strips[0]) for s in d.strips)
    if uniform and len(d.strips[0]) >= 2:  # one (L, K, 3) array, no loop over strips
        a = np.asarray(d.strips, dtype=np.float32).reshape(n, -1, 2)
        strips: Any = np.concatenate([a, np.full(a.shape[:2] + (1,), d.z, np.float32)], axis=2)
        keep = list(range(n))
    else:
        keep = [i for i, s in enumerate(d.strips) if len(s) >= 2]
        strips = [to_3d(d.strips[i], d.z).astype(np.float32) for i in keep]
    if per_strip:
        cols = _colors(color_array(d.colors, n)[keep], len(keep))
    else:
        cols = _colors(d.colors, 1)
    return {"strips": strips, "colors": cols, "radii": _radius(d.width)}


def fields(d: Drawable) -> list[tuple[str, type, Fields]]:
    """(entity path, archetype class, {field: per-instance data}) for one drawable."""
    if isinstance(d, Polygons):
        v, f = triangulate(d.geometry)
        out = [
            (
                d.name,
                rr.Mesh3D,
                {
                    "vertex_positions": to_3d(v, d.z).astype(np.float32),
                    "triangle_indices": f.astype(np.uint32),
                    "albedo_factor": _colors(d.color, 1, d.opacity),
                },
            )
        ]
        if d.outline is not None:
            strips = _strips3(outline_strips(d.geometry), d.z + 0.001)
            out.append(
                (
                    f"{d.name}/outline",
                    rr.LineStrips3D,
                    {
                        "strips": strips,
                        "colors": _colors(d.outline, len(strips)),
                        "radii": _radius(OUTLINE_WIDTH),
                    },
                )
            )
        return out
    if isinstance(d, Lines):
        return [(d.name, rr.LineStrips3D, _line_fields(d))]
    if isinstance(d, Points):
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        return [
            (
                d.name,
                rr.Points3D,
                {
                    "positions": to_3d(xy, d.z).astype(np.float32),
                    "colors": _colors(d.colors, xy.shape[0]),
                    "radii": np.array([float(d.size) / 2], np.float32),
                },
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
                rr.Boxes3D,
                {
                    "centers": to_3d(xy, d.z + d.height / 2).astype(np.float32),
                    "half_sizes": half.astype(np.float32),
                    "quaternions": _yaw_quat_xyzw(d.heading),
                    "colors": _colors(d.colors, n, d.opacity),
                    "fill_mode": ["solid"],
                },
            )
        ]
    if isinstance(d, Ellipses):
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        n = xy.shape[0]
        half = np.column_stack([np.asarray(d.half_axes, float).reshape(-1, 2), np.full(n, 0.01)])
        return [
            (
                d.name,
                rr.Ellipsoids3D,
                {
                    "centers": to_3d(xy, d.z).astype(np.float32),
                    "half_sizes": half.astype(np.float32),
                    "quaternions": _yaw_quat_xyzw(d.angle),
                    "colors": _colors(d.colors, n, d.opacity),
                    "fill_mode": ["solid"],
                },
            )
        ]
    if isinstance(d, Labels):
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        n = min(xy.shape[0], len(d.texts))
        return [
            (
                d.name,
                rr.Points3D,
                {
                    "positions": to_3d(xy[:n], d.z).astype(np.float32),
                    "labels": [str(t) for t in d.texts[:n]],
                    "radii": np.array([LABEL_RADIUS], np.float32),
                    "colors": np.array([[40, 40, 40, 255]], np.uint8),
                    "show_labels": [True],
                },
            )
        ]
    raise TypeError(f"not a drawable: {d!r}")


def _archetype(cls: type, f: Fields) -> Any:
    kw = {k: (v[0] if k in MONO else v) for k, v in f.items()}
    if cls is rr.LineStrips3D:
        kw["strips"] = _strip_data(kw["strips"])
    return cls(**kw)


def archetypes(d: Drawable) -> list[tuple[str, Any]]:
    """(entity path, archetype) pairs for one drawable."""
    return [(p, _archetype(cls, f)) for p, cls, f in fields(d)]


def entity_paths(drawables: Iterable[Drawable]) -> list[str]:
    """The entity paths `log_drawables` writes for these drawables."""
    return [p for d in drawables for p, _, _ in fields(d)]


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


def _strip_data(strips):
    """Strips for rerun: one (L, K, 3) array when all have K points (rerun's fast path: a
    single arrow conversion instead of one per strip), else the list."""
    if isinstance(strips, np.ndarray):
        return strips
    if strips and all(len(s) == len(strips[0]) for s in strips):
        return np.stack(strips).astype(np.float32)
    return strips


def _concat(name: str, rows: list[Any]) -> Any:
    if name == "strips":
        arrays = [r for r in rows if len(r)]
        if arrays and all(
            isinstance(r, np.ndarray) and r.shape[1:] == arrays[0].shape[1:] for r in arrays
        ):
            return np.concatenate(arrays)
    if name in ("strips", "labels", "fill_mode", "show_labels"):
        flat = [x for r in rows for x in r]
        return _strip_data(flat) if name == "strips" else flat
    arrays = [np.asarray(r) for r in rows]
    width = next((a.shape[1:] for a in arrays if a.size), arrays[0].shape[1:])
    return np.concatenate([a.reshape((-1,) + tuple(width)) for a in arrays])


@dataclass
class _Entity:
    cls: type
    rows: list[int] = field(default_factory=list)
    data: dict[str, list[Any]] = field(default_factory=dict)


class ColumnLog:
    """Collect drawables step by step; `send` writes each entity's rows as columns.

    Every entity gets one row per step from its first appearance on; a step that lacks it
    gets an empty row (so nothing lingers from the step before).
    """

    def __init__(self, timelines: tuple[str, ...] = ("step", "sim_time")) -> None:
        self.timelines = timelines
        self.times: list[tuple[int, float]] = []
        self.entities: dict[str, _Entity] = {}

    def add(self, step: int, time: float, drawables: Iterable[Drawable]) -> list[str]:
        r = len(self.times)
        self.times.append((int(step), float(time)))
        paths = []
        for d in drawables:
            for path, cls, f in fields(d):
                e = self.entities.setdefault(path, _Entity(cls))
                e.rows.append(r)
                for k, v in f.items():
                    e.data.setdefault(k, []).append(v)
                paths.append(path)
        return paths

    def _filled(self, e: _Entity) -> tuple[list[int], dict[str, list[Any]]]:
        """Rows from the first appearance to the last step, gaps as empty rows."""
        first = e.rows[0]
        at = dict(zip(e.rows, range(len(e.rows)), strict=True))
        rows = list(range(first, len(self.times)))
        out: dict[str, list[Any]] = {}
        for k, vals in e.data.items():
            empty = vals[0][:0] if hasattr(vals[0], "shape") else []
            out[k] = [vals[at[r]] if r in at else empty for r in rows]
        return rows, out

    def send(self, rec: rr.RecordingStream) -> None:
        for path, e in self.entities.items():
            rows, data = self._filled(e)
            steps = [self.times[r][0] for r in rows]
            secs = [self.times[r][1] for r in rows]
            columns = []
            for k, vals in data.items():
                lengths = [len(v) for v in vals]
                cols = e.cls.columns(**{k: _concat(k, vals)})
                columns.extend(cols.partition(lengths))
            rec.send_columns(
                path,
                indexes=[
                    rr.TimeColumn(self.timelines[0], sequence=steps),
                    rr.TimeColumn(self.timelines[1], duration=secs),
                ],
                columns=columns,
            )
