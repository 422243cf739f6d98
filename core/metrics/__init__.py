"""Occlusion-criticality metrics of ego trajectories against phantom predictions.

`evaluate(trajs, preds, ego, names=None, config=MetricConfig()) -> MetricTable` computes
the registered metrics (`metric_names()`: ttc, wttc, ttce, dce, cp, harm, risk, btn) for
every trajectory, vectorised over trajectories, predictions and steps. See the docstrings
in `registry` for the exact semantics of each metric and of "no conflict" / "undefined".
"""

from .registry import (
    INTERMEDIATES,
    METRICS,
    Context,
    Intermediate,
    Metric,
    evaluate,
    harm_at,
    metric,
    metric_names,
)
from .synthetic import synthetic_case
from .table import MetricConfig, MetricTable

__all__ = [
    "INTERMEDIATES",
    "METRICS",
    "Context",
    "Intermediate",
    "Metric",
    "MetricConfig",
    "MetricTable",
    "evaluate",
    "harm_at",
    "metric",
    "metric_names",
    "synthetic_case",
]
