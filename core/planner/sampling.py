"""Sampling the candidate trajectories, and the emergency stop.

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

Grid of samples: see `config`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conflict import ConflictZones
from ..route import ReferencePath
from ..types import Batched, EgoParams, PhantomPredictions, TrajectoryBatch
from .config import PlannerConfig
from .frenet import _V_EPS, FrenetState, _cartesian_rows, _ref_at, frenet_to_cartesian
from .polynomials import (
    _int_sq,
    _lateral_in_s,
    _poly_eval,
    _trapezoid,
    quartic_coeffs,
    quartic_end_distance,
    quintic_coeffs,
)


@dataclass(frozen=True, eq=False)
class Candidates(Batched):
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


def sample(
    ref: ReferencePath,
    state: FrenetState,
    cfg: PlannerConfig,
    lateral: np.ndarray | None = None,
) -> Candidates:
    """All candidates of the sampling grid from the current Frenet state. lateral: end
    offsets (m) to sample instead of the configured ones (e.g. with the centres of
    neighbouring lanes added); end velocities follow the ego's speed (`velocities_from`)."""
    t = cfg.t
    ts, vs = cfg.t_samples, cfg.velocities_from(state.s_dot)
    ds = cfg.d_samples if lateral is None else np.asarray(lateral, dtype=np.float64)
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
    refs = _ref_at(ref, s)  # (nt * nv, T); candidate i lies on row lrow[i]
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

    x, y, heading, v, a, kappa = _cartesian_rows(refs, lrow, s_dot, s_ddot, d, dp, dpp)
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


def stop_candidates(
    ref: ReferencePath,
    state: FrenetState,
    cfg: PlannerConfig,
    s_stop: float,
    lateral: np.ndarray,
    max_decel: float,
    stretch: tuple[float, ...] = (1.0, 0.8, 1.25),
) -> Candidates | None:
    """Candidates that come to rest exactly at arc length s_stop (in front of an obstacle):
    a quintic s(t) from the current (s, s_dot, s_ddot) to (s_stop, 0, 0), over the time a
    constant deceleration would take times each `stretch` factor, with the lateral
    offsets `lateral` reached over the stopping distance (d as a function of s). They
    exist at any speed, where the grid's stop samples (which stop after v0 t_end / 2)
    would all stop too late or too hard. None when s_stop is not ahead or too near to
    stop at even at max_decel (the feasibility check samples the grid points only, so a
    stop within a step or two would slip through it unseen); stretch factors that leave
    fewer than MIN_STOP_STEPS planning steps, or ask more than max_decel on average, are
    dropped (the grid-point check then sees the quintic's peak)."""
    t = cfg.t
    v0 = max(state.s_dot, 0.0)
    dist = s_stop - state.s
    if dist <= 0.05 or v0 <= 0.05 or v0 * v0 / (2.0 * dist) > max_decel:
        return None
    t_const = 2.0 * dist / v0
    ts = np.array(stretch) * t_const
    ts = ts[(ts >= MIN_STOP_STEPS * cfg.dt) & (v0 / ts <= max_decel + 1e-9)]
    if ts.size == 0:
        return None
    ds = np.asarray(lateral, dtype=np.float64)
    nt, nd = ts.size, ds.size
    k = np.arange(nt * nd)
    t_end, d_end = ts[k // nd], ds[k % nd]
    c = quintic_coeffs(state.s, state.s_dot, state.s_ddot, s_stop, 0.0, 0.0, ts)
    tt = np.minimum(t[None, :], ts[:, None])
    s, s_dot, s_ddot, jerk_lon = _poly_eval(c, tt)
    after = t[None, :] > ts[:, None]
    s = np.where(after, s_stop, s)
    s_dot, s_ddot, jerk_lon = (np.where(after, 0.0, z) for z in (s_dot, s_ddot, jerk_lon))
    jerk_lon_sq = _int_sq(c[3:], ts, first=3)
    row = k // nd
    s, s_dot, s_ddot, jerk_lon = s[row], s_dot[row], s_ddot[row], jerk_lon[row]
    dp0, dpp0 = state.spatial()
    d, dp, dpp, dppp = _lateral_in_s(
        s - state.s, np.full(k.size, dist), state.d, dp0, dpp0, d_end, cfg.min_lateral_run
    )
    d_dot = dp * s_dot
    d_ddot = dpp * s_dot**2 + dp * s_ddot
    jerk_lat = dppp * s_dot**3 + 3 * dpp * s_dot * s_ddot + dp * jerk_lon
    x, y, heading, v, a, kappa = frenet_to_cartesian(ref, s, s_dot, s_ddot, d, dp, dpp)
    traj = TrajectoryBatch(t=t, x=x, y=y, heading=heading, v=v, a=a, kappa=kappa, s=s, d=d)
    return Candidates(
        traj=traj,
        d_end=d_end,
        v_end=np.zeros(k.size),
        t_end=t_end,
        s_dot=s_dot,
        s_ddot=s_ddot,
        d_dot=d_dot,
        d_ddot=d_ddot,
        jerk_lon=jerk_lon,
        jerk_lat=jerk_lat,
        lat_in_s=np.ones(k.size, dtype=bool),
        jerk_lon_sq=jerk_lon_sq[row],
        jerk_lat_sq=(jerk_lat**2) @ _trapezoid(t),
    )


MIN_STOP_STEPS = 3  # a stop-before-obstacle candidate spans at least this many steps


def stop_point(
    ref: ReferencePath,
    state: FrenetState,
    obstacles: PhantomPredictions | None,
    ego: EgoParams,
    gap: float = 1.0,
) -> float | None:
    """Where to stop in front of the nearest detected obstacle ahead in the ego's corridor
    (its predicted position at the end of the horizon, so a slower car ahead counts where
    it will be): its rear minus half the ego's length and a gap; None if nothing is
    ahead."""
    if obstacles is None or obstacles.n == 0:
        return None
    x, y = obstacles.x[:, -1], obstacles.y[:, -1]
    ok = np.isfinite(x) & np.isfinite(y)
    half = 0.5 * np.hypot(obstacles.length, obstacles.width)
    return _first_ahead(ref, state, x[ok], y[ok], half[ok], ego, gap)


def stop_before_zones(
    ref: ReferencePath,
    state: FrenetState,
    zones: ConflictZones | None,
    ego: EgoParams,
    gap: float = 1.0,
) -> float | None:
    """Where to stop in front of the first conflict zone ahead in the ego's corridor (where
    a road user's predicted path crosses it): the zone's near edge minus half the ego's
    length and a gap; None if no zone lies ahead."""
    if zones is None or zones.n == 0:
        return None
    half = 0.5 * np.hypot(zones.length, zones.width)
    return _first_ahead(ref, state, zones.x, zones.y, half, ego, gap)


def _first_ahead(ref, state, x, y, half, ego: EgoParams, gap: float) -> float | None:
    """The stop point before the nearest of some footprints (centres x, y, half diagonals
    half) that lie ahead of the ego within its corridor, or None."""
    if x.size == 0:
        return None
    s, d, inside = ref.to_frenet(np.column_stack([x, y]))
    ahead = inside & (s - half > state.s) & (np.abs(d - state.d) < 0.5 * ego.width + half)
    if not ahead.any():
        return None
    return float(np.min(s[ahead] - half[ahead]) - 0.5 * ego.length - gap)
