"""Rerun recordings of runs: every run replayable offline and shareable.

    check_recording_path(path)          # before the run: a clear UserError if unwritable
    write_recording(run, path) -> Path  # atomic: temporary file in the folder, then rename
    recording_bytes(run) -> bytes       # the same recording in memory (save buttons)

A recording holds what the inspector shows, from the same layer functions, under the same
names: the road and reference path (static), every per-step layer on the timelines `step`
and `sim_time`, scalar plots under "plots/...", an event log under "events", metadata
under "meta" and a default blueprint (top-down 3D view, time series, event log).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import uuid
from importlib import metadata as _md
from pathlib import Path
from typing import Any

import rerun as rr
import rerun.blueprint as rrb

from occluscope.app.common import UserError, atomic_target, check_writable
from occluscope.core.events import EventKind
from occluscope.core.simulation import Run
from occluscope.layers import all_frame_drawables, rerun_sink, static_drawables
from occluscope.layers.plots import step_scalars

APP_ID = "occluscope"
PLOT_GROUPS = ("motion", "counts", "metrics", "timings", "area")
EVENT_LEVELS = {
    EventKind.COLLISION: "ERROR",
    EventKind.FALLBACK: "WARN",
    EventKind.DETECTED: "INFO",
    EventKind.GOAL_REACHED: "INFO",
    EventKind.TIME_LIMIT: "INFO",
}


def version() -> str:
    try:
        return _md.version("occluscope")
    except _md.PackageNotFoundError:
        return "unknown"


def check_recording_path(path: str | os.PathLike) -> Path:
    """Fail before any work if a recording cannot be written to `path`."""
    p = Path(path)
    if p.suffix.lower() != ".rrd":
        raise UserError(f"recording {p}: the file name must end in .rrd")
    return check_writable(p, "recording")


def run_metadata(run: Run) -> dict[str, Any]:
    th = run.config.thresholds
    enabled = th.enabled() if hasattr(th, "enabled") else {}
    return {
        "scenario": run.world.scenario_id,
        "source": str(run.world.source),
        "thresholds": {k: float(v) for k, v in dict(enabled).items()},
        "occlusion": bool(run.config.occlusion),
        "dt": float(run.world.dt),
        "cycle": run.cycle,
        "steps": len(run.frames),
        "outcome": run.outcome,
        "occluscope_version": version(),
        "rerun_version": rr.__version__,
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


def _metadata_markdown(meta: dict[str, Any]) -> str:
    th = meta["thresholds"]
    limits = ", ".join(f"{k} = {v:g}" for k, v in th.items()) if th else "none"
    return "\n".join(
        [
            f"# {meta['scenario']}",
            "",
            f"- outcome: **{meta['outcome']}** after {meta['steps']} steps (dt {meta['dt']:g} s)",
            f"- thresholds: {limits}",
            f"- occlusion module: {'on' if meta['occlusion'] else 'off'}",
            f"- source: `{meta['source']}`",
            f"- occluscope {meta['occluscope_version']}, rerun {meta['rerun_version']}",
            f"- recorded {meta['date']}",
        ]
    )


def blueprint(run: Run) -> rrb.Blueprint:
    """Top-down 3D view of the world, time-series plots beside it, the event log below."""
    xmin, ymin, xmax, ymax = run.world.road.bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    h = max(xmax - xmin, ymax - ymin, 10.0) * 1.1
    world = rrb.Spatial3DView(
        name="world",
        origin="/",
        contents=["+ /**", "- /plots/**", "- /events", "- /meta"],
        eye_controls=rrb.EyeControls3D(
            kind=rrb.Eye3DKind.Orbital,
            position=(cx, cy, h),
            look_target=(cx, cy, 0.0),
            eye_up=(0.0, 1.0, 0.0),
        ),
        line_grid=rrb.LineGrid3D(visible=False),
    )
    plots = [rrb.TimeSeriesView(name=g, origin=f"/plots/{g}") for g in PLOT_GROUPS]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                world, rrb.TextLogView(name="events", origin="/events"), row_shares=[4, 1]
            ),
            rrb.Vertical(*plots),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="expanded"),
        collapse_panels=False,
    )


def log_run(rec: rr.RecordingStream, run: Run) -> None:
    """Everything about a run into a recording stream."""
    meta = run_metadata(run)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "meta", rr.TextDocument(_metadata_markdown(meta), media_type="text/markdown"), static=True
    )
    rec.log(
        "meta",
        rr.AnyValues(**{k: (v if not isinstance(v, dict) else str(v)) for k, v in meta.items()}),
        static=True,
    )
    rerun_sink.log_drawables(rec, static_drawables(run), static=True)
    drawn = rerun_sink.ColumnLog(("step", "sim_time"))
    scalars: dict[str, tuple[list[int], list[float], list[float]]] = {}
    for f in run.frames:
        rec.set_time("step", sequence=int(f.step))
        rec.set_time("sim_time", duration=float(f.time))
        drawn.add(f.step, f.time, all_frame_drawables(f, run.config))
        for key, value in step_scalars(f).items():
            if value is None or not math.isfinite(value):
                continue  # inf / NaN (metrics that do not apply) are skipped
            col = scalars.setdefault(key, ([], [], []))
            col[0].append(int(f.step))
            col[1].append(float(f.time))
            col[2].append(float(value))
        for e in f.events:
            rec.log("events", rr.TextLog(e.text, level=EVENT_LEVELS[e.kind]))
    # Drawables and scalars go in as columns: one call per entity for the whole run
    # instead of one per entity and step.
    drawn.send(rec)
    # Scalars: one column per series (one call each instead of one per step).
    for key, (steps, times, values) in scalars.items():
        path = f"plots/{key}"
        rec.log(path, rr.SeriesLines(names=key.split("/", 1)[-1]), static=True)
        rec.send_columns(
            path,
            indexes=[
                rr.TimeColumn("step", sequence=steps),
                rr.TimeColumn("sim_time", duration=times),
            ],
            columns=rr.Scalars.columns(scalars=values),
        )


def _stream(run: Run) -> rr.RecordingStream:
    return rr.RecordingStream(APP_ID, recording_id=str(uuid.uuid4()))


def write_recording(run: Run, path: str | os.PathLike) -> Path:
    """Write `run` as a .rrd file; the target path never holds a partial file."""
    path = check_recording_path(path)
    with atomic_target(path, "recording") as tmp:
        rec = _stream(run)
        try:
            rec.send_recording_name(f"{run.world.scenario_id} ({run.outcome})")
            rec.save(str(tmp), default_blueprint=blueprint(run))
            log_run(rec, run)
            rec.flush()
        finally:
            rec.disconnect()  # closes the file sink (footer written)
    return path


def recording_bytes(run: Run) -> bytes:
    """The recording as .rrd bytes (for a download button)."""
    rec = _stream(run)
    stream = rec.binary_stream()
    rec.send_recording_name(f"{run.world.scenario_id} ({run.outcome})")
    rec.send_blueprint(blueprint(run), make_active=True, make_default=True)
    log_run(rec, run)
    data = stream.read(flush=True) or b""
    rec.disconnect()
    return data
