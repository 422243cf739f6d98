"""The Frenet frame of the reference path: Frenet states and the exact transformation to
Cartesian states and back (Werling et al. 2010).

Cartesian states (x, y, heading, v, a, curvature) follow exactly from the Frenet states
with the reference path's heading, kappa and dkappa (the standard Frenet-to-Cartesian
transformation). x, y are the centre of the ego rectangle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import frenet_kernels
from ..metrics import _jit
from ..route import ReferencePath, _writable
from ..shapes import wrap_angle
from ..types import EgoState

_V_EPS = 1e-3  # m/s: below this, time derivatives carry no spatial information
_Q_MIN = 0.05  # smallest 1 - kappa_ref * d accepted (closer to the curvature centre: NaN)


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
    refs = _ref_at(ref, s)
    states = (s_dot, s_ddot, d, d_prime, d_pprime)
    if np.ndim(s) == 2 and all(np.shape(z) == np.shape(s) for z in states):
        return _cartesian_rows(refs, np.arange(np.shape(s)[0]), *states)
    return _cartesian(refs, *states)


def _ref_at(ref: ReferencePath, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x, y, heading, sin, cos, kappa, dkappa) of the reference path at s; compiled
    (core.frenet_kernels.ref_at_kernel) for (R, T) arrays, the same values."""
    s = np.asarray(s, dtype=np.float64)
    if s.ndim == 2 and _jit.enabled():
        out = frenet_kernels.ref_at_kernel(
            *ref._kernel_path[:4], *ref._kernel_curvature, _writable(s)
        )
        return tuple(out)
    xr, yr, hr, kr, dkr = ref.sample(s)
    return xr, yr, hr, np.sin(hr), np.cos(hr), kr, dkr


def _cartesian_rows(refs, rows: np.ndarray, s_dot, s_ddot, d, dp, dpp) -> tuple[np.ndarray, ...]:
    """_cartesian for states (N, T) whose row i lies on row rows[i] of the reference as
    `_ref_at` sampled it (R, T): compiled, or the twin on the expanded reference."""
    if not _jit.enabled():
        return _cartesian(tuple(z[rows] for z in refs), s_dot, s_ddot, d, dp, dpp)
    st = (_writable(z) for z in (s_dot, s_ddot, d, dp, dpp))
    rf = (_writable(z) for z in refs)
    out = frenet_kernels.cartesian_kernel(_writable_int(rows), *rf, *st, _Q_MIN)
    return tuple(out)


def _writable_int(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.int64)
    return a if a.flags.writeable else a.copy()


def _cartesian(refs, s_dot, s_ddot, d, dp, dpp) -> tuple[np.ndarray, ...]:
    """Werling's Frenet-to-Cartesian transformation with the reference sampled as
    `_ref_at` returns it (broadcasting against the state arrays); the numpy twin of
    core.frenet_kernels.cartesian_kernel."""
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
