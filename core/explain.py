"""Why a candidate fails a limit: which phantom prediction and which step of the horizon
make its metric break the limit.

    explain(frame, i, "risk", 0.01, ego)  # -> Explanation or None

The frame's metric table says which prediction produced the value (its worst case); the
step is found by evaluating that one trajectory against that one prediction again, which
is cheap (1 x 1 instead of N x P).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from .metrics import evaluate
from .metrics.registry import METRICS
from .types import AgentType, EgoParams, PhantomPredictions

# How each metric's step is found: the first step at which a per-step value crosses the
# limit, the step its time value points to, or the step of the closest encounter.
FIRST_OVER = {"cp": "cp", "risk": "risk"}
AT_TIME = ("ttc", "wttc", "ttce")
AT_CLOSEST = ("dce", "btn")


@dataclass(frozen=True)
class Explanation:
    """metric, its value and the limit; prediction: row of frame.predictions behind the
    value, agent: its phantom agent id, kind: its AgentType, spawn: index into
    frame.spawn (-1 if none); step: index into the planning horizon, time: s ahead of the
    frame's time; how: what the step is (e.g. "first step with risk above 0.01")."""

    metric: str
    value: float
    limit: float | None
    prediction: int
    agent: int
    kind: AgentType
    spawn: int
    step: int
    time: float
    how: str


ROW_FIELDS = tuple(f.name for f in fields(PhantomPredictions) if f.name != "t")


def one_prediction(pred: PhantomPredictions, p: int) -> PhantomPredictions:
    """The single prediction row p as a PhantomPredictions of one (every per-prediction
    field sliced; the time grid shared)."""
    return replace(pred, **{f: getattr(pred, f)[p : p + 1] for f in ROW_FIELDS})


def explain(
    frame: Any, index: int, metric: str, limit: float | None, ego: EgoParams | None = None
) -> Explanation | None:
    """The phantom and horizon step behind candidate `index`'s value of `metric` (None
    without metrics, an undefined value or no prediction behind it)."""
    table = frame.metrics
    if table is None or metric not in table.names or metric not in METRICS:
        return None
    j = table.index(metric)
    value = float(table.values[index, j])
    p = int(table.worst[index, j])
    if p < 0 or math.isnan(value) or p >= frame.predictions.n:
        return None
    ego = ego or EgoParams()
    traj = frame.candidates.take([index])
    pred = one_prediction(frame.predictions, p)
    names = tuple(dict.fromkeys((metric, "ttce", "cp", "risk")))
    one = evaluate(traj, pred, ego, names)
    t = np.asarray(traj.t, dtype=float)
    rel = t - t[0]
    if metric in FIRST_OVER:
        series = np.nan_to_num(np.asarray(one.per_step[FIRST_OVER[metric]][0]), nan=-np.inf)
        over = np.flatnonzero(series > limit) if limit is not None else np.zeros(0, int)
        if over.size:
            step, how = int(over[0]), f"first step with {metric} above {limit:g}"
        else:
            step, how = int(np.argmax(series)), f"step of the highest {metric}"
    elif metric == "harm":
        step = int(np.nanargmax(np.nan_to_num(one.per_step["cp"][0], nan=-1.0)))
        how = "step of the highest collision probability (where harm is evaluated)"
    elif metric in AT_TIME:
        at = float(one.column(metric)[0])
        target = at if math.isfinite(at) else float(one.column("ttce")[0])
        step = int(np.argmin(np.abs(rel - target)))
        how = "first contact" if metric in ("ttc", "wttc") else "closest encounter"
    else:  # AT_CLOSEST: the distance, or the braking it takes, is set by the closest approach
        at = float(one.column("ttce")[0])
        step = int(np.argmin(np.abs(rel - at))) if math.isfinite(at) else 0
        how = "closest encounter"
    return Explanation(
        metric=metric,
        value=value,
        limit=limit,
        prediction=p,
        agent=int(frame.predictions.agent[p]),
        kind=AgentType(int(frame.predictions.kind[p])),
        spawn=int(frame.predictions.spawn[p]),
        step=step,
        time=float(rel[step]),
        how=how,
    )
