"""Required constant deceleration along the ego's own path (for the brake threat number).

Path model: the polyline through the trajectory's positions, extended straight along the
final heading as far as coasting at v0 could reach. On segment k (from point k to k+1) the
ego's heading is the trajectory's heading at point k, so at every point the pose equals the
planned pose. Braking with constant a from t = 0 puts the ego at arc length
s_b(t) = v0 t - a t^2 / 2 (until standstill, then v0^2 / (2 a)).

Exact scheme, vectorised. a_req = 0 where coasting at v0 (one pose per step) is
contact-free. Otherwise, for each (trajectory, prediction, step) the interval of arc lengths
at which the ego rectangle overlaps the phantom rectangle follows per path segment in
closed form from the separating axis theorem (the projections are linear in the arc length
on a segment; segments are pruned by bounding boxes first). s_b(t) is monotone in a, so the
arc-length interval maps to an interval of decelerations; a_req is the smallest a >= 0 not
covered by the union of these intervals over the steps (sort + cumulative max).
Deceleration intervals are closed, so a_req is an infimum: at exactly a_req the footprints
may touch.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from .aligned import Aligned
from .geometry import circumradius, rect_overlap

# per-segment float32 tables of the interval computation: the swept box, then the rest
_BOX = ("u_mid", "u_half", "w_mid", "w_half")
_REST = (
    "ch",
    "sh",
    "seg",
    "v_e1",
    "v_e2",
    "inv_e1",
    "inv_e2",
    "rx",
    "ry",
    "mdx",
    "mdy",
    "s0",
    "s1",
)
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


def _inverse(q: np.ndarray) -> np.ndarray:
    """1/q with q = 0 mapped to a huge value of the same sign: the interval test then
    yields everything or nothing, as it should for a projection that does not move."""
    return 1.0 / (q + np.copysign(np.finfo(q.dtype).tiny * 1e8, q))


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


@dataclass(frozen=True)
class _Polyline:
    """The braking path of every trajectory: start speed v0 (N,), vertices vx, vy (N, T+1)
    incl. the extension, arc lengths s (N, T+1), segment lengths seg and unit directions
    mdx, mdy (N, T), and kseg (N, T), the segment of the coasting pose at each step."""

    v0: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    s: np.ndarray
    seg: np.ndarray
    mdx: np.ndarray
    mdy: np.ndarray
    kseg: np.ndarray


@dataclass(frozen=True)
class _Path:
    """What the exact interval search needs beyond the polyline: chord frame (ux, uy) and
    monotonicity per trajectory, swept segment boxes, the arc-length lookup table and the
    packed per-segment float32 tables."""

    line: _Polyline
    ux: np.ndarray
    uy: np.ndarray
    mono: np.ndarray
    eu_max: np.ndarray
    u_lo: np.ndarray
    u_hi: np.ndarray
    w_lo: np.ndarray
    w_hi: np.ndarray
    table_u: np.ndarray
    org_u: np.ndarray
    box4: np.ndarray  # (len(_BOX), N*T) float32 per-segment box tables
    rest4: np.ndarray  # (len(_REST), N*T) float32 per-segment tables for the intervals


def _polyline(al: Aligned) -> _Polyline:
    n, steps = al.n, al.steps
    v0 = np.maximum(al.ev[:, 0], 0.0)
    vx = np.empty((n, steps + 1))
    vy = np.empty((n, steps + 1))
    vx[:, :steps], vy[:, :steps] = al.ex, al.ey
    seg = np.hypot(np.diff(al.ex, axis=1), np.diff(al.ey, axis=1))
    ext = np.maximum(v0 * al.t[-1] - seg.sum(axis=1), 0.0)
    vx[:, steps] = al.ex[:, -1] + ext * al.ec[:, -1]
    vy[:, steps] = al.ey[:, -1] + ext * al.es[:, -1]
    seg = np.concatenate([seg, ext[:, None]], axis=1)
    s = np.zeros((n, steps + 1))
    np.cumsum(seg, axis=1, out=s[:, 1:])
    moving = seg > 1e-12
    safe = np.where(moving, seg, 1.0)
    mdx = np.where(moving, np.diff(vx, axis=1) / safe, al.ec)
    mdy = np.where(moving, np.diff(vy, axis=1) / safe, al.es)
    kseg = _segment_of(s[:, :-1], v0[:, None] * al.t[None, :], "right")
    return _Polyline(v0, vx, vy, s, seg, mdx, mdy, kseg)


def _path(al: Aligned, line: _Polyline, a: float, b: float) -> _Path:
    vx, vy, s, seg, mdx, mdy = line.vx, line.vy, line.s, line.seg, line.mdx, line.mdy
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
    table_u, org_u = _bin_counts(np.where(mono[:, None], u, 0.0), _BIN)
    u_lo = np.minimum(u[:, :-1], u[:, 1:]) - eu
    u_hi = np.maximum(u[:, :-1], u[:, 1:]) + eu
    w_lo = np.minimum(w[:, :-1], w[:, 1:]) - ew
    w_hi = np.maximum(w[:, :-1], w[:, 1:]) + ew
    rx0, ry0 = rx[:, :-1], ry[:, :-1]
    tables = {
        "ch": ch,
        "sh": sh,
        "rx": rx0,
        "ry": ry0,
        "mdx": mdx,
        "mdy": mdy,
        "seg": seg,
        "s0": s[:, :-1],
        "s1": s[:, 1:],
        "v_e1": rx0 * ch + ry0 * sh,  # vertex on the ego axes
        "v_e2": ry0 * ch - rx0 * sh,
        "u_mid": 0.5 * (u_lo + u_hi),
        "u_half": 0.5 * (u_hi - u_lo),
        "w_mid": 0.5 * (w_lo + w_hi),
        "w_half": 0.5 * (w_hi - w_lo),
    }
    f4 = {k: np.ascontiguousarray(v, dtype=np.float32).ravel() for k, v in tables.items()}
    # 1 / motion along the ego axes
    f4["inv_e1"] = _inverse((ch * mdx + sh * mdy).astype(np.float32).ravel())
    f4["inv_e2"] = _inverse((ch * mdy - sh * mdx).astype(np.float32).ravel())
    # packed row-wise, so that one np.take gathers every table for a batch of segments
    box4 = np.stack([f4[k] for k in _BOX])
    rest4 = np.stack([f4[k] for k in _REST])
    return _Path(
        line=line,
        ux=ux,
        uy=uy,
        mono=mono,
        eu_max=eu.max(axis=1),
        u_lo=u_lo,
        u_hi=u_hi,
        w_lo=w_lo,
        w_hi=w_hi,
        table_u=table_u,
        org_u=org_u,
        box4=box4,
        rest4=rest4,
    )


def _contact_grid(al: Aligned, gx, gy, gc, gs, a: float, b: float) -> np.ndarray:
    """(N, P, T) contact of ego poses (N, T) (centre gx, gy; heading gc, gs) with the
    nominal phantom footprints: bounding discs first, separating axes for the rest."""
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


def _coasting(al: Aligned, line: _Polyline, a: float, b: float) -> np.ndarray:
    """(N, P) True where coasting at v0 along the path touches the prediction at some
    step (one pose per trajectory and step, shared by all predictions)."""
    n, steps = al.n, al.steps
    arc = line.v0[:, None] * al.t[None, :]
    nk = np.arange(n)[:, None] * steps + line.kseg

    def at(x):
        return x.ravel()[nk]

    sigma = np.minimum(arc - at(line.s[:, :-1]), at(line.seg))
    gx = at(line.vx[:, :-1]) + sigma * at(line.mdx)
    gy = at(line.vy[:, :-1]) + sigma * at(line.mdy)
    return _contact_grid(al, gx, gy, at(al.ec), at(al.es), a, b).any(axis=2)


def _intervals(al: Aligned, path: _Path, ci: np.ndarray, a: float, b: float):
    """Deceleration intervals of the (n, p, t) flat indices ci (sorted): arrays
    (n, p, t, slot, a_lo, a_hi) of up to two runs of contact per step."""
    p, steps = al.p, al.steps
    t = al.t
    cn, rem = np.divmod(ci, p * steps)
    cpi, ctt = np.divmod(rem, steps)
    pt = cpi * steps + ctt
    ux, uy = path.ux[cn], path.uy[cn]
    qx = al.px.ravel()[pt] - path.line.vx[cn, 0]
    qy = al.py.ravel()[pt] - path.line.vy[cn, 0]
    uc = qx * ux + qy * uy
    wc = qy * ux - qx * uy
    fc, fs = al.pc.ravel()[pt], al.ps.ravel()[pt]
    cpsi = np.abs(fc * ux + fs * uy)
    spsi = np.abs(fs * ux - fc * uy)
    pa, pb = 0.5 * al.pl[cpi], 0.5 * al.pw[cpi]
    pu = pa * cpsi + pb * spsi
    pw = pa * spsi + pb * cpsi

    # segment window per candidate from the u-range (monotone rows) and reachability: at
    # step t the ego is at an arc length <= v0 t, i.e. on a segment <= the coasting one
    reach_u = path.eu_max[cn] + pu
    k_lo = np.maximum(_lookup(path.table_u, path.org_u, cn, uc - reach_u, up=False) - 1, 0)
    k_hi = np.minimum(_lookup(path.table_u, path.org_u, cn, uc + reach_u, up=True) - 1, steps - 1)
    mono = path.mono[cn]
    k_lo = np.where(mono, k_lo, 0)
    k_hi = np.where(mono, k_hi, steps - 1)
    nt = cn * steps + ctt
    k_hi = np.minimum(k_hi, path.line.kseg.ravel()[nt])
    count = np.maximum(k_hi - k_lo + 1, 0)
    total = int(count.sum())
    empty = (np.zeros(0, np.int64),) * 4 + (np.zeros(0),) * 2
    if total == 0:
        return empty
    owner = np.repeat(np.arange(ci.size), count)
    nk = np.repeat(cn * steps + k_lo - (np.cumsum(count) - count), count)
    nk += np.arange(total)

    # The per-(candidate, segment) work runs in float32 (3x faster than float64 here) in
    # coordinates relative to each trajectory's start, i.e. within ~100 m: rounding is
    # ~1e-5 m, far below what EPS resolves. Box tests get a 1 mm margin so that rounding
    # never rejects a real contact.
    f4 = np.float32
    v0t_c = path.line.v0[cn] * t[ctt]
    c4 = np.stack([uc, wc, pu + 1e-3, pw + 1e-3, qx, qy, fc, fs, pa, pb, v0t_c]).astype(f4)

    box = np.take(path.box4, nk, axis=1)
    near = np.take(c4[:4], owner, axis=1)
    hit = np.abs(near[0] - box[0]) <= near[2] + box[1]
    hit &= np.abs(near[1] - box[2]) <= near[3] + box[3]
    sel = np.flatnonzero(hit)
    if sel.size == 0:
        return empty
    owner, nk = owner[sel], nk[sel]
    seg_tab = dict(zip(_REST, np.take(path.rest4, nk, axis=1), strict=True))
    cand = np.take(c4[4:], owner, axis=1)

    def per_nk(name: str) -> np.ndarray:
        return seg_tab[name]

    def per_cand(j: int) -> np.ndarray:  # j indexes c4's rows
        return cand[j - 4]

    # exact arc-length interval on each segment (separating axes, linear in sigma): on each
    # axis the projection p(sigma) = -(p0 + sigma q) must satisfy |p| <= r, i.e. sigma in
    # [c - h, c + h] with c = p0 / q, h = r / |q| (1/q from _inverse: huge where q = 0)
    hc, hs = per_nk("ch"), per_nk("sh")
    qx4, qy4 = per_cand(4), per_cand(5)
    fc4, fs4 = per_cand(6), per_cand(7)
    pa4, pb4 = per_cand(8), per_cand(9)
    a4, b4 = f4(a), f4(b)
    ct = hc * fc4
    ct += hs * fs4
    np.abs(ct, out=ct)
    st = hc * fs4
    st -= hs * fc4
    np.abs(st, out=st)
    seg4 = per_nk("seg")

    def axis(lo, hi, p0, inv, ainv, r):
        p0 *= inv
        r *= ainv
        if lo is None:
            lo = p0 - r
            np.maximum(lo, 0.0, out=lo)
            p0 += r
            hi = np.minimum(p0, seg4, out=p0)
            return lo, hi
        p0 -= r
        np.maximum(lo, p0, out=lo)
        p0 += r
        p0 += r
        np.minimum(hi, p0, out=hi)
        return lo, hi

    # ego axes: p0 = q.e - v.e, 1/q from the tables
    p0 = qx4 * hc
    p0 += qy4 * hs
    p0 -= per_nk("v_e1")
    r = pa4 * ct
    r += pb4 * st
    r += a4
    inv = per_nk("inv_e1")
    lo, hi = axis(None, None, p0, inv, np.abs(inv), r)
    p0 = qy4 * hc
    p0 -= qx4 * hs
    p0 -= per_nk("v_e2")
    r = pa4 * st
    r += pb4 * ct
    r += b4
    inv = per_nk("inv_e2")
    axis(lo, hi, p0, inv, np.abs(inv), r)
    # phantom axes: p0 = (q - vertex).f, q = motion.f
    dx = qx4 - per_nk("rx")
    dy = qy4 - per_nk("ry")
    mx, my = per_nk("mdx"), per_nk("mdy")
    q = mx * fc4
    q += my * fs4
    inv = _inverse(q)
    p0 = dx * fc4
    p0 += dy * fs4
    r = a4 * ct
    r += b4 * st
    r += pa4
    axis(lo, hi, p0, inv, np.abs(inv), r)
    q = my * fc4
    q -= mx * fs4
    inv = _inverse(q)
    p0 = dy * fc4
    p0 -= dx * fs4
    r = a4 * st
    r += b4 * ct
    r += pb4
    axis(lo, hi, p0, inv, np.abs(inv), r)

    s1 = per_nk("s0")
    s2 = s1 + hi
    s1 += lo
    # pieces reaching the segment's end end exactly at the next vertex, so that float32
    # rounding cannot open a spurious gap between adjacent pieces
    end = hi >= seg4
    np.maximum(s2, per_nk("s1") * end, out=s2)
    np.minimum(s2, per_cand(10), out=s2)
    keep = np.flatnonzero(s2 >= s1)
    if keep.size == 0:
        return empty
    s1, s2, owner = s1[keep], s2[keep], owner[keep]

    # merge contiguous pieces of one (n, p, t) into runs; two runs per step are kept apart
    # (a third or later one is merged into the second: conservative, and only possible on
    # paths that come back to the phantom)
    first = np.empty(owner.size, bool)
    first[0] = True
    np.not_equal(owner[1:], owner[:-1], out=first[1:])
    new_run = first.copy()
    new_run[1:] |= s1[1:] > s2[:-1] + f4(1e-6)
    run = np.cumsum(new_run, dtype=np.int32)
    run -= 1
    slot = np.maximum.accumulate(run * first)
    np.subtract(run, slot, out=slot)
    np.minimum(slot, 1, out=slot)
    key = owner * 2 + slot
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    r_s1 = np.minimum.reduceat(s1, starts).astype(np.float64)
    r_s2 = np.maximum.reduceat(s2, starts).astype(np.float64)
    r_own = owner[starts]

    # arc-length interval -> deceleration interval (s_b decreases monotonically with a);
    # arc lengths beyond v0 t (float32) are reached by coasting: exactly v0 t
    rv0, rt = path.line.v0[cn[r_own]], t[ctt[r_own]]
    reach = rv0 * rt
    r_s2 = np.where(r_s2 >= reach.astype(f4), reach, r_s2)
    still = reach <= 0.0
    a_lo = np.where(still, 0.0, _decel(r_s2, rv0, rt))
    a_hi = np.where(still, np.inf, _decel(r_s1, rv0, rt))
    return cn[r_own], cpi[r_own], ctt[r_own], slot[starts], a_lo, a_hi


def _chain_end(lo_d: np.ndarray, hi_d: np.ndarray) -> np.ndarray:
    """Smallest a >= 0 not covered by the closed intervals [lo_d, hi_d] (rows x slots;
    empty slots lo = inf): intervals sorted by lower end, cumulative max of upper ends."""
    order = np.argsort(lo_d, axis=1)
    lo_s = np.take_along_axis(lo_d, order, axis=1)
    hi_s = np.take_along_axis(hi_d, order, axis=1)
    reach = np.maximum.accumulate(hi_s, axis=1)
    gap = lo_s[:, 1:] > reach[:, :-1]
    j = np.where(gap.any(axis=1), np.argmax(gap, axis=1), lo_d.shape[1] - 1)
    end = reach[np.arange(lo_d.shape[0]), j]
    return np.where(lo_s[:, 0] > 0.0, 0.0, end)


def required_deceleration(al: Aligned) -> np.ndarray:
    """(N, P) smallest constant deceleration (m/s^2) from t = 0 that keeps trajectory n free
    of contact with prediction p's nominal footprint at every step; inf if none does."""
    n, p = al.n, al.p
    out = np.zeros((n, p))
    if n == 0 or p == 0:
        return out
    a, b = 0.5 * al.ego.length, 0.5 * al.ego.width
    line = _polyline(al)
    coast = _coasting(al, line, a, b)
    keep = np.flatnonzero(coast.any(axis=1))
    if keep.size == 0:
        return out
    # the exact work only for the trajectories whose coasting touches a prediction
    hits = np.flatnonzero(coast.ravel())
    per_traj = ("ex", "ey", "eh", "ev", "ec", "es", "ego_ok", "defined")
    sub = replace(al, **{f: getattr(al, f)[keep] for f in per_traj})
    line = _Polyline(*(getattr(line, f.name)[keep] for f in fields(_Polyline)))
    rows = np.searchsorted(keep, hits // p) * p + hits % p
    sub_out = np.zeros((keep.size, p))
    sub_out.ravel()[rows] = _required(sub, line, rows, a, b)
    out[keep] = sub_out
    return out


def _required(al: Aligned, line: _Polyline, rows: np.ndarray, a: float, b: float):
    """a_req of the (trajectory, prediction) rows (flat n * P + p, sorted) whose coasting
    touches the prediction."""
    p, steps = al.p, al.steps
    path = _path(al, line, a, b)
    # steps of those (trajectory, prediction) rows whose phantom box meets the path's box
    rn, rp = rows // p, rows % p
    pt = rp[:, None] * steps + np.arange(steps)[None, :]
    qx = al.px.ravel()[pt] - path.line.vx[rn, :1]
    qy = al.py.ravel()[pt] - path.line.vy[rn, :1]
    ux, uy = path.ux[rn, None], path.uy[rn, None]
    uc, wc = qx * ux + qy * uy, qy * ux - qx * uy
    fc, fs = al.pc.ravel()[pt], al.ps.ravel()[pt]
    pa, pb = 0.5 * al.pl[rp, None], 0.5 * al.pw[rp, None]
    cpsi, spsi = np.abs(fc * ux + fs * uy), np.abs(fs * ux - fc * uy)
    pu, pw = pa * cpsi + pb * spsi, pa * spsi + pb * cpsi
    near = (uc + pu >= path.u_lo.min(axis=1)[rn, None]) & (
        uc - pu <= path.u_hi.max(axis=1)[rn, None]
    )
    near &= (wc + pw >= path.w_lo.min(axis=1)[rn, None]) & (
        wc - pw <= path.w_hi.max(axis=1)[rn, None]
    )
    near &= al.step_ok[rp]
    r, tt = np.nonzero(near)
    ci = rows[r] * steps + tt  # flat (n, p, t) index, sorted

    i_n, i_p, i_t, i_slot, a_lo, a_hi = _intervals(al, path, ci, a, b)
    col = np.searchsorted(rows, i_n * p + i_p)
    lo_d = np.full((rows.size, 2 * steps), np.inf)
    hi_d = np.full((rows.size, 2 * steps), -np.inf)
    lo_d[col, i_t * 2 + i_slot] = a_lo
    hi_d[col, i_t * 2 + i_slot] = a_hi
    return _chain_end(lo_d, hi_d)
