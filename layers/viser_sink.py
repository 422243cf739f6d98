"""Render drawables into a viser 1.1 scene: one scene node per drawable name.

    sink = ViserSink(server.scene)
    with server.atomic():
        sink.draw(static_drawables(run), group="static")
        sink.draw(all_frame_drawables(frame, run.config), group="frame")
    sink.set_layer_visible("phantoms", False)

Every layer is a frame node "/<layer>"; drawables live below it under their own names, so
hiding a layer hides all of its parts. Drawing the same name again updates its nodes in
place (a node removed and added again is missing from the page for a moment, which showed
frames half drawn); only a drawable of another kind replaces them. The names of a group
that are missing from the next `draw` of that group are removed.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from . import LAYERS
from ._mesh import (
    color_array,
    ellipse_rings,
    outline_strips,
    srgb_to_linear,
    to_3d,
    triangulate,
    unit_box,
    unit_disc,
    yaw_wxyz,
)
from .drawables import Boxes, Drawable, Ellipses, Labels, Lines, Points, Polygons
from .labels import HEIGHT as LABEL_HEIGHT

MAX_LABELS = 40
OUTLINE_WIDTH = 1.5
# Measured in chromium (viser 1.1.1): line-segment vertex colours and batched-mesh instance
# colours are read as linear (sent sRGB they render washed out), point-cloud colours and a
# mesh's single colour as sRGB. Lines and instances are therefore converted to linear.


def _u8(c: np.ndarray) -> np.ndarray:
    return (np.clip(np.asarray(c, dtype=float), 0, 1) * 255 + 0.5).astype(np.uint8)


def _rgb_tuple(c) -> tuple[int, int, int]:
    a = _u8(np.asarray(c, dtype=float).reshape(-1)[:3])
    return (int(a[0]), int(a[1]), int(a[2]))


def segments(strips: Iterable[np.ndarray], colors, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Polylines to (S, 2, 3) segments and (S, 2, 3) linear uint8 colours."""
    strips = [np.asarray(s, dtype=float).reshape(-1, 2) for s in strips]
    cols = color_array(colors, len(strips)) if strips else np.zeros((0, 3))
    segs, segc = [], []
    for s, c in zip(strips, cols, strict=False):
        if s.shape[0] < 2:
            continue
        p = to_3d(s, z)
        segs.append(np.stack([p[:-1], p[1:]], axis=1))
        segc.append(np.broadcast_to(c, (s.shape[0] - 1, 3)))
    if not segs:
        return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
    seg = np.concatenate(segs).astype(np.float32)
    lin = _u8(srgb_to_linear(np.concatenate(segc)))
    return seg, np.repeat(lin[:, None, :], 2, axis=1)


def camera_pose(
    bounds: tuple[float, float, float, float], fov: float = np.radians(50), margin: float = 1.1
) -> dict[str, Any]:
    """A top-down camera looking at the centre of bounds (xmin, ymin, xmax, ymax)."""
    xmin, ymin, xmax, ymax = (float(b) for b in bounds)
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    extent = max(xmax - xmin, ymax - ymin, 1.0) * margin
    h = extent / 2 / np.tan(fov / 2)
    return {
        "position": (cx, cy - 0.01, h),
        "look_at": (cx, cy, 0.0),
        "up": (0.0, 1.0, 0.0),
        "fov": float(fov),
    }


def frame_camera(
    target: Any, bounds: tuple[float, float, float, float], fov: float = np.radians(50)
) -> dict[str, Any]:
    """Point a server's initial camera (new clients) or one client's camera straight down
    at `bounds`. Returns the pose that was set."""
    pose = camera_pose(bounds, fov)
    cam = getattr(target, "initial_camera", None)
    if cam is not None:  # ViserServer
        cam.position = pose["position"]
        cam.look_at = pose["look_at"]
        cam.up = pose["up"]
        cam.fov = pose["fov"]
        return pose
    cam = target.camera  # ClientHandle
    cam.fov = pose["fov"]
    cam.up_direction = pose["up"]
    cam.position = pose["position"]
    cam.look_at = pose["look_at"]
    return pose


class ViserSink:
    """One viser scene node per drawable name, grouped under per-layer frames."""

    def __init__(
        self, scene: Any, layers: Iterable[str] = LAYERS, max_labels: int = MAX_LABELS
    ) -> None:
        self.scene = scene
        self.max_labels = max_labels
        self._layers: dict[str, Any] = {}
        self._layer_visible: dict[str, bool] = {}
        self._handles: dict[str, list[Any]] = {}  # drawable name -> its scene nodes
        self._kinds: dict[str, tuple] = {}  # drawable name -> what its nodes can show
        self._groups: dict[str, set[str]] = {}
        for layer in layers:
            self._layer(layer)

    # -- public -----------------------------------------------------------------------
    def draw(self, drawables: Iterable[Drawable], group: str = "default") -> None:
        """Create or replace one node per drawable; remove this group's vanished names."""
        names: set[str] = set()
        for d in drawables:
            self._layer(d.name.split("/", 1)[0])
            if not self._update(d):
                self._remove_nodes(d.name)
                self._handles[d.name] = self._add(d)
                self._kinds[d.name] = _kind(d)
            names.add(d.name)
        for gone in self._groups.get(group, set()) - names:
            self.remove(gone)
        self._groups[group] = names

    def set_layer_visible(self, layer: str, visible: bool) -> None:
        self._layer_visible[layer] = bool(visible)
        self._layer(layer).visible = bool(visible)

    def layer_visible(self, layer: str) -> bool:
        return self._layer_visible.get(layer, True)

    def remove(self, name: str) -> None:
        self._remove_nodes(name)
        self._handles.pop(name, None)
        self._kinds.pop(name, None)
        for g in self._groups.values():
            g.discard(name)

    def clear(self) -> None:
        for name in list(self._handles):
            self.remove(name)
        self._groups.clear()

    def groups(self) -> list[str]:
        """The groups drawn so far."""
        return list(self._groups)

    @property
    def names(self) -> set[str]:
        return set(self._handles)

    def node_names(self, name: str) -> list[str]:
        """The scene-node names a drawable was rendered into."""
        return [h.name for h in self._handles.get(name, [])]

    # -- internals ----------------------------------------------------------------------
    def _layer(self, layer: str) -> Any:
        h = self._layers.get(layer)
        if h is None:
            h = self.scene.add_frame(
                f"/{layer}", show_axes=False, visible=self._layer_visible.get(layer, True)
            )
            self._layers[layer] = h
        return h

    def _remove_nodes(self, name: str) -> None:
        for h in reversed(self._handles.get(name, [])):
            try:
                h.remove()
            except Exception:  # already gone with its parent
                pass

    def _update(self, d: Drawable) -> bool:
        """Update the nodes of an already drawn drawable of the same kind in place; False
        when they have to be made anew."""
        hs = self._handles.get(d.name)
        if not hs or self._kinds.get(d.name) != _kind(d):
            return False
        if isinstance(d, Lines):
            self._set_lines(hs[0], d.strips, d.colors, d.width, d.z)
        elif isinstance(d, Points):
            xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
            if xy.shape[0]:
                h = hs[0]
                h.points = to_3d(xy, d.z).astype(np.float32)
                h.colors = self._colors(d.colors, xy.shape[0], linear=False)
                h.point_size = float(d.size)
            hs[0].visible = xy.shape[0] > 0
        elif isinstance(d, Boxes | Ellipses):
            n, pose = self._pose(d)
            h = hs[0]
            if n:
                pos, wxyz, scl = pose()
                h.batched_positions = pos.astype(np.float32)
                h.batched_wxyzs = wxyz.astype(np.float32)
                h.batched_scales = scl.astype(np.float32)
                h.batched_colors = self._colors(d.colors, n)
            h.visible = n > 0
        elif isinstance(d, Polygons):
            v, f = triangulate(d.geometry)
            h = hs[0]
            if f.shape[0]:
                h.vertices = to_3d(v, d.z).astype(np.float32)
                h.faces = f.astype(np.uint32)
            h.visible = f.shape[0] > 0
            if d.outline is not None:
                strips = outline_strips(d.geometry)
                self._set_lines(hs[1], strips, d.outline, OUTLINE_WIDTH, d.z + 0.001)
        elif isinstance(d, Labels):
            self._set_labels(f"/{d.name}", hs, d)
        return True

    def _set_labels(self, path: str, hs: list[Any], d: Labels) -> None:
        """Labels updated in place; as their count changes, new ones are added at the end
        and the ones past it hidden (kept for later frames: a label removed and made again
        showed half-drawn frames)."""
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        n = min(xy.shape[0], len(d.texts), self.max_labels)
        for i in range(n):
            pos = (float(xy[i, 0]), float(xy[i, 1]), float(d.z))
            if i + 1 < len(hs):
                hs[i + 1].text = str(d.texts[i])
                hs[i + 1].position = pos
                hs[i + 1].visible = True
            else:
                hs.append(self._label(f"{path}/{i}", str(d.texts[i]), pos))
        for h in hs[n + 1 :]:
            h.visible = False

    def _set_lines(self, h: Any, strips, colors, width: float, z: float) -> None:
        seg, col = segments(strips, colors, z)
        if seg.shape[0]:
            h.points = seg
            h.colors = col
        h.visible = seg.shape[0] > 0

    def _add(self, d: Drawable) -> list[Any]:
        path = f"/{d.name}"
        if isinstance(d, Polygons):
            return self._polygons(path, d)
        if isinstance(d, Lines):
            return [self._lines(path, d.strips, d.colors, d.width, d.z)]
        if isinstance(d, Points):
            return [self._points(path, d)]
        if isinstance(d, Boxes):
            return [self._boxes(path, d)]
        if isinstance(d, Ellipses):
            return [self._ellipses(path, d)]
        if isinstance(d, Labels):
            return self._labels(path, d)
        raise TypeError(f"not a drawable: {d!r}")

    def _polygons(self, path: str, d: Polygons) -> list[Any]:
        v, f = triangulate(d.geometry)
        empty = f.shape[0] == 0
        if empty:  # a placeholder keeps the node (and its name) in the tree
            v, f = np.zeros((3, 2)), np.array([[0, 1, 2]], dtype=np.uint32)
        mesh = self.scene.add_mesh_simple(
            path,
            to_3d(v, d.z).astype(np.float32),
            f.astype(np.uint32),
            color=_rgb_tuple(d.color),
            opacity=None if d.opacity >= 1 else float(d.opacity),
            side="double",
            flat_shading=True,
            cast_shadow=False,
            receive_shadow=False,
            visible=not empty,
        )
        out = [mesh]
        if d.outline is not None:
            out.append(
                self._lines(
                    f"{path}/outline",
                    outline_strips(d.geometry),
                    d.outline,
                    OUTLINE_WIDTH,
                    d.z + 0.001,
                )
            )
        return out

    def _lines(self, path: str, strips, colors, width: float, z: float) -> Any:
        seg, col = segments(strips, colors, z)
        empty = seg.shape[0] == 0
        if empty:
            seg, col = np.zeros((1, 2, 3), np.float32), np.zeros((1, 2, 3), np.uint8)
        return self.scene.add_line_segments(
            path, seg, col, thickness=float(width), thickness_units="screen", visible=not empty
        )

    @staticmethod
    def _colors(colors, n: int, linear: bool = True) -> np.ndarray:
        c = color_array(colors, n)
        return _u8(srgb_to_linear(c) if linear else c)

    def _points(self, path: str, d: Points) -> Any:
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        empty = xy.shape[0] == 0
        pts = to_3d(xy, d.z).astype(np.float32) if not empty else np.zeros((1, 3), np.float32)
        col = self._colors(d.colors, pts.shape[0], linear=False)
        return self.scene.add_point_cloud(
            path,
            pts,
            col,
            point_size=float(d.size),
            point_shape="circle",
            precision="float32",
            point_shading="flat",
            visible=not empty,
        )

    def _instances(self, path, mesh, n, pose, colors, opacity) -> Any:
        """One batched-mesh node of n instances of a unit mesh; pose() -> (positions,
        wxyz, scales) is only called when there are instances (an empty drawable keeps
        its node, hidden)."""
        v, f = mesh
        empty = n == 0
        if empty:
            pos, wxyz, scl = np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), np.ones((1, 3))
            col = np.zeros((1, 3), np.uint8)
        else:
            pos, wxyz, scl = pose()
            col = self._colors(colors, n)
        return self.scene.add_batched_meshes_simple(
            path,
            v,
            f,
            batched_wxyzs=wxyz.astype(np.float32),
            batched_positions=pos.astype(np.float32),
            batched_scales=scl.astype(np.float32),
            batched_colors=col,
            opacity=opacity,
            side="double",
            flat_shading=True,
            cast_shadow=False,
            receive_shadow=False,
            lod="off",
            visible=not empty,
        )

    @staticmethod
    def _pose(d: Boxes | Ellipses):
        """(n, pose) of a batched drawable; pose() -> (positions, wxyz, scales)."""
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        n = xy.shape[0]
        if isinstance(d, Boxes):

            def pose():
                scl = np.column_stack(
                    [
                        np.asarray(d.length, float).reshape(-1),
                        np.asarray(d.width, float).reshape(-1),
                        np.full(n, d.height),
                    ]
                )
                return to_3d(xy, d.z + d.height / 2), yaw_wxyz(d.heading), scl

            return n, pose

        def disc_pose():
            half = np.asarray(d.half_axes, float).reshape(-1, 2)
            scl = np.column_stack([np.maximum(half, 1e-3), np.ones(n)])
            return to_3d(xy, d.z), yaw_wxyz(d.angle), scl

        return n, disc_pose

    def _boxes(self, path: str, d: Boxes) -> Any:
        n, pose = self._pose(d)
        opacity = None if d.opacity >= 1 else float(d.opacity)
        return self._instances(path, unit_box(), n, pose, d.colors, opacity)

    def _ellipses(self, path: str, d: Ellipses) -> Any:
        n, pose = self._pose(d)
        return self._instances(path, unit_disc(), n, pose, d.colors, float(d.opacity))

    def _labels(self, path: str, d: Labels) -> list[Any]:
        xy = np.asarray(d.xy, dtype=float).reshape(-1, 2)
        n = min(xy.shape[0], len(d.texts), self.max_labels)
        group = self.scene.add_frame(path, show_axes=False)
        out = [group]
        for i in range(n):
            pos = (float(xy[i, 0]), float(xy[i, 1]), float(d.z))
            out.append(self._label(f"{path}/{i}", str(d.texts[i]), pos))
        return out

    def _label(self, path: str, text: str, pos: tuple[float, float, float]) -> Any:
        # in map metres and centred on its position: the layout that keeps labels apart
        # (layers/labels.py) then holds at every zoom
        return self.scene.add_label(
            path,
            text,
            position=pos,
            font_size_mode="scene",
            font_scene_height=LABEL_HEIGHT,
            anchor="center-center",
        )


def _kind(d: Drawable) -> tuple:
    """What a drawable's nodes were made for: its type and what cannot be updated in
    place (a colour or opacity fixed at creation, the outline's presence)."""
    if isinstance(d, Polygons):
        return (Polygons, tuple(d.color), d.opacity, d.outline is not None, d.outline)
    if isinstance(d, Boxes | Ellipses):
        return (type(d), d.opacity, getattr(d, "height", None))
    if isinstance(d, Lines):
        return (Lines, d.width)
    return (type(d),)


# Exposed for the rerun sink and tests: outlines of ellipses as polylines.
__all__ = ["ViserSink", "frame_camera", "camera_pose", "segments", "ellipse_rings"]
