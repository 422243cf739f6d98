"""Data for the Run tab's charts, from one `View`: pure numpy, no viser.

`velocity_chart(view)` gives the uPlot data (x first, one array per series of
`VELOCITY_SERIES`) and the scales that fit it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occluscope.core.events import EventKind

from .snapshot import View

RUN_COLORS = {"current": "#0065BD", "previous": "#E37222", "baseline": "#7F7F7F"}
RUN_DASH = {"current": None, "previous": [6, 4], "baseline": [2, 3]}
EVENT_COLORS = {
    EventKind.DETECTED: "#2E9E3E",
    EventKind.FALLBACK: "#F1B514",
    EventKind.COLLISION: "#FF00FF",
    EventKind.GOAL_REACHED: "#A2AD00",
    EventKind.TIME_LIMIT: "#7F7F7F",
}
RUNS = ("current", "previous", "baseline")
MARKED = (EventKind.DETECTED, EventKind.COLLISION)  # events marked on the charts
# Hovering shows no values (uPlot prints the series' NaN gaps as "NaN") and no cursor
# dots (they stray onto the gaps); the legend names each series.
CHART_LEGEND = {"live": False}
CHART_CURSOR = {"points": {"show": False}}


def _line(run: str) -> dict:
    out = {"label": run, "stroke": RUN_COLORS[run], "width": 2, "points": {"show": False}}
    if RUN_DASH[run]:
        out["dash"] = RUN_DASH[run]
    return out


def _marker(label: str, fill: str, ring: str, size: int = 9) -> dict:
    """A series shown only as dots: filled in the event's colour, ringed in the run's."""
    return {
        "label": label,
        "stroke": ring,
        "width": 0,
        "points": {"show": True, "size": size, "fill": fill, "stroke": ring, "width": 2},
    }


def _markers() -> tuple[dict, ...]:
    return tuple(
        _marker(f"{k.replace('_', ' ')} ({run})", EVENT_COLORS[k], RUN_COLORS[run])
        for k in MARKED
        for run in RUNS
    )


VELOCITY_SERIES: tuple[dict, ...] = (
    *(_line(r) for r in RUNS),
    *_markers(),
    _marker("now", "#000000", "#000000"),
)


@dataclass(frozen=True)
class Chart:
    """uPlot data (x first) and scales."""

    data: tuple[np.ndarray, ...]
    scales: dict

    @property
    def signature(self) -> tuple:
        return tuple(d.tobytes() for d in self.data)


def run_frames(v: View) -> dict[str, tuple]:
    """The frames of each run the charts compare: the current one (streaming in, or the
    one shown), the previous setting's and the baseline's."""
    live = v.live
    if live is not None and live.key == v.want and live.frames:
        cur = live.frames
    else:
        cur = v.shown.frames if v.shown is not None else ()
    return {
        "current": tuple(cur),
        "previous": tuple(v.previous.frames) if v.previous is not None else (),
        "baseline": tuple(v.baseline.frames) if v.baseline is not None else (),
    }


def _grid(xs: list[np.ndarray]) -> np.ndarray:
    xs = [x for x in xs if len(x)]
    x = np.unique(np.round(np.concatenate(xs), 2)) if xs else np.zeros(0)
    return x if x.size >= 2 else np.array([0.0, 1.0])


def _on_grid(x: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """ys(xs) interpolated on the grid x inside xs' range, NaN outside."""
    y = np.full(x.shape, np.nan)
    if len(xs):
        order = np.argsort(xs, kind="stable")
        xs, ys = np.asarray(xs, float)[order], np.asarray(ys, float)[order]
        inside = (x >= xs[0] - 1e-9) & (x <= xs[-1] + 1e-9)
        y[inside] = np.interp(x[inside], xs, ys)
    return y


def _dots(x: np.ndarray, pts: list[tuple[float, float]]) -> np.ndarray:
    y = np.full(x.shape, np.nan)
    for px, py in pts:
        y[int(np.argmin(np.abs(x - px)))] = py
    return y


def _y_range(data: tuple[np.ndarray, ...], floor: float = 1.0) -> tuple[float, float]:
    ys = np.concatenate(data[1:])
    ys = ys[np.isfinite(ys)]
    top = float(ys.max()) if ys.size else floor
    return (0.0, max(floor, top * 1.1))


def velocity_chart(v: View) -> Chart:
    """Velocity over arc length, current vs previous vs baseline, with dots where each
    run detects the hidden road user or collides, and now."""
    frames = run_frames(v)
    sv = {r: _sv_of_frames(fr) for r, fr in frames.items()}
    events = {
        (k, r): [(f.ego_s, f.ego.v) for f in fr for e in f.events if e.kind == k]
        for k in MARKED
        for r, fr in frames.items()
    }
    now = [(v.frame.ego_s, v.frame.ego.v)] if v.frame is not None else []
    pts = [p for ps in events.values() for p in ps] + now
    x = _grid([s for s, _ in sv.values()] + [np.array([p[0] for p in pts])])
    data = [x]
    data += [_on_grid(x, *sv[r]) for r in RUNS]
    data += [_dots(x, events[(k, r)]) for k in MARKED for r in RUNS]
    data.append(_dots(x, now))
    data_t = tuple(np.asarray(d, dtype=np.float64) for d in data)
    lo, hi = _y_range(data_t)
    scales = {
        "x": {"time": False, "auto": False, "range": (float(x[0]), float(x[-1]))},
        "y": {"auto": False, "range": (lo, float(math.ceil(hi)))},
    }
    return Chart(data_t, scales)


METRIC_SERIES: tuple[dict, ...] = (
    *(_line(r) for r in RUNS),
    {
        "label": "limit",
        "stroke": "#C0392B",
        "width": 1.5,
        "dash": [8, 4],
        "points": {"show": False},
    },
    _marker("now", "#000000", "#000000"),
)


def metric_chart(v: View, name: str) -> Chart:
    """The chosen trajectory's metric `name` per step, current vs previous vs baseline,
    against the page's limit on it (if enabled). Steps where the metric is infinite (no
    conflict) or undefined are gaps; the baseline has no metrics (occlusion module off)."""
    frames = run_frames(v)
    per_run = {}
    for r, fr in frames.items():
        steps = np.array([f.step for f in fr], dtype=float)
        vals = np.array([f.chosen_metrics().get(name, np.nan) for f in fr], dtype=float)
        per_run[r] = (steps, vals)
    n = max([len(fr) for fr in frames.values()] + [v.n_frames, 2])
    x = np.arange(n, dtype=float)
    data = [x]
    for r in RUNS:
        y = np.full(n, np.nan)
        steps, vals = per_run[r]
        if len(steps):
            idx = steps.astype(int)
            ok = idx < n
            y[idx[ok]] = vals[ok]
        y[~np.isfinite(y)] = np.nan
        data.append(y)
    limit = v.limits.get(name) if v.occlusion else None
    data.append(np.full(n, limit if limit is not None else np.nan))
    cur_step = v.frame.step if v.frame is not None else None
    data.append(
        _dots(x, [(cur_step, data[1][cur_step])] if cur_step is not None and cur_step < n else [])
    )
    data_t = tuple(np.asarray(d, dtype=np.float64) for d in data)
    lo, hi = _y_range(data_t, floor=1e-3)
    scales = {
        "x": {"time": False, "auto": False, "range": (0.0, float(n - 1))},
        "y": {"auto": False, "range": (lo, hi)},
    }
    return Chart(data_t, scales)


def run_events(v: View) -> tuple[tuple[int, str, str], ...]:
    """(step, kind, text) of every event of the current run, in step order."""
    return tuple((f.step, str(e.kind), e.text) for f in run_frames(v)["current"] for e in f.events)


def _sv_of_frames(frames) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.array([f.ego_s for f in frames], dtype=float),
        np.array([f.ego.v for f in frames], dtype=float),
    )
