"""Result table and configuration of a metric evaluation."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..types import Batched


@dataclass(frozen=True)
class MetricConfig:
    """Tunables of the evaluation.

    harm_min_cp: harm of a prediction counts only if its highest per-step collision
    probability exceeds this (reference implementation: 0.01).
    inflated_footprint: the collision probability and the harm model's mass of a phantom
    car use each prediction's occupancy footprint (occ_length x occ_width), as the paper's
    reference implementation; False: its nominal footprint (length x width).
    """

    harm_min_cp: float = 0.01
    inflated_footprint: bool = True

    def __post_init__(self) -> None:
        if not (0.0 <= self.harm_min_cp <= 1.0):
            raise ValueError(f"harm_min_cp must be in [0, 1], got {self.harm_min_cp!r}")


def _frozen(a: np.ndarray, dtype) -> np.ndarray:
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class MetricTable(Batched):
    """Metric values of N trajectories.

    names: (M,) metric names. values: (N, M) float; NaN where undefined. worst: (N, M) index
    of the phantom prediction that produced the value, -1 if none (no conflict or
    undefined); for dce and ttce it is the closest prediction, which exists whenever a
    prediction has a step. defined: (N, M) bool. per_step: (N, T) arrays for the UI when
    the evaluation computed them: "cp" (largest collision probability over the
    predictions at each step) and "risk" (largest cp x harm at each step).
    """

    names: tuple[str, ...]
    values: np.ndarray
    worst: np.ndarray
    defined: np.ndarray
    per_step: Mapping[str, np.ndarray] = field(default_factory=dict)

    shared: ClassVar[tuple[str, ...]] = ("names",)

    def expand(self, rows: np.ndarray, n: int) -> MetricTable:
        """This table's rows placed at indices `rows` of an n-row table; the other rows
        are undefined (NaN, worst -1), as for candidates the evaluation funnel skipped."""
        rows = np.asarray(rows, dtype=np.int64)
        m = len(self.names)
        values = np.full((n, m), np.nan)
        worst = np.full((n, m), -1, dtype=np.int64)
        defined = np.zeros((n, m), dtype=bool)
        values[rows], worst[rows], defined[rows] = self.values, self.worst, self.defined
        per_step = {}
        for k, v in self.per_step.items():
            full = np.full((n,) + v.shape[1:], np.nan)
            full[rows] = v
            per_step[k] = full
        return MetricTable(self.names, values, worst, defined, per_step)

    def __post_init__(self) -> None:
        names = tuple(self.names)
        object.__setattr__(self, "names", names)
        values = _frozen(self.values, np.float64)
        if values.ndim != 2 or values.shape[1] != len(names):
            raise ValueError(f"values: expected shape (N, {len(names)}), got {values.shape}")
        object.__setattr__(self, "values", values)
        for name, dtype in (("worst", np.int64), ("defined", bool)):
            a = _frozen(getattr(self, name), dtype)
            if a.shape != values.shape:
                raise ValueError(f"{name}: expected shape {values.shape}, got {a.shape}")
            object.__setattr__(self, name, a)
        object.__setattr__(
            self, "per_step", {k: _frozen(v, np.float64) for k, v in self.per_step.items()}
        )

    @property
    def n(self) -> int:
        return self.values.shape[0]

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"metric {name!r} is not in this table {self.names}") from None

    def column(self, name: str) -> np.ndarray:
        """(N,) values of one metric."""
        return self.values[:, self.index(name)]

    def worst_of(self, name: str) -> np.ndarray:
        """(N,) prediction index behind one metric (-1 if none)."""
        return self.worst[:, self.index(name)]

    def defined_of(self, name: str) -> np.ndarray:
        return self.defined[:, self.index(name)]

    def row(self, i: int) -> dict[str, float]:
        """Metric name -> value of trajectory i."""
        return {name: float(v) for name, v in zip(self.names, self.values[i], strict=True)}
