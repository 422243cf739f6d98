"""Compiled kernels of the reference path's Frenet frame, beside their numpy twins.

`project_kernel` is `ReferencePath.to_frenet` (nearest-segment search over bounding discs
of segment blocks, then Newton refinement) and `refine_kernel` its refinement alone; both
repeat the twins' arithmetic in the same order (numpy's interpolation formula included),
so they return the same bits. The twins (`ReferencePath.to_frenet_numpy`,
`ReferencePath.refine_numpy`) are the oracles of the kernels' tests and run when compiled
kernels are switched off (`OCCLUSCOPE_NO_JIT`, see core.metrics._jit).

A planning step projects a few points a dozen times; numpy's per-call overhead made that
about a tenth of the step.
"""

from __future__ import annotations

import math

import numpy as np

from .metrics import _jit


@_jit.jit(error_model="numpy")
def _index(x, xp):
    """The interval of xp (increasing) that np.interp uses for x: j with xp[j] <= x <
    xp[j + 1], -1 below xp[0], len(xp) - 1 at or above its end (and for NaN)."""
    if math.isnan(x):
        return xp.shape[0] - 1
    return np.searchsorted(xp, x, side="right") - 1


@_jit.jit(error_model="numpy")
def _interp_at(j, x, xp, fp):
    """np.interp(x, xp, fp) in the interval j = _index(x, xp): numpy's formula."""
    if math.isnan(x):
        return x
    n = xp.shape[0]
    if j >= n - 1:
        return fp[n - 1]
    if j < 0:
        return fp[0]
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if math.isnan(out):
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(out) and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


@_jit.jit(error_model="numpy")
def _clip(v, lo, hi):
    """np.clip for one value (NaN stays NaN)."""
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


def _refine_example() -> tuple:
    s = np.arange(4.0)
    xy = np.column_stack([s, np.zeros(4)])
    return xy[:, 0].copy(), xy[:, 1].copy(), np.zeros(4), s, np.zeros(3), xy[:2], s[:2], 4


@_jit.jit(example=_refine_example, error_model="numpy")
def refine_kernel(vx, vy, hu, sv, rate, p, s0, iters):
    """ReferencePath.refine: Newton steps on (p - c(s)) . t(s) = 0 for the points p (K, 2)
    from arc lengths s0 (K,), all points together until every one has converged (as the
    twin); the path's vertices vx, vy, unwrapped heading hu at arc lengths sv, heading rate
    per segment `rate`. Returns (s, d)."""
    k = p.shape[0]
    s = s0.copy()
    along = np.empty(k)
    dd = np.empty(k)
    lo, hi = sv[0], sv[-1]
    last = rate.shape[0] - 1
    for _ in range(iters):
        done = True
        for i in range(k):
            j = _index(s[i], sv)
            x = _interp_at(j, s[i], sv, vx)
            y = _interp_at(j, s[i], sv, vy)
            h = _interp_at(j, s[i], sv, hu)
            c, sn = math.cos(h), math.sin(h)
            rx, ry = p[i, 0] - x, p[i, 1] - y
            along[i] = rx * c + ry * sn
            dd[i] = ry * c - rx * sn
            if not abs(along[i]) < 1e-12:
                done = False
        if done:
            break
        for i in range(k):
            j = np.searchsorted(sv, s[i], side="right") - 1
            j = min(max(j, 0), last)
            q = 1.0 - rate[j] * dd[i]
            if q < 0.1:
                q = 0.1
            s[i] = _clip(s[i] + along[i] / q, lo, hi)
    d = np.empty(k)
    for i in range(k):
        j = _index(s[i], sv)
        x = _interp_at(j, s[i], sv, vx)
        y = _interp_at(j, s[i], sv, vy)
        h = _interp_at(j, s[i], sv, hu)
        d[i] = (p[i, 1] - y) * math.cos(h) - (p[i, 0] - x) * math.sin(h)
    return s, d


def _project_example() -> tuple:
    vx, vy, hu, sv, rate, p, _, _ = _refine_example()
    seg = (vx[:-1], vy[:-1], np.diff(vx), np.diff(vy), np.ones(3), np.ones(3))
    blocks = (np.ones(1), np.zeros(1), np.full(1, 2.0), np.zeros(1, np.int64), np.full(1, 3))
    return (vx, vy, hu, sv, rate, *(np.ascontiguousarray(a) for a in seg), *blocks, p)


@_jit.jit(example=_project_example, error_model="numpy")
def project_kernel(vx, vy, hu, sv, rate, ax, ay, abx, aby, inv_ab2, seglen, bcx, bcy, brad,
                   bstart, bcount, p):  # fmt: skip
    """ReferencePath.to_frenet without max_distance: (s, d, inside) of the points p (K, 2).
    Per point the blocks of segments whose bounding disc may hold the nearest point, the
    first segment of smallest distance among theirs, its foot; then the Newton refinement
    of the inside points, jointly."""
    k = p.shape[0]
    last = ax.shape[0] - 1
    nb = bcx.shape[0]
    s_out = np.empty(k)
    d_out = np.empty(k)
    inside = np.empty(k, dtype=np.bool_)
    db = np.empty(nb)
    for i in range(k):
        px, py = p[i, 0], p[i, 1]
        ub = np.inf
        for b in range(nb):
            dbx = px - bcx[b]
            dby = py - bcy[b]
            db[b] = math.sqrt(dbx * dbx + dby * dby)
            u = db[b] + brad[b]
            if u < ub:
                ub = u
        bound = ub + 1e-6 * (1.0 + ub)
        jb, best = 0, np.inf
        for b in range(nb):
            if not db[b] - brad[b] <= bound:
                continue
            for j in range(bstart[b], bstart[b] + bcount[b]):
                apx = px - ax[j]
                apy = py - ay[j]
                u = (apx * abx[j] + apy * aby[j]) * inv_ab2[j]
                uc = _clip(u, 0.0, 1.0)
                fx = apx - uc * abx[j]
                fy = apy - uc * aby[j]
                dist2 = fx * fx + fy * fy
                if dist2 < best:
                    best, jb = dist2, j
        apx = px - ax[jb]
        apy = py - ay[jb]
        uj = (apx * abx[jb] + apy * aby[jb]) * inv_ab2[jb]
        ucj = _clip(uj, 0.0, 1.0)
        fx = apx - ucj * abx[jb]
        fy = apy - ucj * aby[jb]
        cross = abx[jb] * apy - aby[jb] * apx
        s_out[i] = sv[jb] + ucj * seglen[jb]
        d_out[i] = np.sign(cross) * math.sqrt(fx * fx + fy * fy)
        inside[i] = not ((jb == 0 and uj < 0) or (jb == last and uj > 1))
    m = np.flatnonzero(inside)
    if m.size:
        s_m, d_m = refine_kernel(vx, vy, hu, sv, rate, p[m], s_out[m], 4)
        s_out[m] = s_m
        d_out[m] = d_m
    return s_out, d_out, inside


# --------------------------------------------------------------- Frenet to Cartesian


def _ref_at_example() -> tuple:
    vx, vy, hu, sv, _, _, _, _ = _refine_example()
    return vx, vy, hu, sv, np.zeros(4), np.zeros(4), np.zeros((2, 3))


@_jit.jit(example=_ref_at_example, error_model="numpy")
def ref_at_kernel(vx, vy, hu, sv, kappa, dkappa, s):
    """planner.frenet._ref_at: (x, y, heading, sin, cos, kappa, dkappa) of the path at the
    arc lengths s (R, T), extended along the end tangents beyond its ends (as
    ReferencePath.sample, whose arithmetic it repeats)."""
    rows, steps = s.shape
    out = np.empty((7, rows, steps))
    lo, hi = sv[0], sv[-1]
    for i in range(rows):
        for t in range(steps):
            si = s[i, t]
            sc = _clip(si, lo, hi)
            j = _index(sc, sv)
            x = _interp_at(j, sc, sv, vx)
            y = _interp_at(j, sc, sv, vy)
            h = _interp_at(j, sc, sv, hu)
            over = si - sc
            x = x + over * math.cos(h)
            y = y + over * math.sin(h)
            hw = (h + np.pi) % (2 * np.pi) - np.pi
            out[0, i, t] = x
            out[1, i, t] = y
            out[2, i, t] = hw
            out[3, i, t] = math.sin(hw)
            out[4, i, t] = math.cos(hw)
            out[5, i, t] = _interp_at(j, sc, sv, kappa)
            out[6, i, t] = _interp_at(j, sc, sv, dkappa)
    return out


def _cartesian_example() -> tuple:
    ref = np.zeros((1, 3))
    st = np.zeros((2, 3))
    return (np.zeros(2, np.int64), ref, ref, ref, ref, ref + 1.0, ref, ref,
            st, st, st, st, st, 0.05)  # fmt: skip


@_jit.jit(example=_cartesian_example, error_model="numpy")
def cartesian_kernel(rows, xr, yr, hr, sin_r, cos_r, kr, dkr, s_dot, s_ddot, d, dp, dpp, q_min):
    """planner.frenet._cartesian (Werling's transformation) for states (N, T) whose row i
    lies on the reference sampled in row rows[i] of xr .. dkr (R, T); the same arithmetic.
    (x, y, heading, v, a, kappa) stacked as (6, N, T); NaN where 1 - kappa_ref d < q_min."""
    n, steps = d.shape
    out = np.empty((6, n, steps))
    for i in range(n):
        j = rows[i]
        for t in range(steps):
            di, dpi, dppi = d[i, t], dp[i, t], dpp[i, t]
            sd, sdd = s_dot[i, t], s_ddot[i, t]
            k, dk = kr[j, t], dkr[j, t]
            q = 1.0 - k * di
            if not q >= q_min:
                for f in range(6):
                    out[f, i, t] = np.nan
                continue
            r = math.sqrt(q * q + dpi * dpi)
            cos_t = q / r
            kd = dk * di + k * dpi
            kappa = ((dppi + kd * dpi / q) * (cos_t * cos_t) / q + k) * cos_t / q
            dth_p = r * kappa - k
            out[0, i, t] = xr[j, t] - di * sin_r[j, t]
            out[1, i, t] = yr[j, t] + di * cos_r[j, t]
            out[2, i, t] = (hr[j, t] + math.atan2(dpi, q) + np.pi) % (2 * np.pi) - np.pi
            out[3, i, t] = sd * r
            out[4, i, t] = sdd * r + (sd * sd) * (r / q) * (dpi * dth_p - kd)
            out[5, i, t] = kappa
    return out


# ------------------------------------------------------------- obstacles' recorded motion


def _states_over_example() -> tuple:
    one = np.ones(1, np.int64)
    return np.zeros((1, 5)), one * 0, one, np.zeros(1), np.zeros(1, bool), one * 0, np.zeros(3)


@_jit.jit(example=_states_over_example, error_model="numpy")
def states_over_kernel(table, first, counts, t0, static, which, k):
    """world.Obstacle.states_over for the obstacles `which` (rows of first, counts, t0,
    static; their states are table[first : first + counts]) at the fractional steps k (T,):
    (len(which), T, 5), the same arithmetic."""
    steps = k.shape[0]
    out = np.empty((which.shape[0], steps, 5))
    for q in range(which.shape[0]):
        o = which[q]
        n = counts[o]
        base = first[o]
        for t in range(steps):
            rel = k[t] - t0[o]
            lo = np.floor(rel + 1e-9)
            frac = rel - lo
            if frac < 1e-9:
                frac = 0.0
            i0 = int(min(max(lo, 0.0), n - 1.0))
            i1 = min(i0 + 1, n - 1)
            for c in range(5):
                a = table[base + i0, c]
                out[q, t, c] = a + frac * (table[base + i1, c] - a)
            a2 = table[base + i0, 2]
            out[q, t, 2] = a2 + frac * ((table[base + i1, 2] - a2 + np.pi) % (2 * np.pi) - np.pi)
            if not static[o] and n > 1 and rel > n - 1 + 1e-9:
                out[q, t, 0] = np.nan
                out[q, t, 1] = np.nan
    return out


# --------------------------------------------------------------------- the sensor's rays


def _rays_example() -> tuple:
    return np.ones((2, 2)), np.ones((3, 2)), np.ones((3, 2)), 50.0


@_jit.jit(example=_rays_example, error_model="numpy")
def cast_rays_kernel(d, ab, ao, r):
    """sensor.cast_rays: per ray (unit direction d[k]) the nearest edge (start offset ao,
    direction ab from the sensor) it meets at a distance in (1e-7, r), the same tests and
    arithmetic as the twin; (distance capped at r, edge index or -1)."""
    k, e = d.shape[0], ab.shape[0]
    t = np.empty(k)
    edge = np.empty(k, dtype=np.int64)
    for i in range(k):
        d0, d1 = d[i, 0], d[i, 1]
        best, bj = np.inf, 0
        for j in range(e):
            den = d0 * ab[j, 1] - d1 * ab[j, 0]
            if not abs(den) > 1e-12:
                continue
            tt = (ao[j, 0] * ab[j, 1] - ao[j, 1] * ab[j, 0]) / den
            w = (ao[j, 0] * d1 - ao[j, 1] * d0) / den
            if tt > 1e-7 and w >= -1e-9 and w <= 1 + 1e-9 and tt < best:
                best, bj = tt, j
        if best < r:
            t[i], edge[i] = best, bj
        else:
            t[i], edge[i] = r, -1
    return t, edge
