"""Frenet sampling planner: candidates, feasibility, costs, collision check and the funnel.

After the baseline planner of the paper ("Simulation Setup and Scenarios"): trajectories
are sampled in the Frenet frame of the reference path (Werling et al. 2010), checked for
kinematic feasibility, ranked by weighted costs, checked for collisions with the detected
obstacles' predicted motion and finally (optionally) judged by the occlusion module. The
chosen trajectory is the cheapest that passes every stage; if none does, a braking
trajectory is the fallback.

Sampling. Longitudinal motion s(t) is a quartic ("velocity keeping") from the current
(s, s_dot, s_ddot) to (s_dot = v_end, s_ddot = 0) at t_end; lateral motion d(t) is a
quintic from the current (d, d_dot, d_ddot) to (d_end, 0, 0) at t_end. After t_end the
motion continues at the end state (constant v_end, constant d_end), so every candidate
has the same T points. Candidates whose speed along the path drops below
`PlannerConfig.low_speed` anywhere on the horizon plan the lateral motion as a quintic in
arc length instead, d(s) from (d, d', d'') to (d_end, 0, 0) over the distance covered by
t_end (Werling's low-speed mode): the lateral offset then cannot change without forward
motion, so heading and curvature stay sane down to standstill. A candidate that moves
less than `min_lateral_run` keeps its offset (it cannot reach d_end).

Cartesian states (x, y, heading, v, a, curvature) follow exactly from the Frenet states
with the reference path's heading, kappa and dkappa (the standard Frenet-to-Cartesian
transformation). x, y are the centre of the ego rectangle.

Grid of samples: N = n_t x n_v x n_d, flattened in that order (t_end slowest, d_end
fastest). Default 4 x 11 x 7 = 308; e.g. n_t=8, n_v=25, n_d=15 gives 3,000.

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

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from .metrics import evaluate
from .route import ReferencePath
from .shapes import wrap_angle
from .types import EgoParams, EgoState, PhantomPredictions, TrajectoryBatch

_V_EPS = 1e-3  # m/s: below this, time derivatives carry no spatial information
_Q_MIN = 0.05  # smallest 1 - kappa_ref * d accepted (closer to the curvature centre: NaN)


# ---------------------------------------------------------------------------------------
# Configuration and states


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

        for name in ("dt", "horizon", "desired_speed", "t_end_min", "obstacle_scale"):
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
        for name, low in (("n_t", 1), ("n_d", 1), ("n_v", 3)):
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


@dataclass(frozen=True)
class FrenetState:
    """Ego state in the Frenet frame: s, d (m) and their time derivatives (m/s, m/s^2).

    d_prime, d_pprime: optional derivatives of d with respect to s (1, 1/m). They carry
    the heading and curvature relative to the path at standstill, where the time
    derivatives vanish; when None they are derived from the time derivatives.
    """

    s: float
    s_dot: float
    s_ddot: float
    d: float
    d_dot: float
    d_ddot: float
    d_prime: float | None = None
    d_pprime: float | None = None

    def __post_init__(self) -> None:
        for name in ("s", "s_dot", "s_ddot", "d", "d_dot", "d_ddot", "d_prime", "d_pprime"):
            v = getattr(self, name)
            if v is None:
                continue
            if not np.isfinite(v):
                raise ValueError(f"Frenet state {name} must be finite, got {v!r}")
            object.__setattr__(self, name, float(v))

    def spatial(self) -> tuple[float, float]:
        """(d', d''): derivatives of d with respect to s."""
        moving = abs(self.s_dot) > _V_EPS
        dp = self.d_prime
        if dp is None:
            dp = self.d_dot / self.s_dot if moving else 0.0
        dpp = self.d_pprime
        if dpp is None:
            dpp = (self.d_ddot - dp * self.s_ddot) / self.s_dot**2 if moving else 0.0
        return float(dp), float(dpp)


def _project(ref: ReferencePath, xy: np.ndarray, iterations: int = 20) -> tuple[float, float]:
    """(s, d) of a point such that ref.to_cartesian(s, d) reproduces it."""
    s0, _, _ = ref.to_frenet(xy)
    s, d = ref.refine(np.asarray(xy, dtype=float)[None], np.atleast_1d(s0), iterations)
    return float(s[0]), float(d[0])


def frenet_state(ref: ReferencePath, ego: EgoState, kappa: float = 0.0) -> FrenetState:
    """Exact Frenet state of a Cartesian state (Werling's transformation).

    kappa: the ego's path curvature in 1/m (it sets d''; 0 when unknown). The projection
    is refined so that the state maps back to the same point, heading, speed,
    acceleration and curvature. Raises ValueError when the heading differs from the path
    by 90 degrees or more, or the point lies at or beyond the path's curvature centre.
    """
    xy = np.array([ego.x, ego.y], dtype=float)
    s, d = _project(ref, xy)
    _, _, hr, kr, dkr = (float(np.asarray(v)) for v in ref.sample(s))
    dth = float(wrap_angle(ego.heading - hr))
    if abs(dth) >= np.pi / 2 - 1e-9:
        raise ValueError(
            f"ego heading differs from the reference path by {np.degrees(dth):.1f} deg; "
            "the Frenet frame needs less than 90 deg"
        )
    q = 1.0 - kr * d
    if q < _Q_MIN:
        raise ValueError(f"ego is too close to the path's curvature centre (1 - kappa d = {q:.3f})")
    tan_t, cos_t = np.tan(dth), np.cos(dth)
    dp = q * tan_t
    kd = dkr * d + kr * dp
    dpp = -kd * tan_t + q / cos_t**2 * (kappa * q / cos_t - kr)
    s_dot = ego.v * cos_t / q
    dth_p = q / cos_t * kappa - kr
    s_ddot = (ego.a * cos_t - s_dot**2 * (dp * dth_p - kd)) / q
    return FrenetState(
        s=s,
        s_dot=s_dot,
        s_ddot=s_ddot,
        d=d,
        d_dot=dp * s_dot,
        d_ddot=dpp * s_dot**2 + dp * s_ddot,
        d_prime=dp,
        d_pprime=dpp,
    )


def frenet_to_cartesian(
    ref: ReferencePath,
    s: np.ndarray,
    s_dot: np.ndarray,
    s_ddot: np.ndarray,
    d: np.ndarray,
    d_prime: np.ndarray,
    d_pprime: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """(x, y, heading, v, a, kappa) from Frenet states (arrays of one shape).

    d_prime, d_pprime are derivatives of d with respect to s. Points at or beyond the
    path's curvature centre (1 - kappa_ref d < 0.05) come out NaN. A negative s_dot
    gives a negative v (reversing).
    """
    return _cartesian(_ref_at(ref, s), s_dot, s_ddot, d, d_prime, d_pprime)


def _ref_at(ref: ReferencePath, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x, y, heading, sin, cos, kappa, dkappa) of the reference path at s."""
    xr, yr, hr, kr, dkr = ref.sample(s)
    return xr, yr, hr, np.sin(hr), np.cos(hr), kr, dkr


def _cartesian(refs, s_dot, s_ddot, d, dp, dpp) -> tuple[np.ndarray, ...]:
    """Werling's Frenet-to-Cartesian transformation with the reference sampled as
    `_ref_at` returns it (broadcasting against the state arrays)."""
    xr, yr, hr, sin_r, cos_r, kr, dkr = refs
    d, dp, dpp, s_dot, s_ddot = (np.asarray(z, dtype=float) for z in (d, dp, dpp, s_dot, s_ddot))
    x = xr - d * sin_r
    y = yr + d * cos_r
    q = 1.0 - kr * d
    bad = ~(q >= _Q_MIN)
    q = np.where(bad, 1.0, q)
    r = np.sqrt(q * q + dp * dp)  # q / cos(dtheta)
    cos_t = q / r
    kd = dkr * d + kr * dp
    kappa = ((dpp + kd * dp / q) * cos_t**2 / q + kr) * cos_t / q
    v = s_dot * r
    dth_p = r * kappa - kr  # d(dtheta)/ds
    a = s_ddot * r + s_dot**2 * (r / q) * (dp * dth_p - kd)
    heading = wrap_angle(hr + np.arctan2(dp, q))
    out = [x, y, heading, v, a, kappa]
    if np.any(bad):
        out = [np.where(bad, np.nan, o) for o in out]
    return tuple(out)


# ---------------------------------------------------------------------------------------
# Polynomials


def quintic_coeffs(x0, v0, a0, x1, v1, a1, T) -> tuple[np.ndarray, ...]:
    """Coefficients c0..c5 of x(t) = sum c_k t^k with x, x', x'' = (x0, v0, a0) at 0 and
    (x1, v1, a1) at T (arrays broadcast)."""
    x0, v0, a0, x1, v1, a1, T = (np.asarray(v, dtype=float) for v in (x0, v0, a0, x1, v1, a1, T))
    h = x1 - x0
    c3 = (10 * h - (6 * v0 + 4 * v1) * T - (1.5 * a0 - 0.5 * a1) * T**2) / T**3
    c4 = (-15 * h + (8 * v0 + 7 * v1) * T + (1.5 * a0 - a1) * T**2) / T**4
    c5 = (6 * h - 3 * (v0 + v1) * T - 0.5 * (a0 - a1) * T**2) / T**5
    return x0 + 0 * T, v0 + 0 * T, 0.5 * a0 + 0 * T, c3, c4, c5


def quartic_coeffs(x0, v0, a0, v1, a1, T) -> tuple[np.ndarray, ...]:
    """Coefficients c0..c4 of x(t) with (x, x', x'') = (x0, v0, a0) at 0 and
    (x', x'') = (v1, a1) at T (velocity keeping)."""
    x0, v0, a0, v1, a1, T = (np.asarray(v, dtype=float) for v in (x0, v0, a0, v1, a1, T))
    dv = v1 - v0 - a0 * T
    c4 = ((a1 - a0) * T / 2 - dv) / (2 * T**3)
    c3 = (a1 - a0) / (6 * T) - 2 * c4 * T
    return x0 + 0 * T, v0 + 0 * T, 0.5 * a0 + 0 * T, c3, c4


def _falling(j: int, k: int) -> float:
    """j (j - 1) ... (j - k + 1): the factor of c_j t^(j-k) in the k-th derivative."""
    return float(math.perm(j, k))


def _poly_eval(c: tuple[np.ndarray, ...], t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Value and first three derivatives of polynomials with coefficients c (each (N,)) at
    t (N, T)."""
    n = len(c)
    cs = [np.asarray(ci, dtype=float)[:, None] for ci in c]
    out = []
    for k in range(4):
        if k >= n:
            out.append(np.zeros_like(t))
            continue
        acc = np.full_like(t, 0.0)
        acc += _falling(n - 1, k) * cs[n - 1]
        for j in range(n - 2, k - 1, -1):  # Horner over the (few) coefficients
            acc *= t
            acc += _falling(j, k) * cs[j]
        out.append(acc)
    return tuple(out)


def _lateral_in_s(
    x: np.ndarray,
    run: np.ndarray,
    d0: float,
    dp0: float,
    dpp0: float,
    d_end: np.ndarray,
    min_run: float,
) -> tuple[np.ndarray, ...]:
    """d, d', d'', d''' as functions of the distance x = s - s0 (N, T) for a quintic from
    (d0, dp0, dpp0) to (d_end, 0, 0) over run (N,) m; runs shorter than min_run keep
    the initial offset and slope."""
    hold = ~(run >= min_run)
    L = np.where(hold, 1.0, run)
    c = quintic_coeffs(d0, dp0, dpp0, d_end, 0.0, 0.0, L)
    c = tuple(np.where(hold, 0.0, ci) if k >= 3 else ci for k, ci in enumerate(c))
    upper = np.where(hold, np.inf, L)[:, None]
    xc = np.clip(x, 0.0, upper)
    d, dp, dpp, dppp = _poly_eval(c, xc)
    past = x >= upper
    d = np.where(past, d_end[:, None], d)
    dp = np.where(past, 0.0, dp)
    dpp = np.where(past, 0.0, dpp)
    dppp = np.where(past | (x < 0), 0.0, dppp)
    return d, dp, dpp, dppp


# ---------------------------------------------------------------------------------------
# Sampling


@dataclass(frozen=True, eq=False)
class Candidates:
    """Sampled trajectories with their sample parameters.

    traj: (N, T) Cartesian states with s, d filled. d_end (m), v_end (m/s), t_end (s):
    (N,) sample parameters. s_dot, s_ddot, d_dot, d_ddot: (N, T) Frenet time
    derivatives; jerk_lon, jerk_lat: (N, T) Frenet jerks in m/s^3 (for inspection);
    lat_in_s: (N,) True where d was planned as a function of s (low-speed mode).
    jerk_lon_sq, jerk_lat_sq: (N,) integrals of the squared jerks over the horizon in
    m^2/s^5: exact for polynomials in time, trapezoidal rule on the grid for d(s).
    """

    traj: TrajectoryBatch
    d_end: np.ndarray
    v_end: np.ndarray
    t_end: np.ndarray
    s_dot: np.ndarray
    s_ddot: np.ndarray
    d_dot: np.ndarray
    d_ddot: np.ndarray
    jerk_lon: np.ndarray
    jerk_lat: np.ndarray
    lat_in_s: np.ndarray
    jerk_lon_sq: np.ndarray
    jerk_lat_sq: np.ndarray

    @property
    def n(self) -> int:
        return self.traj.n

    def index_of(self, d_end: float, v_end: float, t_end: float) -> int:
        """Index of the sample closest to the given parameters."""
        err = np.abs(self.d_end - d_end) + np.abs(self.v_end - v_end) + np.abs(self.t_end - t_end)
        return int(np.argmin(err))


def sample(ref: ReferencePath, state: FrenetState, cfg: PlannerConfig) -> Candidates:
    """All candidates of the sampling grid from the current Frenet state."""
    t = cfg.t
    ts, vs, ds = cfg.t_samples, cfg.v_samples, cfg.d_samples
    nt, nv, nd = ts.size, vs.size, ds.size
    n = nt * nv * nd
    k = np.arange(n)
    t_end, v_end, d_end = ts[k // (nv * nd)], vs[(k // nd) % nv], ds[k % nd]

    # Longitudinal quartic, then constant speed: one profile per (t_end, v_end).
    lt, lv = np.repeat(ts, nv), np.tile(vs, nt)
    lrow = k // nd
    tt = np.minimum(t[None, :], lt[:, None])
    after = t[None, :] > lt[:, None]
    cl = quartic_coeffs(state.s, state.s_dot, state.s_ddot, lv, 0.0, lt)
    s, s_dot, s_ddot, jerk_lon = _poly_eval(cl, tt)
    s = s + np.where(after, lv[:, None] * (t[None, :] - lt[:, None]), 0.0)
    s_dot = np.where(after, lv[:, None], s_dot)
    s_ddot = np.where(after, 0.0, s_ddot)
    jerk_lon = np.where(after, 0.0, jerk_lon)
    jerk_lon_sq = _int_sq(cl[3:], lt, first=3)
    run = quartic_end_distance(cl, lt)
    low = s_dot.min(axis=1) < cfg.low_speed
    refs = tuple(z[lrow] for z in _ref_at(ref, s))
    s, s_dot, s_ddot, jerk_lon = s[lrow], s_dot[lrow], s_ddot[lrow], jerk_lon[lrow]
    lat_in_s = low[lrow]

    # Lateral quintic in time: one profile per (t_end, d_end); rows in low-speed mode are
    # overwritten below.
    qt, qd = np.repeat(ts, nd), np.tile(ds, nt)
    c = quintic_coeffs(state.d, state.d_dot, state.d_ddot, qd, 0.0, 0.0, qt)
    qaft = t[None, :] > qt[:, None]
    dq, vq, aq, jq = _poly_eval(c, np.minimum(t[None, :], qt[:, None]))
    dq = np.where(qaft, qd[:, None], dq)
    vq, aq, jq = (np.where(qaft, 0.0, z) for z in (vq, aq, jq))
    qrow = (k // (nv * nd)) * nd + k % nd
    d, d_dot, d_ddot, jerk_lat = dq[qrow], vq[qrow], aq[qrow], jq[qrow]
    jerk_lat_sq = _int_sq(c[3:], qt, first=3)[qrow]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(np.abs(s_dot) > _V_EPS, s_dot, _V_EPS)
    dp = d_dot * inv
    dpp = (d_ddot - dp * s_ddot) * inv**2

    # Lateral quintic in arc length (low speed).
    il = np.flatnonzero(lat_in_s)
    if il.size:
        dp0, dpp0 = state.spatial()
        x = s[il] - state.s
        di, pi, ppi, pppi = _lateral_in_s(
            x, run[lrow[il]], state.d, dp0, dpp0, d_end[il], cfg.min_lateral_run
        )
        sd, sdd, sj = s_dot[il], s_ddot[il], jerk_lon[il]
        d[il], dp[il], dpp[il] = di, pi, ppi
        d_dot[il] = pi * sd
        d_ddot[il] = ppi * sd**2 + pi * sdd
        jerk_lat[il] = pppi * sd**3 + 3 * ppi * sd * sdd + pi * sj
        jerk_lat_sq[il] = (jerk_lat[il] ** 2) @ _trapezoid(t)

    x, y, heading, v, a, kappa = _cartesian(refs, s_dot, s_ddot, d, dp, dpp)
    traj = TrajectoryBatch(t=t, x=x, y=y, heading=heading, v=v, a=a, kappa=kappa, s=s, d=d)
    return Candidates(
        traj=traj,
        d_end=d_end,
        v_end=v_end,
        t_end=t_end,
        s_dot=s_dot,
        s_ddot=s_ddot,
        d_dot=d_dot,
        d_ddot=d_ddot,
        jerk_lon=jerk_lon,
        jerk_lat=jerk_lat,
        lat_in_s=lat_in_s,
        jerk_lon_sq=jerk_lon_sq[lrow],
        jerk_lat_sq=jerk_lat_sq,
    )


def _trapezoid(t: np.ndarray) -> np.ndarray:
    """(T,) trapezoidal-rule weights on the grid t."""
    w = np.zeros(t.size)
    if t.size > 1:
        h = np.diff(t)
        w[:-1] += h / 2
        w[1:] += h / 2
    return w


def _int_sq(c: tuple[np.ndarray, ...], T: np.ndarray, first: int) -> np.ndarray:
    """Integral over [0, T] of the squared jerk of polynomials whose coefficients from
    degree `first` on are c (each (N,))."""
    # jerk = sum_k q_k t^k with q_k = c_{k+3} (k+3)! / k!
    q = [np.asarray(ci) * _falling(k + first, first) for k, ci in enumerate(c)]
    out = np.zeros(np.shape(T))
    for i, qi in enumerate(q):
        for j, qj in enumerate(q):
            out = out + qi * qj * T ** (i + j + 1) / (i + j + 1)
    return out


def quartic_end_distance(c: tuple[np.ndarray, ...], T: np.ndarray) -> np.ndarray:
    """Distance s(T) - s(0) covered by quartics with coefficients c."""
    T = np.asarray(T, dtype=float)
    return c[1] * T + c[2] * T**2 + c[3] * T**3 + c[4] * T**4


def emergency_stop(
    ref: ReferencePath, state: FrenetState, cfg: PlannerConfig, ego: EgoParams
) -> TrajectoryBatch:
    """One trajectory braking at ego.max_decel along the path until standstill.

    The lateral offset stays at the current d; a heading offset to the path is
    straightened out over the stopping distance (a quintic in s back to d, 0, 0).
    """
    t = cfg.t
    v0 = max(state.s_dot, 0.0)
    dec = ego.max_decel
    t_stop = v0 / dec
    tt = np.minimum(t, t_stop)
    s = state.s + v0 * tt - 0.5 * dec * tt**2
    s_dot = np.maximum(v0 - dec * tt, 0.0)
    s_ddot = np.where(t < t_stop, -dec, 0.0)
    run = np.array([v0**2 / (2 * dec)])
    dp0, dpp0 = state.spatial()
    d, dp, dpp, _ = _lateral_in_s(
        (s - state.s)[None], run, state.d, dp0, dpp0, np.array([state.d]), cfg.min_lateral_run
    )
    x, y, heading, v, a, kappa = frenet_to_cartesian(
        ref, s[None], s_dot[None], s_ddot[None], d, dp, dpp
    )
    return TrajectoryBatch(t=t, x=x, y=y, heading=heading, v=v, a=a, kappa=kappa, s=s[None], d=d)


# ---------------------------------------------------------------------------------------
# Feasibility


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


def feasibility(c: Candidates | TrajectoryBatch, ego: EgoParams, cfg: PlannerConfig) -> Feasibility:
    """Kinematic feasibility of every candidate."""
    tr = c.traj if isinstance(c, Candidates) else c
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


# ---------------------------------------------------------------------------------------
# Obstacles: overlap, collision probability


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
        from .metrics.gauss import CLIP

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
    if keep.all():
        return obstacles
    i = np.flatnonzero(keep)
    o = obstacles
    return PhantomPredictions(
        t=o.t, agent=o.agent[i], spawn=o.spawn[i], kind=o.kind[i], length=o.length[i],
        width=o.width[i], x=o.x[i], y=o.y[i], heading=o.heading[i], v=o.v[i], cov=o.cov[i],
        occ_length=o.occ_length[i], occ_width=o.occ_width[i],
        route=tuple(o.route[j] for j in i),
    )  # fmt: skip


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


# ---------------------------------------------------------------------------------------
# Costs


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
    raw = {
        "jerk_lat": c.jerk_lat_sq,
        "jerk_lon": c.jerk_lon_sq,
        "distance_ref": np.sum(tr.d**2, axis=1),
        "velocity": np.sum((tr.v - cfg.desired_speed) ** 2, axis=1),
    }
    if obstacles is None or obstacles.n == 0:
        raw["distance_obstacles"] = np.zeros(tr.n)
        raw["collision_prob"] = np.zeros(tr.n)
    else:
        _check_grid(tr, obstacles)
        dx = obstacles.x[None] - tr.x[:, None]
        dy = obstacles.y[None] - tr.y[:, None]
        dx *= dx
        dy *= dy
        dx += dy
        np.sqrt(dx, out=dx)
        dx *= -1.0 / cfg.obstacle_scale
        near = np.exp(dx, out=dx)
        near[np.isnan(near)] = 0.0  # steps at which an obstacle is absent
        raw["distance_obstacles"] = near.sum(axis=(1, 2))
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


# ---------------------------------------------------------------------------------------
# The funnel


@dataclass(frozen=True, eq=False)
class Choice:
    """Outcome of the funnel.

    index: chosen candidate, or -1 when an emergency stop is needed (emergency=True);
    fallback: no candidate passed every stage (braking candidate or emergency stop);
    rank: (N,) position of each candidate in the cost order among the feasible ones
    (0 = cheapest), -1 for infeasible ones; reason: one line for the log and the UI.
    """

    index: int
    fallback: bool
    rank: np.ndarray = field(repr=False)
    reason: str
    emergency: bool = False

    @property
    def order(self) -> np.ndarray:
        """Feasible candidate indices, cheapest first."""
        feas = np.flatnonzero(self.rank >= 0)
        return feas[np.argsort(self.rank[feas])]


def choose(
    feasible: np.ndarray,
    cost: np.ndarray,
    collision_free: np.ndarray,
    valid: np.ndarray | None = None,
    end_speed: np.ndarray | None = None,
) -> Choice:
    """The evaluation funnel: feasible -> ranked by cost -> collision-free -> valid.

    valid None means the occlusion module is off. If nothing passes, the braking
    fallback is the feasible, collision-free candidate with the lowest `end_speed` (ties
    by cost; without end_speed simply the cheapest of them); if there is none, index is
    -1 and emergency is True: the caller appends `emergency_stop(...)`.
    """
    feasible = np.asarray(feasible, dtype=bool)
    n = feasible.shape[0]
    free = np.asarray(collision_free, dtype=bool)
    cost = np.asarray(cost, dtype=float)
    if cost.shape != (n,) or free.shape != (n,):
        raise ValueError(f"choose: feasible, cost and collision_free must all be ({n},)")
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != (n,):
            raise ValueError(f"choose: valid must be ({n},), got {valid.shape}")
    cost = np.where(np.isfinite(cost), cost, np.inf)
    feas_idx = np.flatnonzero(feasible)
    order = feas_idx[np.argsort(cost[feas_idx], kind="stable")]
    rank = np.full(n, -1, dtype=np.int64)
    rank[order] = np.arange(order.size)
    passed = free[order] if valid is None else free[order] & valid[order]
    stage = "collision-free" if valid is None else "valid"
    if np.any(passed):
        i = int(order[np.argmax(passed)])
        return Choice(
            i, False, rank, f"cheapest {stage} candidate (rank {rank[i]} of {order.size} feasible)"
        )
    brake = order[free[order]]
    if brake.size:
        if end_speed is not None:
            es = np.asarray(end_speed, dtype=float)[brake]
            i = int(brake[np.lexsort((rank[brake], es))[0]])
            how = f"lowest end speed {float(np.asarray(end_speed)[i]):.2f} m/s"
        else:
            i = int(brake[0])
            how = "cheapest"
        why = "no feasible candidate" if order.size == 0 else f"no {stage} candidate"
        return Choice(i, True, rank, f"{why}: braking fallback ({how}, rank {rank[i]})")
    why = "no feasible candidate" if order.size == 0 else "no feasible collision-free candidate"
    return Choice(-1, True, rank, f"{why}: emergency stop", emergency=True)


@dataclass(frozen=True, eq=False)
class Plan:
    """Everything one planning call produced. timings: ms per stage (sample,
    feasibility, costs, collision, judge, choose, total)."""

    state: FrenetState
    candidates: Candidates
    feasibility: Feasibility
    costs: Costs
    collision_free: np.ndarray
    valid: np.ndarray | None
    choice: Choice
    emergency: TrajectoryBatch | None
    timings: dict[str, float]

    @property
    def trajectory(self) -> TrajectoryBatch:
        """The chosen trajectory as a batch of one."""
        if self.choice.emergency:
            assert self.emergency is not None
            return self.emergency
        return self.candidates.traj.take([self.choice.index])

    @property
    def batch(self) -> TrajectoryBatch:
        """All candidates, with the emergency stop appended as the last one if needed."""
        tr = self.candidates.traj
        if self.emergency is None:
            return tr
        e = self.emergency
        return TrajectoryBatch(
            t=tr.t,
            **{
                k: np.concatenate([getattr(tr, k), getattr(e, k)])
                for k in ("x", "y", "heading", "v", "a", "kappa", "s", "d")
            },
        )

    @property
    def chosen_index(self) -> int:
        """Index of the chosen trajectory in `batch`."""
        return self.candidates.n if self.choice.emergency else self.choice.index


def plan(
    ref: ReferencePath,
    state: FrenetState | EgoState,
    ego: EgoParams,
    cfg: PlannerConfig | None = None,
    obstacles: PhantomPredictions | None = None,
    judge: Callable[[TrajectoryBatch], np.ndarray | None] | None = None,
) -> Plan:
    """Sample -> feasibility -> costs -> collision check -> judge -> choose.

    state: Frenet state, or a Cartesian one (converted with zero path curvature).
    obstacles: detected obstacles' predictions on the planner's grid. judge: called with
    all candidates, returns the occlusion-valid mask (N,) or None (module off).
    """
    cfg = cfg or PlannerConfig()
    if isinstance(state, EgoState):
        state = frenet_state(ref, state)
    tm: dict[str, float] = {}
    t_all = t0 = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal t0
        t1 = time.perf_counter()
        tm[name] = (t1 - t0) * 1e3
        t0 = t1

    cand = sample(ref, state, cfg)
    lap("sample")
    feas = feasibility(cand, ego, cfg)
    lap("feasibility")
    cst = costs(cand, cfg, obstacles, ego)
    lap("costs")
    free = collision_free(cand, obstacles, ego)
    lap("collision")
    valid = None
    if judge is not None:
        out = judge(cand.traj)
        valid = None if out is None else np.asarray(out, dtype=bool)
    lap("judge")
    choice = choose(feas.ok, cst.total, free, valid, end_speed=cand.v_end)
    stop = emergency_stop(ref, state, cfg, ego) if choice.emergency else None
    lap("choose")
    tm["total"] = (time.perf_counter() - t_all) * 1e3
    return Plan(state, cand, feas, cst, free, valid, choice, stop, tm)
