"""Data for plots (no drawing): the velocity profile over arc length, event markers and
per-step scalars. The inspector's charts and the recordings' time series read these."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from occluscope.core.events import EventKind

if TYPE_CHECKING:
    from occluscope.core.simulation import Frame, Run

EVENT_KINDS = tuple(str(k) for k in EventKind)


@dataclass(frozen=True)
class EventMarker:
    """One event of a run: kind (one of EVENT_KINDS), step, time (s), ego arc length s (m)
    and speed v (m/s) at that step, and the event's text."""

    kind: str
    step: int
    time: float
    s: float
    v: float
    text: str


@dataclass(frozen=True)
class VelocityProfile:
    """Per step: arc length s (m) along the reference path, time (s), speed v (m/s),
    acceleration a (m/s^2)."""

    s: np.ndarray
    time: np.ndarray
    v: np.ndarray
    a: np.ndarray


def velocity_profile(run: Run) -> VelocityProfile:
    fr = run.frames
    return VelocityProfile(
        s=np.array([f.ego_s for f in fr], dtype=float),
        time=np.array([f.time for f in fr], dtype=float),
        v=np.array([f.ego.v for f in fr], dtype=float),
        a=np.array([f.ego.a for f in fr], dtype=float),
    )


def event_markers(run: Run, kinds: tuple[str, ...] | None = None) -> list[EventMarker]:
    """Every event of the run in step order (optionally only the given kinds): where a
    hidden road user becomes detected, where the planner falls back, where a collision
    happens, where the goal is reached."""
    out = []
    for f in run.frames:
        for e in f.events:
            k = str(e.kind)
            if kinds is None or k in kinds:
                out.append(
                    EventMarker(k, f.step, float(f.time), float(f.ego_s), float(f.ego.v), e.text)
                )
    return out


def step_scalars(frame: Frame) -> dict[str, float]:
    """Scalars of one step, keyed by plot path ("<group>/<series>"). Values may be inf or
    NaN (e.g. a metric that does not apply); consumers decide whether to skip them."""
    vis = frame.visibility
    masks_ok = frame.feasible & frame.collision_free & frame.valid
    d: dict[str, float] = {
        "motion/velocity": float(frame.ego.v),
        "motion/acceleration": float(frame.ego.a),
        "counts/candidates": float(frame.candidates.n),
        "counts/feasible": float(np.count_nonzero(frame.feasible)),
        "counts/valid": float(np.count_nonzero(masks_ok)),
        "counts/spawn_points": float(frame.spawn.n),
        "counts/phantoms": float(len(set(frame.predictions.agent.tolist()))),
        "counts/hidden_obstacles": float(len(frame.hidden)),
        "area/visible": float(vis.visible.area),
        "area/occluded_obstacles": float(vis.occluded_obstacles.area),
        "area/occluded_boundary": float(vis.occluded_boundary.area),
    }
    for k, v in frame.chosen_metrics().items():
        d[f"metrics/{k}"] = float(v)
    for k, v in frame.timings.items():
        d[f"timings/{k}"] = float(v)
    return d


def finite_items(d: dict[str, float]) -> dict[str, float]:
    return {k: v for k, v in d.items() if v is not None and math.isfinite(v)}
