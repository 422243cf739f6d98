"""The 3D scene of a page: draws one `View` through the layers' viser sink, and frames
the camera (top-down on the start of the ego's route, or following the ego)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from occluscope.layers import frame_drawables, static_drawables
from occluscope.layers.drawables import INVALID_OCCLUSION, PICKED, Lines, Points
from occluscope.layers.viser_sink import ViserSink, camera_pose, frame_camera

from .snapshot import View

TILT_TOLERANCE = 2.0  # degrees a top-down camera may lean before it is put back
AHEAD, MARGIN = 60.0, 10.0  # m framed ahead of the ego, and around it
HIDDEN_NODES = ("obstacles/hidden", "obstacles/hidden_labels")  # "hidden ground truth"
SELECTED_NODE = "trajectories/selected"
CONFLICT_NODE = "trajectories/conflict"  # where the picked candidate fails a limit


def route_bounds(
    world, reference, margin: float = MARGIN, ahead: float = AHEAD
) -> tuple[float, float, float, float]:
    """Bounds (xmin, ymin, xmax, ymax) of the ego's start and the next `ahead` m of its
    route (up to the goal when that is nearer), plus a margin: a scenario opens on the
    ego and the road ahead of it, not on the whole map."""
    p = world.problem
    start = np.array([p.x, p.y])
    pts = [start[None, :]]
    if reference is not None:
        xy = np.asarray(reference.xy)
        s_ref = np.asarray(reference.s)
        i0 = int(np.argmin(np.linalg.norm(xy - start, axis=1)))
        s_end = s_ref[i0] + ahead
        goal_box = None
        g = p.goal
        if g.area is not None and not g.area.is_empty:
            c = g.area.centroid
            ig = int(np.argmin(np.linalg.norm(xy - np.array([c.x, c.y]), axis=1)))
            if 0 < s_ref[ig] - s_ref[i0] <= ahead:  # the goal lies within the window
                s_end = s_ref[ig]
                b = g.area.bounds
                goal_box = np.array([b[:2], b[2:]])
        i1 = int(np.searchsorted(s_ref, s_end))
        pts.append(xy[i0 : min(i1, len(xy) - 1) + 1])
        if goal_box is not None:
            pts.append(goal_box)
    else:  # no route yet: the start and the road ahead of it
        pts.append((start + ahead * np.array([np.cos(p.heading), np.sin(p.heading)]))[None, :])
    pts = np.vstack(pts)
    mn, mx = pts.min(0) - margin, pts.max(0) + margin
    return (float(mn[0]), float(mn[1]), float(mx[0]), float(mx[1]))


def _quiet(fn: Callable[[], Any]) -> None:
    try:
        fn()
    except Exception:  # noqa: BLE001 - a camera hint must never break a page
        pass


class Scene:
    """One page's scene. `scene` is a viser SceneApi; `cameras()` lists the camera
    targets to frame (a ViserServer for its initial camera, or client handles);
    `clients()` the client handles whose live cameras may be moved."""

    def __init__(
        self,
        scene: Any,
        cameras: Callable[[], Iterable[Any]],
        clients: Callable[[], Iterable[Any]],
    ) -> None:
        self.sink = ViserSink(scene)
        self.cameras = cameras
        self.clients = clients
        self.static_for: tuple[str, bool] | None = None
        self.bounds: tuple[float, float, float, float] | None = None
        # Where the page last pointed the camera, until the browser reports it there: the
        # camera messages before that still show the browser's own default camera, which
        # must not be "corrected" back over the framing.
        self.pending_look: np.ndarray | None = None

    def draw(self, v: View) -> None:
        """The road once per scenario (again when the reference path arrives), then the
        frame's layers, one batched scene call per drawable. Nothing of another scenario
        stays: a scenario that failed to load, or has no frame yet, clears what it has
        not drawn."""
        frame = v.frame
        if v.scenario_error or v.world is None:
            self.clear()
            return
        if v.world is not None:
            sig = (v.scenario, v.reference is not None)
            if self.static_for != sig:
                self.sink.draw(static_drawables(v.world, v.reference), group="static")
                self.static_for = sig
                self.bounds = route_bounds(v.world, v.reference)
                self.frame_cameras()
        if frame is not None and v.setting.follow:
            self.follow(frame.ego.x, frame.ego.y)
        if frame is None:
            for group in list(self.sink.groups()):
                if group != "static":
                    self.sink.draw([], group=group)
            return
        if frame is not None:
            for layer, ds in frame_drawables(frame, v.source_cfg).items():
                if not v.setting.show_hidden:
                    ds = [d for d in ds if d.name not in HIDDEN_NODES]
                self.sink.draw(ds, group=layer)
            self._draw_selected(v)

    def _draw_selected(self, v: View) -> None:
        """The candidate picked in the Inspect tab and, for each limit it fails, where it
        and the phantom behind the failure are at the failing step."""
        frame, idx = v.frame, v.picked
        strips: tuple = ()
        if idx is not None:
            strips = (np.column_stack([frame.candidates.x[idx], frame.candidates.y[idx]]),)
        pts = []
        for e in v.explanations:
            k = min(e.step, frame.candidates.steps - 1)
            pts.append((frame.candidates.x[idx, k], frame.candidates.y[idx, k]))
            pts.append((frame.predictions.x[e.prediction, k], frame.predictions.y[e.prediction, k]))
        xy = np.array(pts, dtype=float).reshape(-1, 2)
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        self.sink.draw(
            [
                Lines(SELECTED_NODE, strips, PICKED, width=5.0, z=0.9),
                Points(CONFLICT_NODE, xy, INVALID_OCCLUSION, size=1.2, z=0.95),
            ],
            group="selected",
        )

    def pick_at(self, v: View, x: float, y: float, radius: float) -> int | None:
        """The candidate whose path passes nearest to (x, y), within `radius` m."""
        frame = v.frame
        if frame is None or frame.candidates.n == 0:
            return None
        cx, cy = np.asarray(frame.candidates.x), np.asarray(frame.candidates.y)
        with np.errstate(invalid="ignore"):
            d = np.hypot(cx - x, cy - y)
        d = np.where(np.isfinite(d), d, np.inf).min(axis=1)
        i = int(np.argmin(d))
        return i if d[i] <= radius else None

    def clear(self) -> None:
        """An empty scene (the layers' frames stay, with their visibility)."""
        if self.sink.names:
            self.sink.clear()
        self.static_for = None

    def set_layer_visible(self, layer: str, visible: bool) -> None:
        self.sink.set_layer_visible(layer, visible)

    def frame_cameras(self) -> None:
        if self.bounds is not None:
            self._frame(self.bounds)

    def _frame(self, bounds: tuple[float, float, float, float]) -> None:
        self.pending_look = np.array(camera_pose(bounds)["look_at"])
        for target in self.cameras():
            _quiet(lambda t=target: frame_camera(t, bounds))

    def keep_top_down(self, camera: Any) -> None:
        """Put a camera the mouse tipped into 3D back straight above what it looks at,
        keeping its distance (zoom); called on every camera update while the page keeps
        the view top-down."""
        pos = np.asarray(camera.position, float)
        look = np.asarray(camera.look_at, float)
        if self.pending_look is not None:
            if np.linalg.norm(look[:2] - self.pending_look[:2]) > 0.5:
                return
            self.pending_look = None
        off = pos - look
        dist = float(np.linalg.norm(off))
        if dist < 1e-6 or off[2] <= 0:
            tilt = 180.0
        else:
            tilt = float(np.degrees(np.arccos(min(1.0, off[2] / dist))))
        if tilt <= TILT_TOLERANCE:
            return
        _quiet(lambda: self._set_top_down(camera, look, dist))

    @staticmethod
    def _set_top_down(camera: Any, look: np.ndarray, dist: float) -> None:
        camera.up_direction = (0.0, 1.0, 0.0)
        camera.position = (float(look[0]), float(look[1]) - 0.01, float(look[2]) + dist)
        camera.look_at = (float(look[0]), float(look[1]), float(look[2]))

    def fit_to_ego(self, v: View) -> None:
        """Frame the ego and the 60 m ahead of it, top-down."""
        frame = v.frame
        if frame is None:
            return
        ego = frame.ego
        a = np.array([ego.x, ego.y])
        b = a + AHEAD * np.array([np.cos(ego.heading), np.sin(ego.heading)])
        lo, hi = np.minimum(a, b) - MARGIN, np.maximum(a, b) + MARGIN
        self._frame((float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))

    def follow(self, x: float, y: float) -> None:
        """Centre every client's camera on (x, y), keeping its height (zoom) and angle."""
        for client in self.clients():

            def move(c=client) -> None:
                cam = c.camera
                # viser moves look_at with the position: one shift pans the whole view
                shift = np.array([x - cam.look_at[0], y - cam.look_at[1], 0.0])
                with c.atomic():
                    cam.position = np.asarray(cam.position) + shift

            _quiet(move)
