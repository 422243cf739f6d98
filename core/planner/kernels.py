"""Compiled kernels of the funnel's feasibility check and cost terms, beside their numpy
twins (`checks.feasibility_numpy`, `costs.state_costs_numpy`), which stay the oracles of
their tests and run when compiled kernels are switched off (core.metrics._jit).

Both walk the (N, T) candidate arrays once per row with the twins' arithmetic; the row sums
repeat numpy's pairwise summation (8 interleaved partial sums per block of up to 128), so
the costs come out bit for bit as numpy's.
"""

from __future__ import annotations

import math

import numpy as np

from ..metrics import _jit


@_jit.jit(error_model="numpy")
def _block_sum(a, lo, n):
    """numpy's pairwise sum of a block of n <= 128 values a[lo : lo + n]: sequential below
    8, else 8 interleaved partial sums combined as a tree, then the remainder."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    top = n - n % 8
    while i < top:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(top, n):
        res += a[lo + i]
    return res


@_jit.jit(error_model="numpy")
def _pairwise_sum(a, lo, n):
    """numpy's pairwise sum of a[lo : lo + n] (np.add.reduce over a contiguous run): runs
    longer than 128 split in two (the first part a multiple of 8 long), each summed so,
    and added; evaluated with an explicit stack, left before right."""
    if n <= 128:
        return _block_sum(a, lo, n)
    todo = np.empty((64, 3), dtype=np.int64)  # (start, length, 1 = add the two results)
    vals = np.empty(64)
    top, nv = 1, 0
    todo[0, 0], todo[0, 1], todo[0, 2] = lo, n, 0
    while top:
        top -= 1
        s0, m, combine = todo[top, 0], todo[top, 1], todo[top, 2]
        if combine:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
        elif m <= 128:
            vals[nv] = _block_sum(a, s0, m)
            nv += 1
        else:
            half = m // 2
            half -= half % 8
            todo[top, 0], todo[top, 1], todo[top, 2] = s0, m, 1
            todo[top + 1, 0], todo[top + 1, 1], todo[top + 1, 2] = s0 + half, m - half, 0
            todo[top + 2, 0], todo[top + 2, 1], todo[top + 2, 2] = s0, half, 0
            top += 3
    return vals[0]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _feasibility_example() -> tuple:
    z = _readonly(np.zeros((1, 3)))  # trajectories' arrays are read-only
    return z, z, z, z, z, z, 0.1, np.ones(8), 1e-9


@_jit.jit(example=_feasibility_example, error_model="numpy")
def feasibility_kernel(x, y, heading, v, a, kappa, dt, limits, tol):
    """(7, N) pass masks of checks.Feasibility (finite, accel, speed, curvature,
    curvature_rate, yaw_rate, lat_accel) over the planned steps t > 0 (finite over all).
    limits: max_decel, max_accel, speed_tolerance, max_speed, max_curvature,
    max_curvature_rate, max_yaw_rate, max_lat_accel."""
    n, steps = x.shape
    out = np.ones((7, n), dtype=np.bool_)
    max_decel, max_accel, v_tol, max_speed = limits[0], limits[1], limits[2], limits[3]
    max_k, max_kr, max_yaw, max_lat = limits[4], limits[5], limits[6], limits[7]
    for i in range(n):
        for t in range(steps):
            for arr in (x, y, heading, v, a, kappa):
                if not math.isfinite(arr[i, t]):
                    out[0, i] = False
            if t == 0:
                continue
            ai, vi, ki = a[i, t], v[i, t], kappa[i, t]
            if not (ai >= -max_decel - tol and ai <= max_accel + tol):
                out[1, i] = False
            if not (vi >= -v_tol and vi <= max_speed + tol):
                out[2, i] = False
            if not abs(ki) <= max_k + tol:
                out[3, i] = False
            if not abs(kappa[i, t] - kappa[i, t - 1]) / dt <= max_kr + tol:
                out[4, i] = False
            if not abs(vi * ki) <= max_yaw + tol:
                out[5, i] = False
            if not abs(vi * vi * ki) <= max_lat + tol:
                out[6, i] = False
    return out


def _costs_example() -> tuple:
    z = _readonly(np.zeros((1, 3)))  # trajectories' and predictions' arrays are read-only
    return z, z, z, z, 10.0, z, z, 1.0


@_jit.jit(example=_costs_example, error_model="numpy")
def state_costs_kernel(x, y, d, v, desired, ox, oy, scale):
    """(3, N) unweighted cost terms of costs.costs: distance_ref (sum of d^2), velocity
    (sum of (v - desired)^2) and distance_obstacles (sum over obstacles (K, T) and steps
    of exp(-r / scale), r the centre distance; steps where an obstacle is absent (NaN)
    count 0), with numpy's pairwise row sums."""
    n, steps = x.shape
    k = ox.shape[0]
    out = np.empty((3, n))
    row = np.empty(steps)
    near = np.empty(k * steps)
    inv = -1.0 / scale
    for i in range(n):
        for t in range(steps):
            row[t] = d[i, t] * d[i, t]
        out[0, i] = _pairwise_sum(row, 0, steps)
        for t in range(steps):
            e = v[i, t] - desired
            row[t] = e * e
        out[1, i] = _pairwise_sum(row, 0, steps)
        for j in range(k):
            for t in range(steps):
                dx = ox[j, t] - x[i, t]
                dy = oy[j, t] - y[i, t]
                e = math.exp(math.sqrt(dx * dx + dy * dy) * inv)
                near[j * steps + t] = 0.0 if math.isnan(e) else e
        out[2, i] = _pairwise_sum(near, 0, k * steps)
    return out


def _poly_example() -> tuple:
    return np.zeros((6, 1)), np.zeros((1, 3)), np.ones((4, 6))


@_jit.jit(example=_poly_example, error_model="numpy")
def poly_eval_kernel(coef, t, falling):
    """polynomials._poly_eval: value and first three derivatives (4, N, T) of the
    polynomials sum_j coef[j, i] t^j at t (N, T), Horner's scheme as the twin (falling[k, j]
    the factor of coef_j in the k-th derivative)."""
    n = coef.shape[0]
    rows, steps = t.shape
    out = np.zeros((4, rows, steps))
    for k in range(min(4, n)):
        for i in range(rows):
            top = falling[k, n - 1] * coef[n - 1, i]
            for s in range(steps):
                acc = 0.0 + top
                x = t[i, s]
                for j in range(n - 2, k - 1, -1):
                    acc = acc * x
                    acc = acc + falling[k, j] * coef[j, i]
                out[k, i, s] = acc
    return out
