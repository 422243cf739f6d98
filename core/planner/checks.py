"""The funnel's checks: kinematic feasibility, and collisions with the detected obstacles'
predicted motion (through the metrics of core.metrics, so there is one collision geometry)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..metrics import _jit, evaluate
from ..types import EgoParams, PhantomPredictions, TrajectoryBatch
from . import kernels
from .config import PlannerConfig
from .sampling import Candidates


@dataclass(frozen=True, eq=False)
class Feasibility:
    """Per-check masks (N,), True where the candidate passes; ok = all of them.

    Checks run over the planned steps (t > 0; the current state is given):
    accel: -max_decel <= a <= max_accel; speed: -speed_tolerance <= v <= max_speed;
    curvature: |kappa| <= max_curvature; curvature_rate: |d kappa / dt| <=
    max_curvature_rate (finite differences); yaw_rate: |v kappa| <= max_yaw_rate;
    lat_accel: |v^2 kappa| <= max_lat_accel (so the planner slows for turns);
    finite: no NaN or inf in the states.
    """

    accel: np.ndarray
    speed: np.ndarray
    curvature: np.ndarray
    curvature_rate: np.ndarray
    yaw_rate: np.ndarray
    lat_accel: np.ndarray
    finite: np.ndarray
    ok: np.ndarray

    check_names = (
        "finite",
        "accel",
        "speed",
        "curvature",
        "curvature_rate",
        "yaw_rate",
        "lat_accel",
    )

    def failed(self, i: int) -> tuple[str, ...]:
        """Names of the checks candidate i fails."""
        return tuple(n for n in self.check_names if not getattr(self, n)[i])

    def failures(self) -> dict[str, int]:
        """Number of candidates failing each check."""
        return {n: int(np.count_nonzero(~getattr(self, n))) for n in self.check_names}

    def reasons(self, extra: tuple[str, ...] = ()) -> Reasons:
        """Why each candidate is infeasible (`extra`: reasons of candidates appended after
        sampling, such as the emergency stop)."""
        return Reasons({n: getattr(self, n) for n in self.check_names}, len(self.ok), extra)


@dataclass(frozen=True)
class Reasons:
    """Why each candidate is infeasible, looked up on demand: checks maps a feasibility
    check name to its (N,) pass mask; extra names candidates appended after sampling
    (the emergency stop). `reasons[i]` is a comma-separated text ("" when feasible)."""

    checks: dict[str, np.ndarray]
    n: int
    extra: tuple[str, ...] = ()

    def __len__(self) -> int:
        return self.n + len(self.extra)

    def __getitem__(self, i: int) -> str:
        if i >= self.n:
            return self.extra[i - self.n]
        return ", ".join(name for name, ok in self.checks.items() if not ok[i])

    @staticmethod
    def none(n: int) -> Reasons:
        """n candidates without recorded reasons (all feasible)."""
        return Reasons({}, n)


def feasibility(c: Candidates | TrajectoryBatch, ego: EgoParams, cfg: PlannerConfig) -> Feasibility:
    """Kinematic feasibility of every candidate: compiled (planner.kernels), or
    `feasibility_numpy` when kernels are off."""
    tr = c.traj if isinstance(c, Candidates) else c
    if not _jit.enabled():
        return feasibility_numpy(tr, ego, cfg)
    dt = float(tr.t[1] - tr.t[0]) if tr.steps > 1 else cfg.dt
    limits = np.array(
        [ego.max_decel, ego.max_accel, cfg.speed_tolerance, ego.max_speed, ego.max_curvature,
         ego.max_curvature_rate, ego.max_yaw_rate, ego.max_lat_accel]
    )  # fmt: skip
    m = kernels.feasibility_kernel(tr.x, tr.y, tr.heading, tr.v, tr.a, tr.kappa, dt, limits, 1e-9)
    finite, accel, speed, curvature, curvature_rate, yaw_rate, lat_accel = m
    ok = finite & accel & speed & curvature & curvature_rate & yaw_rate & lat_accel
    return Feasibility(accel, speed, curvature, curvature_rate, yaw_rate, lat_accel, finite, ok)


def feasibility_numpy(tr: TrajectoryBatch, ego: EgoParams, cfg: PlannerConfig) -> Feasibility:
    """Twin of kernels.feasibility_kernel."""
    dt = float(tr.t[1] - tr.t[0]) if tr.steps > 1 else cfg.dt
    tol = 1e-9
    state = np.stack([tr.x, tr.y, tr.heading, tr.v, tr.a, tr.kappa])
    finite = np.isfinite(state).all(axis=(0, 2))
    a, v, k = tr.a[:, 1:], tr.v[:, 1:], tr.kappa[:, 1:]
    with np.errstate(invalid="ignore"):
        accel = np.all((a >= -ego.max_decel - tol) & (a <= ego.max_accel + tol), axis=1)
        speed = np.all((v >= -cfg.speed_tolerance) & (v <= ego.max_speed + tol), axis=1)
        curvature = np.all(np.abs(k) <= ego.max_curvature + tol, axis=1)
        krate = np.abs(np.diff(tr.kappa, axis=1)) / dt
        curvature_rate = np.all(krate <= ego.max_curvature_rate + tol, axis=1)
        yaw_rate = np.all(np.abs(v * k) <= ego.max_yaw_rate + tol, axis=1)
        lat_accel = np.all(np.abs(v * v * k) <= ego.max_lat_accel + tol, axis=1)
    ok = finite & accel & speed & curvature & curvature_rate & yaw_rate & lat_accel
    return Feasibility(accel, speed, curvature, curvature_rate, yaw_rate, lat_accel, finite, ok)


def _check_grid(tr: TrajectoryBatch, obstacles: PhantomPredictions) -> None:
    # np.allclose's test without its overhead
    if obstacles.t.shape != tr.t.shape or not np.all(
        np.abs(obstacles.t - tr.t) <= 1e-8 + 1e-5 * np.abs(tr.t)
    ):
        raise ValueError(
            f"obstacle predictions must share the candidates' time grid ({tr.steps} steps "
            f"of {tr.t[1] - tr.t[0] if tr.steps > 1 else 0:.3g} s), got {obstacles.t.shape[0]}"
        )


def collision_free(
    c: Candidates | TrajectoryBatch,
    obstacles: PhantomPredictions | None,
    ego: EgoParams,
    margin: float = 0.0,
    table=None,
) -> np.ndarray:
    """(N,) True where the ego rectangle (enlarged by `margin` m on each side) overlaps
    no obstacle's predicted rectangle (nominal length x width) at any grid step. Steps
    where an obstacle's prediction is NaN are skipped; candidates with NaN states count
    as colliding. Uses the "ttc" metric of core.metrics (inf = no contact); a `table`
    from `obstacle_table` is reused when the margin is 0."""
    tr = c.traj if isinstance(c, Candidates) else c
    if obstacles is None or obstacles.n == 0:
        return np.ones(tr.n, dtype=bool)
    _check_grid(tr, obstacles)
    if margin != 0.0:
        ego = replace(ego, length=ego.length + 2 * margin, width=ego.width + 2 * margin)
        table = None
    ttc = _metric_column(tr, obstacles, ego, "ttc", table)
    return np.isposinf(ttc)  # NaN (undefined trajectory) counts as colliding


def _present_only(
    obstacles: PhantomPredictions, near: TrajectoryBatch | None = None, ego: EgoParams | None = None
) -> PhantomPredictions:
    """The predictions with at least one finite step (an all-NaN one cannot collide).

    With `near` and `ego`: only those that come within reach of the trajectories' bounding
    box at some step, where reach covers footprint contact and the collision probability's
    Gaussian up to CLIP sigmas; the others have ttc = inf and cp = 0 for every trajectory.
    At least one prediction is kept, so that "undefined" keeps its meaning."""
    ox, oy = obstacles.x, obstacles.y
    keep = np.any(np.isfinite(ox) & np.isfinite(oy), axis=1)
    if near is not None and ego is not None and near.n and keep.any():
        from ..metrics.gauss import CLIP

        ex, ey = near.x[np.isfinite(near.x)], near.y[np.isfinite(near.y)]
        if ex.size and ey.size:
            var = np.nan_to_num(np.trace(obstacles.cov, axis1=2, axis2=3), nan=0.0)
            half = 0.5 * np.hypot(obstacles.length, obstacles.width)
            reach = (
                0.5 * np.hypot(ego.length, ego.width)
                + 2.0 * half  # the phantom's footprint and cp's disc of equal area
                + CLIP * np.sqrt(np.max(var, axis=1))
                + 1e-6
            )[:, None]
            with np.errstate(invalid="ignore"):
                inside = (
                    (ox >= ex.min() - reach)
                    & (ox <= ex.max() + reach)
                    & (oy >= ey.min() - reach)
                    & (oy <= ey.max() + reach)
                )
            close = keep & inside.any(axis=1)
            keep = close if close.any() else keep & (np.cumsum(keep) == 1)
    return obstacles if keep.all() else obstacles.take(np.flatnonzero(keep))


def obstacle_table(
    c: Candidates | TrajectoryBatch, obstacles: PhantomPredictions | None, ego: EgoParams
):
    """The "ttc" and "cp" metrics of every candidate against the detected obstacles, in one
    evaluation: pass it to `collision_free` and `costs` so both share it."""
    tr = c.traj if isinstance(c, Candidates) else c
    if obstacles is None or obstacles.n == 0:
        return None
    return evaluate(tr, _present_only(obstacles, tr, ego), ego, names=["ttc", "cp"])


def _metric_column(
    tr: TrajectoryBatch, obstacles: PhantomPredictions, ego: EgoParams, name: str, table=None
) -> np.ndarray:
    """Column `name` of core.metrics.evaluate against the obstacles (NaN where the
    metrics call a trajectory undefined); a `table` from `obstacle_table` is used as it is."""
    if table is not None and name in table.names:
        return np.asarray(table.column(name), dtype=float)
    table = evaluate(tr, _present_only(obstacles), ego, names=[name])
    return np.asarray(table.column(name), dtype=float)
