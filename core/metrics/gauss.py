"""Probability that a 2D Gaussian lies inside an axis-aligned rectangle, vectorised.

With standardised corner coordinates h = (+-a - mx) / sx, k = (+-b - my) / sy the rectangle
probability is the signed sum of four bivariate normal CDFs. Each CDF is written with
Plackett's identity, dPhi2/drho = phi2, and the substitution rho = sin(theta):

    Phi2(h, k; rho) = Phi(h) Phi(k)
                      + 1/(2 pi) int_0^asin(rho) exp(-(h^2 + k^2 - 2 h k sin t) / (2 cos^2 t)) dt

The four product terms combine into the uncorrelated rectangle probability; the correction
integrand is smooth and is integrated with a few Gauss-Legendre nodes: over r itself for
|rho| <= 0.9 (3 nodes up to 0.5, 6 up to 0.9), over theta = asin(r) beyond (12 and 24
nodes). Against numerical integration the error is below 1e-5 (1e-4 beyond |rho| = 0.999);
exact for rho = 0.
"""

from __future__ import annotations

import math

import numpy as np

# The compiled kernels (kernels.py) compile the constants of this module in; numba's cache
# checks the kernels' own file only, so a change here needs kernels.py touched too.

CLIP = 6.0  # sigmas; the Gaussian mass beyond is < 1e-9 per side

# (largest |rho|, Gauss-Legendre nodes, integrate over asin(r)) tiers of the correction
_TIERS = ((0.5, 3, False), (0.7, 4, False), (0.9, 6, False), (0.999, 12, True), (1.5, 24, True))

# Gauss-Legendre nodes and weights per tier, computed once (leggauss solves an
# eigenproblem on every call)
_LEGGAUSS = {n: np.polynomial.legendre.leggauss(n) for _, n, _ in _TIERS}

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
# Abramowitz & Stegun 26.2.17, absolute error < 7.5e-8
_P = 0.2316419
_B = (1.330274429, -1.821255978, 1.781477937, -0.356563782, 0.319381530)


# exp on [-80, 0] (every exponent of the rectangle probability lies there): Cody-Waite
# reduction x = k ln2 + r, |r| <= ln2 / 2, and the Taylor polynomial of exp(r) to r^13
# (truncation < 1e-17 relative), within 2 ulp of the correctly rounded value. Plain
# arithmetic and a table lookup, so the compiled kernels compute the same bits without a
# libm call (which costs as much as the rest of a rectangle probability).
_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01  # trailing zero bits: k * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10
_EXP_COEF = tuple(1.0 / math.factorial(k) for k in range(13, -1, -1))  # r^13 .. r^0
_EXP_K0 = 120  # 2^k for k = -120 .. 0
_POW2 = np.ldexp(1.0, np.arange(-_EXP_K0, 1))
EXP_MIN = -80.0


def exp_neg(x: np.ndarray) -> np.ndarray:
    """exp(x) for x in [EXP_MIN, 0] (float64), to 2 ulp; the arithmetic of the kernels'
    scalar twin."""
    k = np.floor(x * _LOG2E + 0.5)
    r = (x - k * _LN2_HI) - k * _LN2_LO
    p = np.full_like(r, _EXP_COEF[0])
    for c in _EXP_COEF[1:]:
        p = p * r + c
    return p * _POW2[k.astype(np.int64) + _EXP_K0]


def ndtr(x: np.ndarray) -> np.ndarray:
    """Standard normal CDF, absolute error < 1e-7 (vectorised and branch-free; scipy's
    ufunc is several times slower outside |x| < 0.7)."""
    x = np.asarray(x)
    if x.dtype.kind != "f":
        x = x.astype(np.float64)
    # beyond 12 sigma the tail is < 1e-32; clamping also keeps exp out of its slow
    # underflow range
    z = np.minimum(np.abs(x), 12.0)
    t = 1.0 / (1.0 + _P * z)
    poly = _B[0] * t + _B[1]
    for c in _B[2:]:
        poly = poly * t + c
    tail = exp_neg(-0.5 * z * z) * (_INV_SQRT_2PI * t * poly)
    return 0.5 + np.copysign(0.5 - tail, x)


def _sin(x: np.ndarray) -> np.ndarray:
    """sin on [-pi/2, pi/2] by its Taylor polynomial to x^15 (error < 1e-11); numpy's sin
    is not vectorised for float64 and ~10x slower."""
    x2 = x * x
    acc = np.full_like(x, -1.0 / 1307674368000.0)
    for k in (13, 11, 9, 7, 5, 3):
        acc = acc * x2 + (-1.0) ** ((k - 1) // 2) / math.factorial(k)
    return x + x * x2 * acc


def _correction(hp, hm, kp, km, rho, nodes: int, substitute: bool) -> np.ndarray:
    """Sum of the four signed Plackett correction integrals over the rectangle corners.

    substitute: integrate over theta = asin(r) (smooth up to |rho| -> 1) instead of r.
    Arrays are laid out (nodes, K) so that every operation runs along K."""
    xg, wg = _LEGGAUSS[nodes]
    wg = wg.astype(rho.dtype)
    frac = (0.5 * (1.0 + xg)).astype(rho.dtype)[:, None]
    if substitute:
        beta = np.arcsin(rho)
        s = _sin(frac * beta)
        q = 1.0 / (1.0 - s * s)
        scale = beta
        weight = np.ones_like(q)
    else:
        s = frac * rho
        q = 1.0 / (1.0 - s * s)
        scale = rho
        weight = np.sqrt(q)  # 1/sqrt(1 - r^2) of the bivariate density
    q *= -0.5
    total = np.zeros_like(q)
    for h, k, sign in ((hp, kp, 1.0), (hm, kp, -1.0), (hp, km, -1.0), (hm, km, 1.0)):
        # exp(-80) ~ 1e-35 is as good as 0 and keeps exp out of its slow subnormal range
        e = exp_neg(np.maximum(((h * h + k * k) - (2.0 * h * k) * s) * q, EXP_MIN))
        if sign > 0:
            total += e
        else:
            total -= e
    return (wg @ (total * weight)) * scale / (4.0 * math.pi)


def rect_probability(mx, my, sxx, syy, sxy, a, b, dtype=np.float64) -> np.ndarray:
    """P(|X| <= a, |Y| <= b) for (X, Y) ~ N((mx, my), [[sxx, sxy], [sxy, syy]]).

    Arguments broadcast to (K,); the result is float64. Vanishing variances are treated as
    the limit of a shrinking Gaussian (sigma floored at 1e-12 of the scale). dtype=float32
    is about twice as fast and good to ~1e-6 (strong correlations, |rho| > 0.9, are always
    integrated in float64).
    """
    mx, my, sxx, syy, sxy, a, b = (
        np.asarray(v, dtype=dtype).ravel() for v in np.broadcast_arrays(mx, my, sxx, syy, sxy, a, b)
    )
    out = np.zeros(mx.shape)
    if mx.size == 0:
        return out
    sx = np.sqrt(np.maximum(sxx, 0))
    sy = np.sqrt(np.maximum(syy, 0))
    tiny = dtype(1e-12) * (1 + np.maximum(sx, sy) + np.abs(a) + np.abs(b))
    sx = np.maximum(sx, tiny)
    sy = np.maximum(sy, tiny)
    rho = np.clip(sxy / (sx * sy), -1, 1)
    live = ~((np.abs(mx) - a > CLIP * sx) | (np.abs(my) - b > CLIP * sy))
    idx = np.flatnonzero(live)
    if idx.size == 0:
        return out
    mx, my, sx, sy, a, b, rho = (v[idx] for v in (mx, my, sx, sy, a, b, rho))
    hp, hm = (a - mx) / sx, (-a - mx) / sx
    kp, km = (b - my) / sy, (-b - my) / sy
    m = hp.size
    cdf = ndtr(np.concatenate([hp, hm, kp, km]))  # one call: fewer passes for small inputs
    p = ((cdf[:m] - cdf[m : 2 * m]) * (cdf[2 * m : 3 * m] - cdf[3 * m :])).astype(np.float64)
    arho = np.abs(rho)
    lower = 0.0
    for upper, nodes, substitute in _TIERS if np.any(arho > 0.0) else ():
        sel = np.flatnonzero((arho > lower) & (arho <= upper))
        if sel.size:
            args = (hp[sel], hm[sel], kp[sel], km[sel], rho[sel])
            if substitute:  # near-singular: float64 keeps 1 - sin^2 accurate
                args = tuple(x.astype(np.float64) for x in args)
            p[sel] += _correction(*args, nodes, substitute)
        lower = upper
    out[idx] = p
    return np.clip(out, 0.0, 1.0)
