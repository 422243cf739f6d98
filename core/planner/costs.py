"""Weighted costs of the candidates.

Costs (each multiplied by its weight; defaults are the paper's baseline weights):

- jerk_lat: integral over the horizon of the squared lateral Frenet jerk d_dddot(t)^2
  (exact for the quintic in time; trapezoidal rule on the grid for d(s)); m^2/s^5.
  Weight 1.0.
- jerk_lon: the same for the longitudinal jerk s_dddot(t) (exact); m^2/s^5. Weight 1.0.
- distance_ref: sum over the T grid points of d^2 (squared lateral offset); m^2. Weight 3.0.
- velocity: sum over the T grid points of (v - desired_speed)^2; (m/s)^2. Weight 0.1.
- distance_obstacles: sum over obstacles and grid points of exp(-r / obstacle_scale),
  r the distance between the ego centre and the obstacle centre (steps where the
  prediction is NaN are skipped); dimensionless. Weight 0.1.
- collision_prob: largest collision probability against any detected obstacle over the
  horizon (dimensionless, 0..1): the "cp" metric of core.metrics (1 where it is
  undefined). Weight 200.

State terms are sums over the grid points (not means): with the baseline weights this
keeps the planner returning to the reference path and accelerating to the desired speed
instead of settling for the jerk-free status quo.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..metrics import _jit
from ..types import EgoParams, PhantomPredictions, TrajectoryBatch
from . import kernels
from .checks import _check_grid, _metric_column
from .config import PlannerConfig
from .sampling import Candidates


@dataclass(frozen=True, eq=False)
class Costs:
    """Weighted cost terms (N,) and their sum `total` (N,); `raw` holds the unweighted
    terms under the same names. Formulas and units: see the module docstring."""

    jerk_lat: np.ndarray
    jerk_lon: np.ndarray
    distance_ref: np.ndarray
    velocity: np.ndarray
    distance_obstacles: np.ndarray
    collision_prob: np.ndarray
    total: np.ndarray
    raw: dict[str, np.ndarray]

    term_names = (
        "jerk_lat",
        "jerk_lon",
        "distance_ref",
        "velocity",
        "distance_obstacles",
        "collision_prob",
    )

    def terms(self) -> dict[str, np.ndarray]:
        return {n: getattr(self, n) for n in self.term_names}


def costs(
    c: Candidates,
    cfg: PlannerConfig,
    obstacles: PhantomPredictions | None,
    ego: EgoParams,
    table=None,
) -> Costs:
    """Weighted costs of every candidate against the detected obstacles' predictions
    (`table`: an `obstacle_table` to reuse)."""
    tr = c.traj
    raw = {"jerk_lat": c.jerk_lat_sq, "jerk_lon": c.jerk_lon_sq}
    present = obstacles is not None and obstacles.n > 0
    if present:
        _check_grid(tr, obstacles)
    state = state_costs(tr, cfg, obstacles if present else None)
    raw["distance_ref"], raw["velocity"] = state[0], state[1]
    if not present:
        raw["distance_obstacles"] = np.zeros(tr.n)
        raw["collision_prob"] = np.zeros(tr.n)
    else:
        raw["distance_obstacles"] = state[2]
        cp = _metric_column(tr, obstacles, ego, "cp", table)
        raw["collision_prob"] = np.where(np.isnan(cp), 1.0, cp)  # undefined: assume the worst
    weights = {
        "jerk_lat": cfg.w_jerk_lat,
        "jerk_lon": cfg.w_jerk_lon,
        "distance_ref": cfg.w_distance_ref,
        "velocity": cfg.w_velocity,
        "distance_obstacles": cfg.w_distance_obstacles,
        "collision_prob": cfg.w_collision_prob,
    }
    weighted = {n: weights[n] * raw[n] for n in Costs.term_names}
    total = np.sum([weighted[n] for n in Costs.term_names], axis=0)
    return Costs(**weighted, total=total, raw=raw)


def state_costs(
    tr: TrajectoryBatch, cfg: PlannerConfig, obstacles: PhantomPredictions | None
) -> np.ndarray:
    """(3, N) unweighted distance_ref, velocity and distance_obstacles terms (0 without
    obstacles): compiled (planner.kernels), or `state_costs_numpy` when kernels are off."""
    if not _jit.enabled():
        return state_costs_numpy(tr, cfg, obstacles)
    if obstacles is None:
        if tr.steps not in _NONE:
            _NONE[tr.steps] = _contiguous_readonly(np.zeros((0, tr.steps)))
        ox = oy = _NONE[tr.steps]
    else:
        ox, oy = _contiguous_readonly(obstacles.x), _contiguous_readonly(obstacles.y)
    return kernels.state_costs_kernel(
        tr.x, tr.y, tr.d, tr.v, float(cfg.desired_speed), ox, oy, float(cfg.obstacle_scale)
    )


_NONE: dict[int, np.ndarray] = {}  # empty read-only (0, T) obstacle arrays


def _contiguous_readonly(a: np.ndarray) -> np.ndarray:
    """`a` as a C-contiguous read-only array (a view, or a copy of a strided one): the
    kernel then has one compiled signature, the one warm-up compiles, whether the
    predictions are the frozen arrays themselves or strided views of a state array."""
    c = np.ascontiguousarray(a)
    if c.flags.writeable:
        c = c.view()
        c.setflags(write=False)
    return c


def state_costs_numpy(
    tr: TrajectoryBatch, cfg: PlannerConfig, obstacles: PhantomPredictions | None
) -> np.ndarray:
    """Twin of kernels.state_costs_kernel."""
    out = np.zeros((3, tr.n))
    out[0] = np.sum(tr.d**2, axis=1)
    out[1] = np.sum((tr.v - cfg.desired_speed) ** 2, axis=1)
    if obstacles is not None:
        dx = obstacles.x[None] - tr.x[:, None]
        dy = obstacles.y[None] - tr.y[:, None]
        dx *= dx
        dy *= dy
        dx += dy
        np.sqrt(dx, out=dx)
        dx *= -1.0 / cfg.obstacle_scale
        near = np.exp(dx, out=dx)
        near[np.isnan(near)] = 0.0  # steps at which an obstacle is absent
        out[2] = near.sum(axis=(1, 2))
    return out
