"""Compiled kernels of the pair intermediates: contact, closest encounter, collision
probability, harm and risk.

Each kernel walks the (trajectory, prediction, step) pairs once, in plain loops, with the
same arithmetic, in the same order, as its numpy twin in `registry` (`contact_numpy`,
`closest_numpy`, `cp_numpy`, `harm_numpy`), which prunes with the same bounds and works
on the surviving pairs as flat arrays. The twins are the oracles of the kernels' tests and
run when compiled kernels are switched off (see `_jit`). Contact, closest encounter, harm
and the uncorrelated part of cp come out bit for bit as the twins' (numba's libm calls
give numpy's values); the correlated part of cp integrates with the same nodes but sums
them in another order (numpy's matrix product), within 1e-15.

Inputs are C-contiguous float64 arrays of the `Aligned` layout: ego (N, T), predictions
(P, T) or (P,), so that every kernel compiles for one signature.
"""

from __future__ import annotations

import math

import numpy as np

from . import _jit
from .gauss import (
    _B,
    _EXP_COEF,
    _EXP_K0,
    _INV_SQRT_2PI,
    _LEGGAUSS,
    _LN2_HI,
    _LN2_LO,
    _LOG2E,
    _P,
    _POW2,
    _TIERS,
    CLIP,
    EXP_MIN,
    exp_neg,
)

# Gauss-Legendre nodes of the cp tiers as flat tables: tier k uses the rows
# _OFF[k] .. _OFF[k + 1] of _XG, _WG (numba reads module-level arrays as constants)
_TIER_UPPER = np.array([t[0] for t in _TIERS])
_TIER_SUB = np.array([t[2] for t in _TIERS])
_OFF = np.cumsum([0] + [t[1] for t in _TIERS])
_FRAC = np.concatenate([0.5 * (1.0 + _LEGGAUSS[t[1]][0]) for t in _TIERS])
_WG = np.concatenate([_LEGGAUSS[t[1]][1] for t in _TIERS])
_SIN_COEF = np.array([(-1.0) ** ((k - 1) // 2) / math.factorial(k) for k in (13, 11, 9, 7, 5, 3)])
_SIN_LAST = -1.0 / 1307674368000.0  # the x^15 coefficient, -1/15!
_FOUR_PI = 4.0 * math.pi
_EXP_MIN = float(exp_neg(np.array([EXP_MIN]))[0])
_NO_KNOWN = np.zeros((1, 1, 1), dtype=bool)


# ------------------------------------------------------------------------------ geometry


@_jit.jit(error_model="numpy")
def _frames(dx, dy, c1, s1, c2, s2):
    """The relative turn (cos, sin) and the offset in each rectangle's own frame."""
    ct = c1 * c2 + s1 * s2
    st = c1 * s2 - s1 * c2
    return ct, st, dx * c1 + dy * s1, dy * c1 - dx * s1, dx * c2 + dy * s2, dy * c2 - dx * s2


@_jit.jit(error_model="numpy")
def _separated(x1, y1, x2, y2, act, ast, a1, b1, a2, b2):
    """The separating-axis test on the four axes, in the frames of `_frames`."""
    return not (
        abs(x1) <= a1 + a2 * act + b2 * ast
        and abs(y1) <= b1 + a2 * ast + b2 * act
        and abs(x2) <= a2 + a1 * act + b1 * ast
        and abs(y2) <= b2 + a1 * ast + b1 * act
    )


@_jit.jit(error_model="numpy")
def _overlap(dx, dy, c1, s1, a1, b1, c2, s2, a2, b2):
    """geometry.rect_overlap for one pair."""
    ct, st, x1, y1, x2, y2 = _frames(dx, dy, c1, s1, c2, s2)
    return not _separated(x1, y1, x2, y2, abs(ct), abs(st), a1, b1, a2, b2)


@_jit.jit(error_model="numpy")
def _corner_box(x, y, ct, st, a_box, b_box, a, b):
    """geometry._corner_box_distance for one rectangle."""
    ua, vb, wa, zb = a * ct, b * st, a * st, b * ct
    best = np.inf
    for k in range(4):
        su = 1.0 if k < 2 else -1.0
        sv = 1.0 if k % 2 == 0 else -1.0
        qx = max(abs(x + su * ua - sv * vb) - a_box, 0.0)
        qy = max(abs(y + su * wa + sv * zb) - b_box, 0.0)
        d = math.sqrt(qx * qx + qy * qy)
        if d < best:
            best = d
    return best


@_jit.jit(error_model="numpy")
def _distance(dx, dy, c1, s1, a1, b1, c2, s2, a2, b2):
    """geometry.rect_distance for one pair."""
    ct, st, x1, y1, x2, y2 = _frames(dx, dy, c1, s1, c2, s2)
    if not _separated(x1, y1, x2, y2, abs(ct), abs(st), a1, b1, a2, b2):
        return 0.0
    d12 = _corner_box(x1, y1, ct, st, a1, b1, a2, b2)
    d21 = _corner_box(-x2, -y2, ct, -st, a2, b2, a1, b1)
    return min(d12, d21)


# ------------------------------------------------------------------------------- contact


def _contact_example() -> tuple:
    n, p, t = 1, 1, 3
    e, q = np.zeros((n, t)), np.zeros((p, t))
    return e, e, e + 1.0, e, 1.0, 1.0, q, q, q + 1.0, q, q + 1.0, q + 1.0, _NO_KNOWN, False


@_jit.jit(example=_contact_example, error_model="numpy")
def contact_kernel(ex, ey, ec, es, a, b, px, py, pc, ps, pa, pb, known, use_known):
    """(mask (N, P, T), first (N, P)): footprint contact of the ego rectangles (half-sides
    a, b) with the prediction rectangles of half-sides pa, pb (P, T), or'ed with `known`
    where use_known; first contact step, T if none."""
    n, steps = ex.shape
    p = px.shape[0]
    mask = np.zeros((n, p, steps), dtype=np.bool_)
    first = np.full((n, p), steps, dtype=np.int64)
    re, ri = math.hypot(a, b), min(a, b)
    for j in range(p):
        for t in range(steps):
            near = re + math.hypot(pa[j, t], pb[j, t])
            near *= near
            sure = ri + min(pa[j, t], pb[j, t])
            sure *= sure
            qx, qy, qc, qs, qa, qb = px[j, t], py[j, t], pc[j, t], ps[j, t], pa[j, t], pb[j, t]
            for i in range(n):
                dx = qx - ex[i, t]
                dy = qy - ey[i, t]
                d2 = dx * dx + dy * dy
                hit = d2 <= sure or (use_known and known[i, j, t])
                if not hit and d2 <= near:
                    hit = _overlap(dx, dy, ec[i, t], es[i, t], a, b, qc, qs, qa, qb)
                if hit:
                    mask[i, j, t] = True
                    if t < first[i, j]:
                        first[i, j] = t
    return mask, first


# ----------------------------------------------------------------------- closest encounter


def _closest_example() -> tuple:
    n, p, t = 1, 1, 3
    e, q = np.zeros((n, t)), np.zeros((p, t))
    first = np.full((n, p), t, dtype=np.int64)
    return e, e, e + 1.0, e, 1.0, 1.0, q, q, q + 1.0, q, np.ones(p), np.ones(p), first


@_jit.jit(example=_closest_example, error_model="numpy")
def closest_kernel(ex, ey, ec, es, a, b, px, py, pc, ps, pa, pb, first):
    """(distance, step, prediction) (N,) of each trajectory's closest encounter with the
    prediction rectangles of half-sides pa, pb (P,): 0 at the earliest contact for rows that
    touch (first (N, P), as contact_kernel's); else the smallest exact distance, earliest
    step first, then lowest prediction. Exact distances only where the bounding discs do
    not rule a pair out against the row's best inscribed-disc bound (as the twin), nor
    against the best distance found so far (with a margin far above rounding)."""
    n, steps = ex.shape
    p = px.shape[0]
    value = np.empty(n)
    step = np.empty(n, dtype=np.int64)
    worst = np.empty(n, dtype=np.int64)
    re, ri = math.hypot(a, b), min(a, b)
    rin = np.empty(p)
    rout = np.empty(p)
    for j in range(p):
        rin[j] = ri + min(pa[j], pb[j])
        rout[j] = re + math.hypot(pa[j], pb[j])
    for i in range(n):
        k, jk = steps, 0
        for j in range(p):
            if first[i, j] < k:
                k, jk = first[i, j], j
        if k < steps:
            value[i], step[i], worst[i] = 0.0, k, jk
            continue
        best_upper = np.inf
        for j in range(p):
            for t in range(steps):
                dx = px[j, t] - ex[i, t]
                dy = py[j, t] - ey[i, t]
                u = max(math.sqrt(dx * dx + dy * dy) - rin[j], 0.0)
                if u < best_upper:
                    best_upper = u
        best, bt, bj = np.inf, 0, 0
        for t in range(steps):
            for j in range(p):
                dx = px[j, t] - ex[i, t]
                dy = py[j, t] - ey[i, t]
                lower = math.sqrt(dx * dx + dy * dy) - rout[j]
                if not lower <= best_upper or lower > best + 1e-6 * (1.0 + best):
                    continue
                d = _distance(dx, dy, ec[i, t], es[i, t], a, b, pc[j, t], ps[j, t], pa[j], pb[j])
                if d < best:
                    best, bt, bj = d, t, j
        value[i], step[i], worst[i] = best, bt, bj
    return value, step, worst


# ------------------------------------------------------------------ collision probability


@_jit.jit(error_model="numpy")
def _ndtr(x):
    """gauss.ndtr for one value. Beyond 9 sigma the tail (< 1.2e-19) vanishes against 0.5
    in float64, so the result is exactly 0 or 1 without computing it."""
    z = min(abs(x), 12.0)
    if z >= 9.0:
        return 1.0 if x > 0.0 else 0.0
    t = 1.0 / (1.0 + _P * z)
    poly = _B[0] * t + _B[1]
    for c in _B[2:]:
        poly = poly * t + c
    tail = _exp_neg(-0.5 * z * z) * (_INV_SQRT_2PI * t * poly)
    return 0.5 + math.copysign(0.5 - tail, x)


@_jit.jit(error_model="numpy")
def _taylor_sin(x):
    """gauss._sin for one value."""
    x2 = x * x
    acc = _SIN_LAST
    for c in _SIN_COEF:
        acc = acc * x2 + c
    return x + x * x2 * acc


@_jit.jit(error_model="numpy")
def _exp_neg(x):
    """gauss.exp_neg for one value."""
    k = np.floor(x * _LOG2E + 0.5)
    r = (x - k * _LN2_HI) - k * _LN2_LO
    p = _EXP_COEF[0]
    for c in _EXP_COEF[1:]:
        p = p * r + c
    return p * _POW2[int(k) + _EXP_K0]


@_jit.jit(error_model="numpy")
def _clamped_exp(x):
    """gauss.exp_neg(max(x, EXP_MIN)); most corners of a rectangle lie that far in the
    Gaussian's tails."""
    return _EXP_MIN if x <= EXP_MIN else _exp_neg(x)


@_jit.jit(error_model="numpy")
def _correction(hp, hm, kp, km, rho, tier):
    """gauss._correction for one rectangle, on the nodes of `tier`."""
    sub = _TIER_SUB[tier]
    beta = math.asin(rho) if sub else 0.0
    acc = 0.0
    for g in range(_OFF[tier], _OFF[tier + 1]):
        if sub:
            s = _taylor_sin(_FRAC[g] * beta)
            q = 1.0 / (1.0 - s * s)
            weight = 1.0
        else:
            s = _FRAC[g] * rho
            q = 1.0 / (1.0 - s * s)
            weight = math.sqrt(q)
        q *= -0.5
        total = 0.0
        total += _clamped_exp(((hp * hp + kp * kp) - (2.0 * hp * kp) * s) * q)
        total -= _clamped_exp(((hm * hm + kp * kp) - (2.0 * hm * kp) * s) * q)
        total -= _clamped_exp(((hp * hp + km * km) - (2.0 * hp * km) * s) * q)
        total += _clamped_exp(((hm * hm + km * km) - (2.0 * hm * km) * s) * q)
        acc += _WG[g] * (total * weight)
    return acc * (beta if sub else rho) / _FOUR_PI


@_jit.jit(error_model="numpy")
def _rect_probability(mx, my, sxx, syy, sxy, a, b):
    """gauss.rect_probability (float64) for one Gaussian and rectangle."""
    sx = math.sqrt(max(sxx, 0.0))
    sy = math.sqrt(max(syy, 0.0))
    tiny = 1e-12 * (1.0 + max(sx, sy) + abs(a) + abs(b))
    sx = max(sx, tiny)
    sy = max(sy, tiny)
    rho = min(max(sxy / (sx * sy), -1.0), 1.0)
    if abs(mx) - a > CLIP * sx or abs(my) - b > CLIP * sy:
        return 0.0
    hp, hm = (a - mx) / sx, (-a - mx) / sx
    kp, km = (b - my) / sy, (-b - my) / sy
    p = (_ndtr(hp) - _ndtr(hm)) * (_ndtr(kp) - _ndtr(km))
    arho = abs(rho)
    if arho > 0.0:
        lower = 0.0
        for tier in range(_TIER_UPPER.size):
            if arho > lower and arho <= _TIER_UPPER[tier]:
                p += _correction(hp, hm, kp, km, rho, tier)
                break
            lower = _TIER_UPPER[tier]
    return min(max(p, 0.0), 1.0)


def _cp_example() -> tuple:
    n, p, t = 1, 1, 3
    e, q = np.zeros((n, t)), np.zeros((p, t))
    return e, e, e + 1.0, e, q, q, q + 1.0, q + 1.0, q, q + 1.0, q + 1.0, q + 1.0, q > q


@_jit.jit(example=_cp_example, error_model="numpy")
def cp_kernel(ex, ey, ec, es, px, py, sxx, syy, sxy, ha, hb, reach2, step_ok):
    """(N, P, T) collision probability: the Gaussian of the prediction (centre px, py,
    covariance sxx, syy, sxy) inside the ego rectangle grown to half-sides ha, hb (P, T),
    for pairs within `reach2` (squared centre distance) at defined steps; else 0.

    _rect_probability's arithmetic in three passes, so that the exponentials (most of the
    work) run in branch-free loops over many pairs: the pairs whose Gaussian reaches the
    rectangle with their standardised corners, then the uncorrelated probabilities, then
    per correlation tier and node the corrections."""
    n, steps = ex.shape
    p = px.shape[0]
    cp = np.zeros((n, p, steps))
    cap = n * p * steps
    flat = np.empty(cap, dtype=np.int64)
    corner = np.empty((4, cap))  # hp, hm, kp, km
    rho = np.empty(cap)
    m = 0
    for j in range(p):
        for t in range(steps):
            if not step_ok[j, t]:
                continue
            qx, qy, r2 = px[j, t], py[j, t], reach2[j, t]
            xx, yy, xy = sxx[j, t], syy[j, t], sxy[j, t]
            a, b = ha[j, t], hb[j, t]
            for i in range(n):
                dx = qx - ex[i, t]
                dy = qy - ey[i, t]
                if not dx * dx + dy * dy <= r2:
                    continue
                c, s = ec[i, t], es[i, t]
                cs = c * s
                mx = dx * c + dy * s
                my = dy * c - dx * s
                sx = math.sqrt(max(c * c * xx + 2.0 * cs * xy + s * s * yy, 0.0))
                sy = math.sqrt(max(s * s * xx - 2.0 * cs * xy + c * c * yy, 0.0))
                tiny = 1e-12 * (1.0 + max(sx, sy) + abs(a) + abs(b))
                sx = max(sx, tiny)
                sy = max(sy, tiny)
                if abs(mx) - a > CLIP * sx or abs(my) - b > CLIP * sy:
                    continue
                sxy_r = cs * (yy - xx) + (c * c - s * s) * xy
                rho[m] = min(max(sxy_r / (sx * sy), -1.0), 1.0)
                corner[0, m] = (a - mx) / sx
                corner[1, m] = (-a - mx) / sx
                corner[2, m] = (b - my) / sy
                corner[3, m] = (-b - my) / sy
                flat[m] = (i * p + j) * steps + t
                m += 1
    cdf = np.empty((4, m))
    for k in range(4):
        for q in range(m):
            cdf[k, q] = _ndtr_flat(corner[k, q])
    prob = np.empty(m)
    for q in range(m):
        prob[q] = (cdf[0, q] - cdf[1, q]) * (cdf[2, q] - cdf[3, q])
    # the correlated pairs, by tier
    tier = np.full(m, -1, dtype=np.int64)
    count = np.zeros(_TIER_UPPER.size, dtype=np.int64)
    for q in range(m):
        arho = abs(rho[q])
        if arho > 0.0:
            lower = 0.0
            for k in range(_TIER_UPPER.size):
                if arho > lower and arho <= _TIER_UPPER[k]:
                    tier[q] = k
                    count[k] += 1
                    break
                lower = _TIER_UPPER[k]
    for k in range(_TIER_UPPER.size):
        if count[k] == 0:
            continue
        sel = np.flatnonzero(tier == k)
        u = sel.size
        hp, hm, kp, km, r = np.empty(u), np.empty(u), np.empty(u), np.empty(u), np.empty(u)
        for v in range(u):
            q = sel[v]
            hp[v], hm[v], kp[v], km[v], r[v] = (
                corner[0, q],
                corner[1, q],
                corner[2, q],
                corner[3, q],
                rho[q],
            )
        sub = _TIER_SUB[k]
        scale = np.empty(u)
        for v in range(u):
            scale[v] = math.asin(r[v]) if sub else r[v]
        acc = np.zeros(u)
        for g in range(_OFF[k], _OFF[k + 1]):
            frac, wg = _FRAC[g], _WG[g]
            for v in range(u):
                if sub:
                    sn = _taylor_sin(frac * scale[v])
                    qf = 1.0 / (1.0 - sn * sn)
                    weight = 1.0
                else:
                    sn = frac * r[v]
                    qf = 1.0 / (1.0 - sn * sn)
                    weight = math.sqrt(qf)
                qf *= -0.5
                h1, h2, k1, k2 = hp[v], hm[v], kp[v], km[v]
                total = 0.0
                total += _exp_neg(max(((h1 * h1 + k1 * k1) - (2.0 * h1 * k1) * sn) * qf, EXP_MIN))
                total -= _exp_neg(max(((h2 * h2 + k1 * k1) - (2.0 * h2 * k1) * sn) * qf, EXP_MIN))
                total -= _exp_neg(max(((h1 * h1 + k2 * k2) - (2.0 * h1 * k2) * sn) * qf, EXP_MIN))
                total += _exp_neg(max(((h2 * h2 + k2 * k2) - (2.0 * h2 * k2) * sn) * qf, EXP_MIN))
                acc[v] += wg * (total * weight)
        for v in range(u):
            prob[sel[v]] += acc[v] * scale[v] / _FOUR_PI
    out = cp.ravel()
    for q in range(m):
        out[flat[q]] = min(max(prob[q], 0.0), 1.0)
    return cp


@_jit.jit(error_model="numpy")
def _ndtr_flat(x):
    """gauss.ndtr for one value, without a branch (beyond 9 sigma it gives exactly 0 or 1
    anyway: the tail vanishes against 0.5)."""
    z = min(abs(x), 12.0)
    t = 1.0 / (1.0 + _P * z)
    poly = _B[0] * t + _B[1]
    for c in _B[2:]:
        poly = poly * t + c
    tail = _exp_neg(-0.5 * z * z) * (_INV_SQRT_2PI * t * poly)
    return 0.5 + math.copysign(0.5 - tail, x)


# ----------------------------------------------------------------------------- harm, risk


@_jit.jit(error_model="numpy")
def _harm_one(ve, vo, ec, es, pc, ps, rx, ry, mass, m_ego, vulnerable):
    """registry.harm_at for one collision: ego speed ve and heading (ec, es), phantom speed
    vo, heading (pc, ps) and mass, ego position rx, ry relative to the phantom."""
    cos_pdof = -(ec * pc + es * ps)
    dv = math.sqrt(max(ve * ve + vo * vo + 2.0 * ve * vo * cos_pdof, 0.0))
    dv_obs = m_ego / (m_ego + mass) * dv
    if vulnerable:
        return 1.0 / (1.0 + math.exp(3.164 - 0.288 * dv_obs))
    fx = rx * pc + ry * ps
    fy = abs(ry * pc - rx * ps)
    if fx > fy or (fx == 0.0 and fy == 0.0):
        area = 0.0
    elif -fx > fy:
        area = -0.431
    else:
        area = 0.244
    return 1.0 / (1.0 + math.exp(-(-4.457 + 0.177 * dv_obs + area)))


def _harm_example() -> tuple:
    n, p, t = 1, 1, 3
    e, q = np.zeros((n, t)), np.zeros((p, t))
    cp = np.zeros((n, p, t))
    return cp, e, e, e, e + 1.0, e, q, q, q, q + 1.0, q, q + 1.0, 1.0, np.zeros(p, bool), 0.01


@_jit.jit(example=_harm_example, error_model="numpy")
def harm_kernel(cp, ex, ey, ev, ec, es, px, py, pv, pc, ps, mass, m_ego, vulnerable, min_cp):
    """(harm (N, P), risk (N, P, T)): the harm at each pair's step of highest cp (first of
    equal ones), where that cp exceeds min_cp, and cp x harm at every step with cp > 0.
    mass (P, T): the phantoms' masses; vulnerable (P,): the unprotected injury model."""
    n, p, steps = cp.shape
    harm = np.zeros((n, p))
    risk = np.zeros((n, p, steps))
    for i in range(n):
        for j in range(p):
            vul = vulnerable[j]
            peak, k = cp[i, j, 0], 0
            for t in range(steps):
                c = cp[i, j, t]
                if c > peak:
                    peak, k = c, t
                if c > 0.0:
                    risk[i, j, t] = c * _harm_one(
                        ev[i, t], pv[j, t], ec[i, t], es[i, t], pc[j, t], ps[j, t],
                        ex[i, t] - px[j, t], ey[i, t] - py[j, t], mass[j, t], m_ego, vul,
                    )  # fmt: skip
            if peak > min_cp:
                harm[i, j] = _harm_one(
                    ev[i, k], pv[j, k], ec[i, k], es[i, k], pc[j, k], ps[j, k],
                    ex[i, k] - px[j, k], ey[i, k] - py[j, k], mass[j, k], m_ego, vul,
                )  # fmt: skip
    return harm, risk
