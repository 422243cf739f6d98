"""Configuration of the Frenet sampling planner: the sampling grid, limits and cost
weights, on a time grid of dt.

Grid of samples: N = n_t x n_v x n_d, flattened in that order (t_end slowest, d_end
fastest). Default 4 x 11 x 7 = 308; e.g. n_t=8, n_v=25, n_d=15 gives 3,000.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class PlannerConfig:
    """Sampling grid, limits and cost weights.

    dt, horizon: s; T = round(horizon / dt) + 1 grid points including t = 0.
    End times: n_t values evenly from t_end_min to horizon (or `end_times`, s).
    Lateral end offsets: n_d values evenly in [-d_max, d_max] m, n_d odd so 0 is one of
    them (or `lateral_offsets`, m, must contain 0).
    End velocities: n_v values k * desired_speed / (n_v - 2), k = 0..n_v-1: 0 (stop)
    up to one step above desired_speed, which is hit exactly (or `end_velocities`, m/s,
    must contain 0).
    n_fast: how many end velocities are added above that grid when the ego is faster than
    its top (see `velocities_from`).
    rest_horizon, rest_step (s): how far ahead, and how finely, the detected obstacles'
    paths are looked at to find where the ego must not come to rest (conflict zones).
    lane_lookahead (m): how far ahead neighbouring lanes are offered as lateral offsets.
    low_speed (m/s): candidates slower than this somewhere plan d as a function of s.
    min_lateral_run (m): a low-speed candidate covering less keeps its lateral offset.
    speed_tolerance (m/s): how far below 0 the speed may dip and still count as feasible.
    obstacle_scale (m): length scale of the distance-to-obstacles cost.
    w_*: cost weights (see the module docstring for the formulas).
    """

    dt: float = 0.1
    horizon: float = 3.0
    desired_speed: float = 10.0
    n_t: int = 4
    t_end_min: float = 1.5
    n_d: int = 7
    d_max: float = 1.5
    n_v: int = 11
    end_times: tuple[float, ...] | None = None
    lateral_offsets: tuple[float, ...] | None = None
    end_velocities: tuple[float, ...] | None = None
    n_fast: int = 6
    rest_horizon: float = 6.0
    rest_step: float = 0.2
    lane_lookahead: float = 40.0
    low_speed: float = 2.0
    min_lateral_run: float = 0.01
    speed_tolerance: float = 0.05
    obstacle_scale: float = 1.0
    w_jerk_lat: float = 1.0
    w_jerk_lon: float = 1.0
    w_distance_ref: float = 3.0
    w_velocity: float = 0.1
    w_distance_obstacles: float = 0.1
    w_collision_prob: float = 200.0

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            v = getattr(self, name)
            if not (isinstance(v, int | float | np.number) and np.isfinite(v) and v > 0):
                raise ValueError(f"planner: {name} must be a positive number, got {v!r}")

        def non_negative(name: str) -> None:
            v = getattr(self, name)
            if not (isinstance(v, int | float | np.number) and np.isfinite(v) and v >= 0):
                raise ValueError(f"planner: {name} must be a non-negative number, got {v!r}")

        for name in (
            "dt",
            "horizon",
            "desired_speed",
            "t_end_min",
            "obstacle_scale",
            "rest_horizon",
            "rest_step",
            "lane_lookahead",
        ):
            positive(name)
        for name in ("d_max", "low_speed", "min_lateral_run", "speed_tolerance"):
            non_negative(name)
        for name in (
            "w_jerk_lat",
            "w_jerk_lon",
            "w_distance_ref",
            "w_velocity",
            "w_distance_obstacles",
            "w_collision_prob",
        ):
            non_negative(name)
        ratio = self.horizon / self.dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(
                f"planner: horizon ({self.horizon} s) must be a whole multiple of dt ({self.dt} s)"
            )
        for name, low in (("n_t", 1), ("n_d", 1), ("n_v", 3), ("n_fast", 0)):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < low:
                raise ValueError(f"planner: {name} must be an integer >= {low}, got {v!r}")
        if self.lateral_offsets is None and self.n_d % 2 == 0:
            raise ValueError(f"planner: n_d must be odd so that 0 is an offset, got {self.n_d}")
        if self.end_times is None and self.t_end_min > self.horizon:
            raise ValueError(
                f"planner: t_end_min ({self.t_end_min} s) exceeds the horizon ({self.horizon} s)"
            )
        for name in ("end_times", "lateral_offsets", "end_velocities"):
            v = getattr(self, name)
            if v is None:
                continue
            a = np.asarray(v, dtype=float).reshape(-1)
            if a.size == 0 or not np.all(np.isfinite(a)):
                raise ValueError(f"planner: {name} must be a non-empty list of finite numbers")
            object.__setattr__(self, name, tuple(float(x) for x in np.unique(a)))
        if self.end_times is not None and (
            min(self.end_times) <= 0 or max(self.end_times) > self.horizon + 1e-9
        ):
            raise ValueError(
                f"planner: end_times must lie in (0, horizon = {self.horizon} s], "
                f"got {self.end_times}"
            )
        if self.lateral_offsets is not None and 0.0 not in self.lateral_offsets:
            raise ValueError("planner: lateral_offsets must contain 0 (the reference path)")
        if self.end_velocities is not None:
            if min(self.end_velocities) < 0:
                raise ValueError("planner: end_velocities must be >= 0 (no reversing)")
            if 0.0 not in self.end_velocities:
                raise ValueError("planner: end_velocities must contain 0 (the stop sample)")

    @property
    def steps(self) -> int:
        """T, the number of grid points including t = 0."""
        return int(round(self.horizon / self.dt)) + 1

    @property
    def t(self) -> np.ndarray:
        """(T,) the time grid in s."""
        return np.arange(self.steps) * self.dt

    @property
    def t_samples(self) -> np.ndarray:
        if self.end_times is not None:
            return np.array(self.end_times)
        return np.linspace(self.t_end_min, self.horizon, self.n_t)

    @property
    def d_samples(self) -> np.ndarray:
        if self.lateral_offsets is not None:
            return np.array(self.lateral_offsets)
        return np.linspace(-self.d_max, self.d_max, self.n_d)

    @property
    def v_samples(self) -> np.ndarray:
        if self.end_velocities is not None:
            return np.array(self.end_velocities)
        return np.arange(self.n_v) * (self.desired_speed / (self.n_v - 2))

    def velocities_from(self, v_now: float) -> np.ndarray:
        """End velocities to sample from the current speed v_now (m/s): `v_samples`, and,
        when the ego is faster than their top, up to `n_fast` more evenly up to one grid
        step above v_now (so that a fast ego can keep its speed, not only brake)."""
        base = self.v_samples
        top = float(base.max())
        if self.end_velocities is not None or not v_now > top:
            return base
        step = float(np.min(np.diff(np.unique(base)))) if base.size > 1 else 1.0
        k = min(int(np.ceil((v_now - top) / step)) + 1, self.n_fast)
        return np.concatenate([base, np.linspace(top, v_now + step, k + 1)[1:]])

    @property
    def n_samples(self) -> int:
        return len(self.t_samples) * len(self.v_samples) * len(self.d_samples)

    def with_speed(self, desired_speed: float) -> PlannerConfig:
        """A copy with another desired speed (the end-velocity grid follows it)."""
        return replace(self, desired_speed=float(desired_speed))


def replace_dt(cfg: PlannerConfig, dt: float) -> PlannerConfig:
    """A copy on another time step; the horizon becomes the nearest whole multiple of dt
    (at least one step) and explicit end times are kept within it."""
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"planner: dt must be a positive number, got {dt!r}")
    horizon = max(round(cfg.horizon / dt), 1) * dt
    end_times = cfg.end_times
    if end_times is not None:
        end_times = tuple(sorted({min(t, horizon) for t in end_times}))
    return replace(
        cfg, dt=dt, horizon=horizon, t_end_min=min(cfg.t_end_min, horizon), end_times=end_times
    )
