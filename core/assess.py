"""Trajectory safety assessment: metric values against thresholds.

A trajectory is valid when every configured threshold holds. Maxima (harm, risk, cp, btn)
pass when value <= max; minima (ttc, wttc, ttce, dce) pass when value >= min. These are the
non-strict forms of the paper's inequalities (M < M_max), so that a maximum of 0 means "none
at all" (e.g. cp=0 admits only trajectories without any collision probability) and a
"no conflict" value (inf time or distance, 0 probability) always passes. Unlike the
reference implementation every configured threshold is applied.

`judge` is a pure function of a `MetricTable` and `Thresholds`: re-judging against other
thresholds never recomputes metrics.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .metrics.registry import METRICS
from .metrics.table import MetricTable
from .types import Batched

# Threshold names in display order (maxima first); whether a limit is a maximum or a
# minimum, and whether the metric is a probability, is what each metric declares.
NAMES = ("harm", "risk", "cp", "btn", "ttc", "wttc", "ttce", "dce")
if set(NAMES) != set(METRICS):
    raise ImportError(
        f"threshold names {NAMES} do not match the registered metrics {tuple(METRICS)}"
    )
MAXIMA = tuple(n for n in NAMES if METRICS[n].is_maximum)
MINIMA = tuple(n for n in NAMES if not METRICS[n].is_maximum)
PROBABILITIES = tuple(n for n in NAMES if METRICS[n].probability)
_OFF = ("", "none", "off", "null")


class ThresholdError(ValueError):
    """An invalid threshold (the message names it)."""


def _coerce(name: str, value: object) -> float | None:
    if value is None:
        return None
    if isinstance(value, str):
        text = value.strip()
        if text.lower() in _OFF:
            return None
        try:
            value = float(text)
        except ValueError:
            raise ThresholdError(f"threshold {name}: {value!r} is not a number") from None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ThresholdError(f"threshold {name}: {value!r} is not a number")
    v = float(value)
    kind = "maximum" if name in MAXIMA else "minimum"
    if math.isnan(v):
        raise ThresholdError(f"threshold {name}: the {kind} must be a number, not NaN")
    if v < 0:
        raise ThresholdError(f"threshold {name}: the {kind} must not be negative, got {v:g}")
    if math.isinf(v):
        raise ThresholdError(f"threshold {name}: the {kind} must be finite, got inf")
    if name in PROBABILITIES and v > 1.0:
        raise ThresholdError(f"threshold {name}: a probability cannot exceed 1, got {v:g}")
    return v


def _unknown(names: Iterable[str]) -> ThresholdError:
    bad = ", ".join(repr(n) for n in names)
    return ThresholdError(f"unknown threshold {bad}; valid: {', '.join(NAMES)}")


@dataclass(frozen=True)
class Thresholds:
    """Metric limits; None disables one. Maxima: harm, risk, cp (probabilities, 0..1) and
    btn; minima: ttc, wttc, ttce (s) and dce (m). Values may be given as numbers or numeric
    strings; validation raises ThresholdError."""

    harm: float | None = None
    risk: float | None = None
    cp: float | None = None
    btn: float | None = None
    ttc: float | None = None
    wttc: float | None = None
    ttce: float | None = None
    dce: float | None = None

    def __post_init__(self) -> None:
        for name in NAMES:
            object.__setattr__(self, name, _coerce(name, getattr(self, name)))

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, float | str | None]) -> Thresholds:
        """From {name: value}; unknown names raise ThresholdError."""
        unknown = [k for k in mapping if k not in NAMES]
        if unknown:
            raise _unknown(unknown)
        return cls(**dict(mapping))

    @classmethod
    def parse(cls, items: Iterable[str]) -> Thresholds:
        """From CLI items like ["risk=0.01", "dce=2", "btn=off"]."""
        values: dict[str, str] = {}
        for item in items:
            name, sep, value = item.partition("=")
            name = name.strip()
            if not sep or not name:
                raise ThresholdError(f"threshold {item!r}: expected NAME=VALUE")
            if name not in NAMES:
                raise _unknown([name])
            if name in values:
                raise ThresholdError(f"threshold {name}: given twice")
            values[name] = value
        return cls(**values)

    def enabled(self) -> dict[str, float]:
        """{name: value} of the thresholds that are set."""
        return {n: getattr(self, n) for n in NAMES if getattr(self, n) is not None}

    def replace(self, **changes: float | str | None) -> Thresholds:
        unknown = [k for k in changes if k not in NAMES]
        if unknown:
            raise _unknown(unknown)
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float | None]:
        return {n: getattr(self, n) for n in NAMES}

    @staticmethod
    def is_maximum(name: str) -> bool:
        if name not in NAMES:
            raise _unknown([name])
        return name in MAXIMA


@dataclass(frozen=True)
class Verdict(Batched):
    """valid: (N,) every checked threshold passed. passed: (N, M) per metric, aligned with
    names (True for unchecked metrics). checked: the enabled thresholds, in NAMES order."""

    valid: np.ndarray
    passed: np.ndarray
    names: tuple[str, ...]
    checked: tuple[str, ...]
    thresholds: Thresholds = Thresholds()

    shared: ClassVar[tuple[str, ...]] = ("names", "checked", "thresholds")

    def __post_init__(self) -> None:
        for name in ("valid", "passed"):
            a = np.array(getattr(self, name), dtype=bool)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def failed(self, i: int) -> tuple[str, ...]:
        """Names of the thresholds trajectory i failed."""
        row = self.passed[i]
        return tuple(n for j, n in enumerate(self.names) if not row[j])


def judge(table: MetricTable, thresholds: Thresholds, *, undefined_fails: bool = True) -> Verdict:
    """Check every trajectory of the table against every enabled threshold.

    An undefined value fails an enabled threshold unless undefined_fails=False. A threshold
    whose metric is not in the table raises ThresholdError.
    """
    limits = thresholds.enabled()
    missing = [n for n in limits if n not in table.names]
    if missing:
        raise ThresholdError(
            f"threshold {', '.join(missing)} is set but the metric table has no such column "
            f"(it has: {', '.join(table.names) or 'nothing'})"
        )
    passed = np.ones(table.values.shape, dtype=bool)
    for name, limit in limits.items():
        j = table.index(name)
        v = table.values[:, j]
        with np.errstate(invalid="ignore"):
            ok = v <= limit if name in MAXIMA else v >= limit
        passed[:, j] = np.where(table.defined[:, j], ok, not undefined_fails)
    return Verdict(
        valid=passed.all(axis=1),
        passed=passed,
        names=table.names,
        checked=tuple(limits),
        thresholds=thresholds,
    )


def failed_limits(table: MetricTable | None, index: int, limits: Mapping[str, float]) -> list[str]:
    """Names of the limits that candidate `index` breaks, in the order of `limits`; an
    undefined value (NaN: the evaluation funnel skipped the candidate) breaks none, and
    limits on metrics the table lacks are ignored."""
    if table is None:
        return []
    out = []
    for name, lim in limits.items():
        if name not in table.names:
            continue
        v = float(table.values[index, table.index(name)])
        if math.isnan(v):
            continue
        if (v > lim) if Thresholds.is_maximum(name) else (v < lim):
            out.append(name)
    return out


def rejudge(frame: Any, thresholds: Thresholds) -> Any:
    """A simulation frame with its verdict re-judged against other thresholds (cheap: the
    metric table is stored); frames without metrics (occlusion module off) come back as
    they are. The emergency stop, appended last, is never valid, as in the loop."""
    if frame.metrics is None:
        return frame
    verdict = judge(frame.metrics, thresholds)
    valid = np.asarray(verdict.valid, dtype=bool).copy()
    if frame.emergency and valid.shape[0] == frame.candidates.n:
        valid[-1] = False
    return dataclasses.replace(frame, valid=valid, verdict=verdict)


def usable(frame: Any) -> np.ndarray:
    """(N,) candidates of a frame that pass every stage: feasible, collision-free, valid."""
    return np.asarray(frame.feasible & frame.collision_free & frame.valid, dtype=bool)


def cost_ranks(cost: np.ndarray) -> np.ndarray:
    """order[r] = candidate index of cost rank r (cheapest first, NaN costs last)."""
    c = np.where(np.isfinite(cost), cost, np.inf)
    return np.argsort(c, kind="stable")


def violation(table: MetricTable, thresholds: Thresholds) -> np.ndarray:
    """(N,) how far each trajectory is from passing: the largest normalised excess over
    the enabled limits, max over limits of (value - limit) / limit for a maximum and
    (limit - value) / limit for a minimum (a limit of 0 is scaled by the metric's declared
    step instead); 0 for a trajectory that passes, inf for an undefined one or an
    infinite excess. Among trajectories that all fail, the one with the smallest value
    is the one that fails least."""
    out = np.zeros(table.n)
    for name, lim in thresholds.enabled().items():
        j = table.index(name)
        v = table.values[:, j]
        scale = lim if lim > 0 else METRICS[name].limit_step
        with np.errstate(invalid="ignore"):
            excess = (v - lim) if Thresholds.is_maximum(name) else (lim - v)
        e = np.where(table.defined[:, j], np.maximum(excess, 0.0) / scale, np.inf)
        e = np.where(np.isnan(e), np.inf, e)
        out = np.maximum(out, e)
    return out
