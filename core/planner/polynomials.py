"""Polynomials of the Frenet samples: quintic and quartic boundary-value coefficients, their
evaluation with derivatives, the lateral quintic in arc length, and jerk integrals."""

from __future__ import annotations

import math

import numpy as np

from ..metrics import _jit
from . import kernels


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
    t (N, T): compiled (planner.kernels.poly_eval_kernel), or `_poly_eval_numpy`."""
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 2 or not _jit.enabled():
        return _poly_eval_numpy(c, t)
    coef = np.empty((len(c), t.shape[0]))
    for k, ci in enumerate(c):
        coef[k] = ci
    tt = t if t.flags.c_contiguous and t.flags.writeable else np.array(t)
    return tuple(kernels.poly_eval_kernel(coef, tt, _FALLING[len(c)]))


def _poly_eval_numpy(c: tuple[np.ndarray, ...], t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Twin of kernels.poly_eval_kernel: Horner over the coefficients, per derivative."""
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


# _FALLING[n][k, j]: the factor of c_j t^(j-k) in the k-th derivative of a polynomial of
# n coefficients
_FALLING = {
    n: np.array([[_falling(j, k) for j in range(n)] for k in range(4)]) for n in range(1, 7)
}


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
