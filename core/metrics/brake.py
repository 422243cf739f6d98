"""Required constant deceleration along the ego's own path (for the brake threat number).

Path model: the polyline through the trajectory's positions, extended straight along the
final heading as far as coasting at v0 could reach. On segment k (from point k to k+1) the
ego's heading is the trajectory's heading at point k, so at every point the pose equals the
planned pose. Braking with constant a from t = 0 puts the ego at arc length
s_b(t) = v0 t - a t^2 / 2 (until standstill, then v0^2 / (2 a)).

Exact scheme, vectorised: for every (trajectory, prediction, step, segment) that a
bounding test cannot rule out, the interval of arc lengths on that segment at which the ego
rectangle overlaps the phantom rectangle follows in closed form from the separating axis
theorem (the projections are linear in the arc length on a segment). s_b(t) is monotone
in a, so each arc-length interval maps to an interval of decelerations; a_req is the
smallest a >= 0 not covered by their union (sort + cumulative max). Deceleration intervals
are closed, so a_req is an infimum: at exactly a_req the footprints may touch.
"""

from __future__ import annotations

import numpy as np

from .aligned import Aligned
from .geometry import circumradius, rect_overlap

_BIN = 0.5  # m, bin width of the arc-length lookup tables (only affects pruning)


def _bin_counts(u: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Lookup table for monotone rows u (R, K): table[r, j] = #{k : u[r, k] < u[r, 0] + j
    width}. Returns (table, origin)."""
    rows, k = u.shape
    origin = u[:, 0]
    rel = u - origin[:, None]
    span = int(np.ceil(float(rel.max(initial=0.0)) / width)) + 2
    b = np.floor(rel / width).astype(np.int64) + 1  # first grid index strictly above u
    b = np.clip(b, 0, span)
    flat = np.bincount(
        (np.arange(rows)[:, None] * (span + 1) + b).ravel(), minlength=rows * (span + 1)
    )
    table = np.cumsum(flat.reshape(rows, span + 1), axis=1)
    return table, origin


def _lookup(table: np.ndarray, origin: np.ndarray, rows: np.ndarray, q: np.ndarray, up: bool):
    """#{k : u_k < grid point} at the grid point just below (up=False) or strictly above
    (up=True) q: a lower / upper bound of #{k : u_k < q} resp. #{k : u_k <= q}."""
    span = table.shape[1] - 1
    j = np.floor((q - origin[rows]) / _BIN)
    j = j + 1 if up else j
    j = np.clip(j, 0, span).astype(np.int64)
    return table[rows, j]


def _axis(lo, hi, p0, inv_q, abs_inv_q, r):
    """Narrow [lo, hi] to sigma with |p0 + sigma q| <= r (inv_q = 1/q, huge when q = 0)."""
    centre = -p0 * inv_q
    half = r * abs_inv_q
    np.maximum(lo, centre - half, out=lo)
    np.minimum(hi, centre + half, out=hi)


def _inverse(q: np.ndarray) -> np.ndarray:
    """1/q with q = 0 mapped to a huge value of the same sign: the interval test then
    yields everything or nothing, as it should for a projection that does not move."""
    return 1.0 / (q + np.copysign(1e-300, q))


def _decel(s: np.ndarray, v0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Constant deceleration that puts the ego at arc length s at time t (> 0, v0 > 0)."""
    reach = v0 * t
    with np.errstate(divide="ignore", invalid="ignore"):
        rolling = 2.0 * (reach - s) / (t * t)
        stopped = v0 * v0 / (2.0 * s)
    a = np.where(s >= 0.5 * reach, rolling, stopped)
    a = np.where(s >= reach, 0.0, a)
    return np.where(s <= 0.0, np.inf, a)


def _segment_of(starts: np.ndarray, q: np.ndarray, side: str) -> np.ndarray:
    """Row-wise searchsorted: for sorted rows starts (R, K) and row-sorted queries q (R, Q),
    #{k : starts[r, k] <= q} - 1 (side "right") or #{k : starts[r, k] < q} - 1 ("left"),
    clipped to [0, K-1]. One global search thanks to per-row offsets."""
    rows, k = starts.shape
    lo = starts[:, :1]
    width = float(max(np.max(starts - lo, initial=0.0), np.max(q - lo, initial=0.0))) + 1.0
    off = np.arange(rows, dtype=np.float64)[:, None] * (2.0 * width)
    flat = (starts - lo + off).ravel()
    idx = np.searchsorted(flat, (np.maximum(q - lo, -0.5) + off).ravel(), side=side)
    idx = idx.reshape(q.shape) - (np.arange(rows) * k)[:, None] - 1
    return np.clip(idx, 0, k - 1)


def _touches(al: Aligned, gx, gy, gc, gs, a: float, b: float) -> np.ndarray:
    """(N, P, T) contact of ego poses (N, T) with the nominal phantom footprints."""
    dx = al.px[None] - gx[:, None]
    dy = al.py[None] - gy[:, None]
    d2 = dx * dx + dy * dy
    pa, pb = 0.5 * al.pl, 0.5 * al.pw
    near = ((circumradius(a, b) + circumradius(pa, pb)) ** 2)[None, :, None]
    sure = ((min(a, b) + np.minimum(pa, pb)) ** 2)[None, :, None]
    hit = d2 <= sure
    idx = np.flatnonzero((d2 <= near) & ~hit)
    if idx.size:
        steps = al.steps
        nn, rem = np.divmod(idx, al.p * steps)
        pp, tt = np.divmod(rem, steps)
        et, pt = nn * steps + tt, pp * steps + tt
        hit.ravel()[idx] = rect_overlap(
            dx.ravel()[idx],
            dy.ravel()[idx],
            gc.ravel()[et],
            gs.ravel()[et],
            a,
            b,
            al.pc.ravel()[pt],
            al.ps.ravel()[pt],
            pa[pp],
            pb[pp],
        )
    return hit


def required_deceleration(al: Aligned) -> np.ndarray:
    """(N, P) smallest constant deceleration (m/s^2) from t = 0 that keeps trajectory n free
    of contact with prediction p's nominal footprint at every step; inf if none does."""
    n, p, steps = al.n, al.p, al.steps
    out = np.zeros((n, p))
    if n == 0 or p == 0:
        return out
    ego = al.ego
    a, b = 0.5 * ego.length, 0.5 * ego.width
    t = al.t
    v0 = np.maximum(al.ev[:, 0], 0.0)

    # path vertices (N, T+1) with the straight extension; segment k runs from vertex k to
    # k+1 with heading al.eh[:, k]
    vx = np.empty((n, steps + 1))
    vy = np.empty((n, steps + 1))
    vx[:, :steps], vy[:, :steps] = al.ex, al.ey
    seg = np.hypot(np.diff(al.ex, axis=1), np.diff(al.ey, axis=1))
    ext = np.maximum(v0 * t[-1] - seg.sum(axis=1), 0.0)
    vx[:, steps] = al.ex[:, -1] + ext * al.ec[:, -1]
    vy[:, steps] = al.ey[:, -1] + ext * al.es[:, -1]
    seg = np.concatenate([seg, ext[:, None]], axis=1)  # (N, T)
    s = np.zeros((n, steps + 1))
    np.cumsum(seg, axis=1, out=s[:, 1:])
    moving = seg > 1e-12
    safe = np.where(moving, seg, 1.0)
    mdx = np.where(moving, np.diff(vx, axis=1) / safe, al.ec)
    mdy = np.where(moving, np.diff(vy, axis=1) / safe, al.es)
    ch, sh = al.ec, al.es

    # chord frame per trajectory (u along, w across); u is monotone for ordinary paths
    cx, cy = vx[:, -1] - vx[:, 0], vy[:, -1] - vy[:, 0]
    chord = np.hypot(cx, cy)
    ok = chord > 1e-9
    ux = np.where(ok, cx / np.where(ok, chord, 1.0), ch[:, 0])
    uy = np.where(ok, cy / np.where(ok, chord, 1.0), sh[:, 0])
    rx, ry = vx - vx[:, :1], vy - vy[:, :1]
    u = rx * ux[:, None] + ry * uy[:, None]
    w = ry * ux[:, None] - rx * uy[:, None]
    mono = np.all(np.diff(u, axis=1) >= 0.0, axis=1)
    # axis-aligned boxes (chord frame) swept by the ego rectangle along each segment
    cphi = np.abs(ch * ux[:, None] + sh * uy[:, None])
    sphi = np.abs(sh * ux[:, None] - ch * uy[:, None])
    eu = a * cphi + b * sphi
    ew = a * sphi + b * cphi
    u_lo = np.minimum(u[:, :-1], u[:, 1:]) - eu
    u_hi = np.maximum(u[:, :-1], u[:, 1:]) + eu
    w_lo = np.minimum(w[:, :-1], w[:, 1:]) - ew
    w_hi = np.maximum(w[:, :-1], w[:, 1:]) + ew

    # Coasting at v0 (a = 0): a_req = 0 exactly where this is contact-free, so only the
    # other (trajectory, prediction) pairs need the interval computation. At an arc length
    # that falls exactly on a vertex both adjacent segments' poses are tested.
    coast = v0[:, None] * t[None, :]
    k_right = _segment_of(s[:, :-1], coast, "right")
    k_left = _segment_of(s[:, :-1], coast, "left")
    touch = np.zeros((n, p), bool)
    for k_seg in (k_right, k_left):
        sigma = np.minimum(
            coast - np.take_along_axis(s, k_seg, axis=1), np.take_along_axis(seg, k_seg, axis=1)
        )
        gx = np.take_along_axis(vx, k_seg, axis=1) + sigma * np.take_along_axis(mdx, k_seg, axis=1)
        gy = np.take_along_axis(vy, k_seg, axis=1) + sigma * np.take_along_axis(mdy, k_seg, axis=1)
        gc = np.take_along_axis(ch, k_seg, axis=1)
        gs = np.take_along_axis(sh, k_seg, axis=1)
        touch |= _touches(al, gx, gy, gc, gs, a, b).any(axis=2)
        if np.array_equal(k_right, k_left):
            break
    if not touch.any():
        return out

    # phantoms in each chord frame, with their own box half-extents (N, P, T)
    al_, be_ = 0.5 * al.pl[None, :, None], 0.5 * al.pw[None, :, None]
    qx = al.px[None] - vx[:, :1, None]
    qy = al.py[None] - vy[:, :1, None]
    U, W = ux[:, None, None], uy[:, None, None]
    uc = qx * U + qy * W
    wc = qy * U - qx * W
    cpsi = np.abs(al.pc[None] * U + al.ps[None] * W)
    spsi = np.abs(al.ps[None] * U - al.pc[None] * W)
    pu = al_ * cpsi + be_ * spsi
    pw = al_ * spsi + be_ * cpsi
    cand = (
        (wc + pw >= w_lo.min(axis=1)[:, None, None])
        & (wc - pw <= w_hi.max(axis=1)[:, None, None])
        & (uc + pu >= u_lo.min(axis=1)[:, None, None])
        & (uc - pu <= u_hi.max(axis=1)[:, None, None])
        & al.step_ok[None]
        & touch[:, :, None]
    )
    ci = np.flatnonzero(cand)
    if ci.size == 0:
        return out
    cn, rem = np.divmod(ci, p * steps)
    cpi, ctt = np.divmod(rem, steps)

    # segment window per candidate from the u-range (monotone rows) and reachability
    table_u, org_u = _bin_counts(np.where(mono[:, None], u, 0.0), _BIN)
    table_s, org_s = _bin_counts(s, _BIN)
    reach_u = eu.max(axis=1)[cn] + pu.ravel()[ci]
    ucand = uc.ravel()[ci]
    k_lo = np.maximum(_lookup(table_u, org_u, cn, ucand - reach_u, up=False) - 1, 0)
    k_hi = np.minimum(_lookup(table_u, org_u, cn, ucand + reach_u, up=True) - 1, steps - 1)
    k_lo = np.where(mono[cn], k_lo, 0)
    k_hi = np.where(mono[cn], k_hi, steps - 1)
    k_reach = _lookup(table_s, org_s, cn, v0[cn] * t[ctt], up=True) - 1
    k_hi = np.minimum(k_hi, k_reach)
    count = np.maximum(k_hi - k_lo + 1, 0)
    total = int(count.sum())
    if total == 0:
        return out
    owner = np.repeat(np.arange(ci.size, dtype=np.int64), count)
    start = np.cumsum(count) - count
    nk = (cn * steps + k_lo)[owner] + (np.arange(total) - start[owner])

    # cheap box test per (candidate, segment) before the exact intervals
    cu, cw = ucand[owner], wc.ravel()[ci][owner]
    bu, bw = pu.ravel()[ci][owner], pw.ravel()[ci][owner]
    hit = (cu + bu >= u_lo.ravel()[nk]) & (cu - bu <= u_hi.ravel()[nk])
    hit &= (cw + bw >= w_lo.ravel()[nk]) & (cw - bw <= w_hi.ravel()[nk])
    sel = np.flatnonzero(hit)
    if sel.size == 0:
        return out
    owner, nk = owner[sel], nk[sel]
    pt = (cpi * steps + ctt)[owner]
    pp = cpi[owner]

    # exact arc-length interval on each segment (separating axes, linear in sigma)
    c_e1 = ch * mdx + sh * mdy  # motion projected on the ego axes, per (n, k)
    c_e2 = ch * mdy - sh * mdx
    v_e1 = vx[:, :-1] * ch + vy[:, :-1] * sh
    v_e2 = vy[:, :-1] * ch - vx[:, :-1] * sh
    hc, hs = ch.ravel()[nk], sh.ravel()[nk]
    fc, fs = al.pc.ravel()[pt], al.ps.ravel()[pt]
    px, py = al.px.ravel()[pt], al.py.ravel()[pt]
    gx, gy = vx[:, :-1].ravel()[nk], vy[:, :-1].ravel()[nk]
    mx, my = mdx.ravel()[nk], mdy.ravel()[nk]
    pa, pb = 0.5 * al.pl[pp], 0.5 * al.pw[pp]
    ct = hc * fc + hs * fs
    st = np.abs(hc * fs - hs * fc)
    ct = np.abs(ct)
    lo = np.zeros(nk.size)
    hi = seg.ravel()[nk].copy()
    inv = _inverse(c_e1.ravel()[nk])
    _axis(lo, hi, v_e1.ravel()[nk] - (px * hc + py * hs), inv, np.abs(inv), a + pa * ct + pb * st)
    inv = _inverse(c_e2.ravel()[nk])
    _axis(lo, hi, v_e2.ravel()[nk] - (py * hc - px * hs), inv, np.abs(inv), b + pa * st + pb * ct)
    dx, dy = gx - px, gy - py
    inv = _inverse(mx * fc + my * fs)
    _axis(lo, hi, dx * fc + dy * fs, inv, np.abs(inv), pa + a * ct + b * st)
    inv = _inverse(my * fc - mx * fs)
    _axis(lo, hi, dy * fc - dx * fs, inv, np.abs(inv), pb + a * st + b * ct)

    sk = s[:, :-1].ravel()[nk]
    v0t = (v0[cn] * t[ctt])[owner]
    s1 = sk + lo
    s2 = np.minimum(sk + hi, v0t)
    keep = np.flatnonzero(s2 >= s1)
    if keep.size == 0:
        return out
    s1, s2, owner = s1[keep], s2[keep], owner[keep]

    # merge contiguous pieces of one (n, p, t) into runs; two runs per step are kept apart
    # (a third or later one is merged into the second: conservative, and only possible on
    # paths that come back to the phantom)
    first = np.ones(owner.size, bool)
    first[1:] = owner[1:] != owner[:-1]
    new_run = first.copy()
    new_run[1:] |= s1[1:] > s2[:-1] + 1e-9
    run = np.cumsum(new_run) - 1
    slot = np.minimum(run - np.maximum.accumulate(run * first), 1)
    key = owner * 2 + slot
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    r_s1 = np.minimum.reduceat(s1, starts)
    r_s2 = np.maximum.reduceat(s2, starts)
    r_own, r_slot = owner[starts], slot[starts]
    r_n, r_p, r_t = cn[r_own], cpi[r_own], ctt[r_own]

    # arc-length interval -> deceleration interval (s_b decreases monotonically with a)
    rv0, rt = v0[r_n], t[r_t]
    still = rv0 * rt <= 0.0
    a_lo = np.where(still, 0.0, _decel(r_s2, rv0, rt))
    a_hi = np.where(still, np.inf, _decel(r_s1, rv0, rt))

    lo_d = np.full((n * p, steps * 2), np.inf)
    hi_d = np.full((n * p, steps * 2), -np.inf)
    row, col = r_n * p + r_p, r_t * 2 + r_slot
    lo_d[row, col] = a_lo
    hi_d[row, col] = a_hi
    order = np.argsort(lo_d, axis=1)
    lo_s = np.take_along_axis(lo_d, order, axis=1)
    hi_s = np.take_along_axis(hi_d, order, axis=1)
    reach = np.maximum.accumulate(hi_s, axis=1)
    gap = lo_s[:, 1:] > reach[:, :-1]
    j = np.where(gap.any(axis=1), np.argmax(gap, axis=1), lo_s.shape[1] - 1)
    a_req = reach[np.arange(n * p), j]
    a_req = np.where(lo_s[:, 0] > 0.0, 0.0, a_req)
    return a_req.reshape(n, p)
