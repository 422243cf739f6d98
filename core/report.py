"""Plain-data summaries of runs (for JSON output and tables); no I/O here."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .simulation import Frame, Run
from .spawn import SpawnKind
from .types import AgentType


def _num(v: float | None) -> float | None | str:
    """JSON-safe number: inf as the string "inf", NaN as None."""
    if v is None:
        return None
    v = float(v)
    if math.isnan(v):
        return None
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return round(v, 6)


def metric_declarations() -> dict[str, dict[str, str]]:
    """How to read each metric's values and limits: {name: {"limit": "max" | "min",
    "unit": "s" | "m" | ""}}, from what each metric declares."""
    from .metrics import METRICS

    return {n: {"limit": m.limit_kind, "unit": m.unit} for n, m in METRICS.items()}


def timing_summary(run: Run) -> dict[str, dict[str, float]]:
    """Per stage: median and max in ms over the run's steps."""
    stages: dict[str, list[float]] = {}
    for f in run.frames:
        for k, v in f.timings.items():
            stages.setdefault(k, []).append(v)
    return {
        k: {"median": round(float(np.median(v)), 4), "max": round(float(np.max(v)), 4)}
        for k, v in stages.items()
    }


def phantoms(frame: Frame) -> list[dict[str, Any]]:
    """The phantoms predicted at a step, one per spawn point that has a prediction: kind
    ("pedestrian", "bicycle", "car"), source ("static", "turn", "moving": the blind
    spot's cause) and x, y of the spawn point (m)."""
    sp = frame.spawn
    return [
        {
            "kind": AgentType(int(sp.agent[i])).label,
            "source": SpawnKind(int(sp.kind[i])).source,
            "x": _num(sp.x[i]),
            "y": _num(sp.y[i]),
        }
        for i in sorted(set(frame.predictions.spawn.tolist()))
        if 0 <= i < sp.n
    ]


def per_step(run: Run) -> list[dict[str, Any]]:
    out = []
    for f in run.frames:
        vis = f.visibility
        out.append(
            {
                "step": f.step,
                "time": _num(f.time),
                "x": _num(f.ego.x),
                "y": _num(f.ego.y),
                "s": _num(f.ego_s),
                "v": _num(f.ego.v),
                "a": _num(f.ego.a),
                "n_candidates": int(f.candidates.n),
                "n_feasible": int(np.count_nonzero(f.feasible)),
                "n_valid": int(np.count_nonzero(f.feasible & f.collision_free & f.valid)),
                "n_spawn_points": int(f.spawn.n),
                "n_phantoms": int(len(set(f.predictions.agent.tolist()))),
                "intention": f.intention.label,
                "phantoms": phantoms(f),
                "visible_area": _num(vis.visible.area),
                "occluded_area": _num(vis.occluded_obstacles.area + vis.occluded_boundary.area),
                "fallback": bool(f.fallback),
                "fallback_kind": f.fallback_kind,
                "detected": list(f.detected),
                "chosen_metrics": {k: _num(v) for k, v in f.chosen_metrics().items()},
                "events": [e.text for e in f.events],
            }
        )
        if f.recall is not None:  # the occlusion memory's gain: occluded, yet known empty
            out[-1]["seen_empty_area"] = _num(f.recall.seen_empty(vis.occluded, vis.visible).area)
    return out


def summary(run: Run, scenario: str | None = None, *, steps: bool = True) -> dict[str, Any]:
    """The JSON document of `occluscope run`."""
    d: dict[str, Any] = {
        "scenario": scenario or run.world.scenario_id,
        "source": run.world.source,
        "thresholds": run.config.thresholds.enabled(),
        "metrics": metric_declarations(),
        "occlusion": bool(run.config.occlusion),
        "memory": bool(run.config.memory),
        "dt": run.world.dt,
        "cycle": run.cycle,
        "steps": len(run.frames),
        "outcome": run.outcome,
        "collision": run.collision,
        "collision_step": run.collision_step,
        "collision_with": run.collision_with,
        "collision_kind": run.collision_kind,
        "dropped_obstacles": list(run.dropped_obstacles),
        "notes": list(run.notes),
        "goal_reached": run.goal_reached,
        "min_velocity": _num(run.min_velocity),
        "time_to_goal": _num(run.time_to_goal),
        "fallback_steps": int(sum(f.fallback for f in run.frames)),
        "timing_ms": timing_summary(run),
    }
    if steps:
        d["per_step"] = per_step(run)
    return d


def brief(run: Run) -> dict[str, Any]:
    """The per-run object of a sweep."""
    return {
        "scenario": run.world.scenario_id,
        "thresholds": run.config.thresholds.enabled(),
        "occlusion": bool(run.config.occlusion),
        "memory": bool(run.config.memory),
        "outcome": run.outcome,
        "collision": run.collision,
        "collision_kind": run.collision_kind,
        "goal_reached": run.goal_reached,
        "min_velocity": _num(run.min_velocity),
        "time_to_goal": _num(run.time_to_goal),
        "steps": len(run.frames),
        "step_ms": _num(np.median([f.timings["step"] for f in run.frames])) if run.frames else None,
        "dropped_obstacles": list(run.dropped_obstacles),
    }
