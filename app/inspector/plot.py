"""Data for the Run tab's charts, from one `View`: pure numpy, no viser.

`velocity_chart(view)` gives the uPlot data (x first, one array per series of
`VELOCITY_SERIES`) and the scales that fit it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occluscope.core.events import EventKind
from occluscope.layers.plots import event_markers, velocity_profile

from .snapshot import View


def _marker(label: str, color: str) -> dict:
    return {
        "label": label,
        "stroke": color,
        "width": 0,
        "points": {"show": True, "size": 9, "fill": color, "stroke": color},
    }


VELOCITY_SERIES: tuple[dict, ...] = (
    {"label": "current", "stroke": "#0065BD", "width": 2, "points": {"show": False}},
    {
        "label": "previous",
        "stroke": "#E37222",
        "width": 2,
        "dash": [6, 4],
        "points": {"show": False},
    },
    {
        "label": "baseline",
        "stroke": "#7F7F7F",
        "width": 2,
        "dash": [2, 3],
        "points": {"show": False},
    },
    _marker("hidden user detected", "#2E9E3E"),
    _marker("collision", "#C0392B"),
    _marker("now", "#000000"),
)


@dataclass(frozen=True)
class Chart:
    """uPlot data (x first) and scales."""

    data: tuple[np.ndarray, ...]
    scales: dict

    @property
    def signature(self) -> tuple:
        return tuple(d.tobytes() for d in self.data)


def _sv_of_frames(frames) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.array([f.ego_s for f in frames], dtype=float),
        np.array([f.ego.v for f in frames], dtype=float),
    )


def velocity_chart(v: View) -> Chart:
    """Velocity over arc length: current, previous, baseline; markers where the hidden
    road user is detected, where the current run collides, and now."""
    live = v.live
    cur = v.shown
    if live is not None and live.key == v.want and live.frames:
        cur_sv = _sv_of_frames(live.frames)
        cur_ev = [(e, f) for f in live.frames for e in f.events]
    elif cur is not None:
        vp = velocity_profile(cur)
        cur_sv = (vp.s, vp.v)
        cur_ev = None
    else:
        cur_sv, cur_ev = None, None
    lines = [cur_sv]
    for run in (v.previous, v.baseline):
        if run is not None and run.frames:
            vp = velocity_profile(run)
            lines.append((vp.s, vp.v))
        else:
            lines.append(None)
    det, coll = [], []
    if cur_ev is not None:
        for e, f in cur_ev:
            if e.kind == EventKind.DETECTED:
                det.append((f.ego_s, f.ego.v))
            elif e.kind == EventKind.COLLISION:
                coll.append((f.ego_s, f.ego.v))
    elif cur is not None:
        for m in event_markers(cur, ("detected", "collision")):
            (det if m.kind == "detected" else coll).append((m.s, m.v))
    now = [(v.frame.ego_s, v.frame.ego.v)] if v.frame is not None else []
    xs = [sv[0] for sv in lines if sv is not None and len(sv[0])]
    xs += [np.array([p[0] for p in det + coll + now])]
    x = np.unique(np.round(np.concatenate(xs), 2)) if xs else np.zeros(0)
    if x.size < 2:
        x = np.array([0.0, 1.0])
    data = [x]
    for sv in lines:
        y = np.full(x.shape, np.nan)
        if sv is not None and len(sv[0]) >= 1:
            ss, vv = np.asarray(sv[0], float), np.asarray(sv[1], float)
            order = np.argsort(ss, kind="stable")
            ss, vv = ss[order], vv[order]
            inside = (x >= ss[0] - 1e-9) & (x <= ss[-1] + 1e-9)
            y[inside] = np.interp(x[inside], ss, vv)
        data.append(y)
    for pts in (det, coll, now):
        y = np.full(x.shape, np.nan)
        for ps, pv in pts:
            y[int(np.argmin(np.abs(x - ps)))] = pv
        data.append(y)
    data_t = tuple(np.asarray(d, dtype=np.float64) for d in data)
    # uPlot cannot auto-range data with NaN gaps: give it both ranges.
    ys = np.concatenate(data_t[1:])
    ymax = float(np.nanmax(ys)) if np.isfinite(ys).any() else 1.0
    scales = {
        "x": {"time": False, "auto": False, "range": (float(x[0]), float(x[-1]))},
        "y": {"auto": False, "range": (0.0, max(1.0, math.ceil(ymax * 1.1)))},
    }
    return Chart(data_t, scales)
