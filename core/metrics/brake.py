"""Required deceleration of the brake threat number (BTN), exact and per trajectory.

Definition, per (trajectory, prediction) pair, against the prediction's nominal footprint:

* a_req = 0 if the trajectory itself never touches the prediction on the common steps (its
  TTC against it is inf).
* Otherwise the ego brakes with a constant deceleration a from the trajectory's own state one
  step ahead: the first step stays as planned, braking starts at arc length s1 = s(1) with
  speed v1 = max(v[1], 0) at time t[1], along the trajectory's own path. a_req is the smallest
  a that keeps the ego *behind* the contact at every later step t[k] > t[1]: with lo_k the
  lowest arc length ahead of s1 at which the ego rectangle would overlap the prediction's
  rectangle of step k, the ego must stay short of lo_k. With D = lo_k - s1 and
  tau = t[k] - t[1] that takes 0 if v1 tau <= D, 2 (v1 tau - D) / tau^2 if the ego is still
  moving at tau (D >= v1 tau / 2), else v1^2 / (2 D) (it stops short and stays); a_req is the
  largest of these over the steps. It is an infimum: braking with exactly a_req touches lo_k.
* a_req = inf if no braking avoids contact: contact at step 0 or 1 itself, or a step whose
  contact covers s1 (D = 0), e.g. a phantom that walks into a standing ego.

Braking harder never moves the ego forward, so a_req is monotone: of two trajectories from the
same state along the same path, the one that is slower at every step never needs more, as long
as the faster one touches the prediction (one that gets past first is contact-free: 0). Pieces
of contact entirely behind s1 are those the ego has already passed; they never count.

Path model: the polyline through the trajectory's positions, extended straight along the final
heading as far as braking from v1 can reach (coasting at v1 from t[1] to the horizon). On
segment k (point k to k+1; the last one is the extension) the ego has the trajectory's heading
at point k, so at every point the pose is the planned one. From s1 on the ego is on segments
1, 2, ...; a zero-length segment is its point with its own heading.

Computation: on a segment the projections of the separating-axis test are linear in the arc
length, so the set of contact arc lengths is an interval in closed form; lo_k is the start of
the first non-empty one. Only touching pairs are worked on (the contact mask is the one TTC
uses), and only steps and segments that bounding boxes and discs cannot rule out. A touching
step k >= 2 bounds lo_k by its own arc length s(k), so a trajectory that touches and is slower
than coasting at v1 always gets a_req > 0. One that runs ahead of coasting at v1 (it speeds
up, or v[1] = 0 while it moves) can touch with a_req = 0: not speeding up avoids the contact.

Two implementations compute a_req from the same batched arrays (`BrakeArrays`): a compiled
kernel (numba, plain loops) and its numpy twin, the oracle it is tested against; the twin is
used when compiled kernels are switched off (see `_jit`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from . import _jit
from .aligned import Aligned

# m, added to the bounding-disc radii of the pruning tests so that rounding never rules out a
# real contact; the exact test decides what is kept
_MARGIN = 1e-6


@dataclass(frozen=True)
class BrakeArrays:
    """Everything both implementations read, for R (trajectory, prediction) pairs that touch.

    Trajectories (M, ...) are the ones some pair uses: arc lengths s (M, T+1) of the path's
    vertices vx, vy (M, T+1); segment lengths seg, unit directions mdx, mdy and ego headings
    hc, hs (cos, sin) (M, T); speed v1 (M,). Predictions: centres px, py and headings pc, ps
    (P, T), half-sides pa, pb (P,), step_ok (P, T). Pairs: trajectory row traj and prediction
    pred (R,), contact (R, T) of the trajectory's own poses. Times t (T,) from t[0], ego
    half-sides a, b.
    """

    t: np.ndarray
    v1: np.ndarray
    s: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    seg: np.ndarray
    mdx: np.ndarray
    mdy: np.ndarray
    hc: np.ndarray
    hs: np.ndarray
    px: np.ndarray
    py: np.ndarray
    pc: np.ndarray
    ps: np.ndarray
    pa: np.ndarray
    pb: np.ndarray
    step_ok: np.ndarray
    traj: np.ndarray
    pred: np.ndarray
    contact: np.ndarray
    a: float
    b: float


def required_deceleration(al: Aligned, contact: np.ndarray) -> np.ndarray:
    """(N, P) a_req in m/s^2 (see the module docstring); contact (N, P, T) is the footprint
    contact of the trajectories' own poses with the nominal predictions."""
    n, p, steps = al.n, al.p, al.steps
    out = np.zeros((n, p))
    if n == 0 or p == 0:
        return out
    touch = contact.any(axis=2)
    if steps < 3:  # contact can only be at step 0 or 1, which braking cannot avoid
        out[touch] = np.inf
        return out
    rows = np.flatnonzero(touch)
    if rows.size == 0:
        return out
    out.ravel()[rows] = solve(brake_arrays(al, contact, rows))
    return out


def solve(arr: BrakeArrays) -> np.ndarray:
    """(R,) a_req of the pairs: the compiled kernel, or its numpy twin when kernels are off."""
    args = tuple(getattr(arr, f.name) for f in fields(arr))
    return a_req_kernel(*args) if _jit.enabled() else a_req_numpy(*args)


def brake_arrays(al: Aligned, contact: np.ndarray, rows: np.ndarray) -> BrakeArrays:
    """The batched arrays of the flat (n * P + p) pair indices rows (sorted); needs T >= 2."""
    p, steps = al.p, al.steps
    used, traj = np.unique(rows // p, return_inverse=True)
    if used.size == al.n:
        ex, ey, ec, es = al.ex, al.ey, al.ec, al.es
    else:
        ex, ey, ec, es = al.ex[used], al.ey[used], al.ec[used], al.es[used]
    v1 = np.maximum(al.ev[used, 1], 0.0)
    m = used.size
    seg = np.empty((m, steps))
    dx, dy = np.diff(ex, axis=1), np.diff(ey, axis=1)
    np.sqrt(dx * dx + dy * dy, out=seg[:, :-1])  # np.hypot is 5x slower here
    s = np.zeros((m, steps + 1))
    np.cumsum(seg[:, :-1], axis=1, out=s[:, 1:steps])
    seg[:, -1] = np.maximum(s[:, 1] + v1 * (al.t[-1] - al.t[1]) - s[:, steps - 1], 0.0)
    s[:, steps] = s[:, steps - 1] + seg[:, -1]
    vx = np.empty((m, steps + 1))
    vy = np.empty((m, steps + 1))
    vx[:, :steps], vy[:, :steps] = ex, ey
    vx[:, steps] = ex[:, -1] + seg[:, -1] * ec[:, -1]
    vy[:, steps] = ey[:, -1] + seg[:, -1] * es[:, -1]
    with np.errstate(divide="ignore", invalid="ignore"):
        mdx, mdy = np.diff(vx, axis=1) / seg, np.diff(vy, axis=1) / seg
    # zero-length segments point along their heading; the extension along the final heading
    # exactly, not along the rounded difference
    still = seg == 0.0
    still[:, -1] = True
    if still.any():
        mdx[still], mdy[still] = ec[still], es[still]
    c = np.ascontiguousarray
    return BrakeArrays(
        t=c(al.t, dtype=np.float64),
        v1=c(v1),
        s=s,
        vx=vx,
        vy=vy,
        seg=seg,
        mdx=c(mdx),
        mdy=c(mdy),
        hc=c(ec),
        hs=c(es),
        px=c(al.px),
        py=c(al.py),
        pc=c(al.pc),
        ps=c(al.ps),
        pa=c(0.5 * al.pl),
        pb=c(0.5 * al.pw),
        step_ok=c(al.step_ok),
        traj=c(traj.astype(np.int64)),
        pred=c((rows % p).astype(np.int64)),
        contact=c(contact.reshape(-1, steps)[rows]),
        a=float(0.5 * al.ego.length),
        b=float(0.5 * al.ego.width),
    )


# ------------------------------------------------------------------------- numpy twin


def _decel(d: np.ndarray, v1: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Smallest constant deceleration from speed v1 that keeps the ego short of the arc
    distance d > 0 at time tau > 0 after the start of braking; inf for d <= 0."""
    reach = v1 * tau
    with np.errstate(divide="ignore", invalid="ignore"):
        rolling = 2.0 * (reach - d) / (tau * tau)
        stopped = v1 * v1 / (2.0 * d)
    out = np.where(d >= 0.5 * reach, rolling, stopped)
    out = np.where(d >= reach, 0.0, out)
    return np.where(d <= 0.0, np.inf, out)


def _axis(lo, hi, p0, q, r):
    """Narrow the arc interval [lo, hi] on a segment to sigma with |p0 - sigma q| <= r."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        up = (p0 + r) / q
        down = (p0 - r) / q
    pos = q > 0.0
    lo_q = np.where(pos, down, up)
    hi_q = np.where(pos, up, down)
    still = np.flatnonzero(q == 0.0)  # the projection does not move: all or nothing
    if still.size:
        inside = np.abs(p0[still]) <= r[still]
        lo_q[still] = np.where(inside, -np.inf, np.inf)
        hi_q[still] = np.where(inside, np.inf, -np.inf)
    return np.maximum(lo, lo_q), np.minimum(hi, hi_q)


def _count_below(rows: np.ndarray, q: np.ndarray, side: str) -> np.ndarray:
    """Row-wise searchsorted: #{j : rows[r, j] < q[r, i]} (side "left") or <= ("right") for
    rows sorted along axis 1, in one global search thanks to per-row offsets. The offsets
    round the comparison to ~1e-9 m: for pruning windows with a margin, not for decisions."""
    m, width = rows.shape[1], float(np.ptp(rows, axis=1).max(initial=0.0)) + 1.0
    lo = rows[:, :1]
    off = np.arange(rows.shape[0], dtype=np.float64)[:, None] * (2.0 * width)
    qq = np.clip(q - lo, -0.5, width - 0.5) + off
    idx = np.searchsorted((rows - lo + off).ravel(), qq.ravel(), side=side).reshape(q.shape)
    return idx - (np.arange(rows.shape[0]) * m)[:, None]


def _chord(vx, vy, hc, hs):
    """Coordinates u (M, T+1) of the path's vertices along its chord (first to last vertex;
    the start heading for closed paths), the chord's direction and whether u is monotone."""
    cx, cy = vx[:, -1] - vx[:, 0], vy[:, -1] - vy[:, 0]
    chord = np.hypot(cx, cy)
    ok = chord > 1e-9
    ux = np.where(ok, cx / np.where(ok, chord, 1.0), hc[:, 0])
    uy = np.where(ok, cy / np.where(ok, chord, 1.0), hs[:, 0])
    u = (vx - vx[:, :1]) * ux[:, None] + (vy - vy[:, :1]) * uy[:, None]
    return u, ux, uy, np.all(np.diff(u, axis=1) >= 0.0, axis=1)


def segment_interval(qx, qy, fc, fs, pa, pb, vx, vy, mx, my, hc, hs, seg, a, b):
    """Arc interval (lo, hi) along a segment (start vx, vy, unit direction mx, my, length
    seg, ego heading hc, hs) on which the ego rectangle (half-sides a, b) overlaps the
    rectangle centred at qx, qy (heading fc, fs, half-sides pa, pb); empty where lo > hi.
    Separating axes: the ego's two and the other rectangle's two."""
    ct = np.abs(hc * fc + hs * fs)
    st = np.abs(hc * fs - hs * fc)
    dx = qx - vx
    dy = qy - vy
    lo = np.zeros_like(dx)
    hi = seg + lo
    lo, hi = _axis(lo, hi, dx * hc + dy * hs, mx * hc + my * hs, a + pa * ct + pb * st)
    lo, hi = _axis(lo, hi, dy * hc - dx * hs, my * hc - mx * hs, b + pa * st + pb * ct)
    lo, hi = _axis(lo, hi, dx * fc + dy * fs, mx * fc + my * fs, pa + a * ct + b * st)
    lo, hi = _axis(lo, hi, dy * fc - dx * fs, my * fc - mx * fs, pb + a * st + b * ct)
    return lo, hi


def a_req_numpy(
    t, v1, s, vx, vy, seg, mdx, mdy, hc, hs, px, py, pc, ps, pa, pb, step_ok, traj, pred,
    contact, a, b,
):  # fmt: skip
    """(R,) a_req of the pairs, vectorised over (pair, step, segment) candidates."""
    steps = t.shape[0]
    rn, rp = traj, pred
    s1 = s[rn, 1]
    out = np.where(contact[:, 0] | contact[:, 1], np.inf, 0.0)
    # (pair, step) candidates: steps 2.. of defined prediction steps
    ks = np.arange(2, steps)
    tau = t[ks] - t[1]
    live = step_ok[rp][:, ks] & np.isfinite(out)[:, None]
    reach = v1[rn][:, None] * tau[None, :]
    limit = s1[:, None] + reach
    # a touching step bounds lo_k by its own point s(k)
    touch = contact[:, ks] & live
    anchor = np.where(touch, s[rn][:, ks] - s1[:, None], np.inf)
    best = _decel(anchor, v1[rn][:, None], tau[None, :]).max(axis=1, initial=0.0)
    # segments 1 .. g_hi start within the reach (at s1 for a standing ego); past a touching
    # step k they cannot lower lo_k below s(k)
    g_hi = (s[rn, None, :steps] <= limit[:, :, None]).sum(axis=2) - 1
    g_hi = np.where(touch, np.minimum(g_hi, ks[None, :] - 1), g_hi)
    # prune (pair, step) by the box of the vertices 1 .. g_hi + 1 of the path
    rad = np.hypot(a, b) + np.hypot(pa, pb)[rp] + _MARGIN
    qx, qy = px[rp][:, ks], py[rp][:, ks]
    cand = live & (g_hi >= 1)
    last = np.clip(g_hi, 0, steps - 1)
    for v, q in ((vx, qx), (vy, qy)):
        lo_v = np.take_along_axis(np.minimum.accumulate(v[rn, 1:], axis=1), last, axis=1)
        hi_v = np.take_along_axis(np.maximum.accumulate(v[rn, 1:], axis=1), last, axis=1)
        cand &= (q >= lo_v - rad[:, None]) & (q <= hi_v + rad[:, None])
    # segment window g_lo .. g_hi near the phantom along the chord (start to end of the path),
    # where the path runs monotonically along it
    g_lo = np.ones_like(g_hi)
    u, ux, uy, mono = _chord(vx, vy, hc, hs)
    mono = mono[rn]
    if mono.any():
        um = u[rn[mono]]
        uq = (qx[mono] - vx[rn[mono], :1]) * ux[rn[mono], None]
        uq += (qy[mono] - vy[rn[mono], :1]) * uy[rn[mono], None]
        rm = rad[mono][:, None]
        g_lo[mono] = np.maximum(_count_below(um[:, 1:], uq - rm, "left"), 1)
        near_end = _count_below(um[:, :steps], uq + rm, "right") - 1
        g_hi[mono] = np.minimum(g_hi[mono], near_end)
    cand &= g_hi >= g_lo
    # skip steps that cannot exceed what the touching steps already require: on the window
    # D >= s(g_lo) - s1
    bound = _decel(np.take_along_axis(s[rn], g_lo, axis=1) - s1[:, None], v1[rn][:, None], tau)
    cand &= bound > best[:, None]
    ci, ck = np.nonzero(cand)
    start = g_lo[ci, ck]
    count = g_hi[ci, ck] - start + 1
    total = int(count.sum())
    if total == 0:
        return np.maximum(out, best)
    # lo_k is the start of the first non-empty interval in segment order: wave j tests segment
    # start + j of every (pair, step) not resolved yet
    seg_tab = np.stack([x[:, :steps].ravel() for x in (vx, vy, mdx, mdy, hc, hs, seg, s)], axis=1)
    ph_tab = np.stack([x.ravel() for x in (px, py, pc, ps)], axis=1)
    base_ng = rn[ci] * steps + start
    flat_pk = rp[ci] * steps + ks[ck]
    rad2 = rad[ci] * rad[ci]
    pa_c, pb_c = pa[rp[ci]], pb[rp[ci]]
    dmin = np.full(ci.size, np.inf)
    todo = np.arange(ci.size)
    for j in range(int(count.max())):
        todo = todo[(count[todo] > j) & (dmin[todo] == np.inf)]
        if todo.size == 0:
            break
        sr = np.take(seg_tab, base_ng[todo] + j, axis=0)
        ph = np.take(ph_tab, flat_pk[todo], axis=0)
        x0, y0, mx, my, sg = sr[:, 0], sr[:, 1], sr[:, 2], sr[:, 3], sr[:, 6]
        qxc, qyc = ph[:, 0], ph[:, 1]
        # bounding disc of the ego against the segment first
        along = np.clip((qxc - x0) * mx + (qyc - y0) * my, 0.0, sg)
        ddx = qxc - (x0 + along * mx)
        ddy = qyc - (y0 + along * my)
        near = np.flatnonzero(ddx * ddx + ddy * ddy <= rad2[todo])
        if near.size == 0:
            continue
        sr, ph, o = sr[near], ph[near], todo[near]
        lo, hi = segment_interval(
            ph[:, 0], ph[:, 1], ph[:, 2], ph[:, 3], pa_c[o], pb_c[o],
            sr[:, 0], sr[:, 1], sr[:, 2], sr[:, 3], sr[:, 4], sr[:, 5], sr[:, 6], a, b,
        )  # fmt: skip
        hit = lo <= hi
        dmin[o[hit]] = (sr[hit, 7] + lo[hit]) - s1[ci[o[hit]]]
    value = _decel(dmin, v1[rn[ci]], tau[ck])
    np.maximum.at(best, ci, value)
    return np.maximum(out, best)


# ------------------------------------------------------------------------ the kernel


def _example() -> tuple:
    """Small arrays of the kernel's types, to compile it."""
    steps, m, p = 4, 1, 1
    z = np.zeros
    return (
        np.arange(steps) * 0.1, z(m), z((m, steps + 1)), z((m, steps + 1)), z((m, steps + 1)),
        z((m, steps)), np.ones((m, steps)), z((m, steps)), np.ones((m, steps)), z((m, steps)),
        z((p, steps)), z((p, steps)), np.ones((p, steps)), z((p, steps)), np.ones(p),
        np.ones(p), np.ones((p, steps), bool), z(1, np.int64), z(1, np.int64),
        z((1, steps), bool), 1.0, 1.0,
    )  # fmt: skip


@_jit.jit(example=_example)
def a_req_kernel(
    t, v1, s, vx, vy, seg, mdx, mdy, hc, hs, px, py, pc, ps, pa, pb, step_ok, traj, pred,
    contact, a, b,
):  # fmt: skip
    """(R,) a_req of the pairs; the same arithmetic as a_req_numpy, one pair at a time.

    The touching steps' own points give a first a_req. Then per step the segments are
    scanned in order of arc length: the first non-empty interval is the lowest contact, so
    the scan stops there, at the reach, at the step's own contact point, or where a contact
    could no longer require more than the a_req found so far (to rounding)."""
    steps = t.shape[0]
    out = np.zeros(traj.shape[0])
    re = np.sqrt(a * a + b * b)
    for r in range(traj.shape[0]):
        if contact[r, 0] or contact[r, 1]:
            out[r] = np.inf
            continue
        n, p = traj[r], pred[r]
        s1, v = s[n, 1], v1[n]
        rad = re + np.sqrt(pa[p] * pa[p] + pb[p] * pb[p]) + _MARGIN
        rad2 = rad * rad
        qa, qb = pa[p], pb[p]
        best = 0.0
        for k in range(2, steps):
            if contact[r, k] and step_ok[p, k]:
                best = max(best, _decel_scalar(s[n, k] - s1, v, t[k] - t[1]))
        # late steps first: they tend to need the most, which lets the cut skip earlier ones
        for k in range(steps - 1, 1, -1):
            if not step_ok[p, k] or best == np.inf:
                continue
            tau = t[k] - t[1]
            reach = v * tau
            limit = s1 + reach
            dmin = np.inf
            if contact[r, k]:
                dmin = s[n, k] - s1
            # contact at D >= cut cannot require more than best
            if best == 0.0:
                cut = np.inf
            elif best * tau >= v:
                cut = v * v / (2.0 * best)
            else:
                cut = reach - 0.5 * best * tau * tau
            qx, qy, fc, fs = px[p, k], py[p, k], pc[p, k], ps[p, k]
            g = 0
            while g < steps - 1:
                g += 1
                sg = s[n, g]
                if not sg <= limit or sg - s1 >= min(dmin, cut):
                    break
                x0, y0, mx, my, sl = vx[n, g], vy[n, g], mdx[n, g], mdy[n, g], seg[n, g]
                dx = qx - x0
                dy = qy - y0
                d2 = dx * dx + dy * dy
                if d2 > rad2:
                    # the path moves at most its arc length away from this vertex: segments
                    # that end before sg + |d| - rad stay farther than rad from the phantom
                    jump = sg + np.sqrt(d2) - rad
                    if jump > limit or jump - s1 >= min(dmin, cut):
                        break  # no contact short of jump, and none beyond it can count
                    if s[n, g + 1] < jump:
                        while g < steps - 1 and s[n, g + 2] < jump:
                            g += 1
                        continue
                along = min(max(dx * mx + dy * my, 0.0), sl)
                ddx = qx - (x0 + along * mx)
                ddy = qy - (y0 + along * my)
                if ddx * ddx + ddy * ddy > rad2:
                    continue
                gc, gs = hc[n, g], hs[n, g]
                ct = abs(gc * fc + gs * fs)
                st = abs(gc * fs - gs * fc)
                lo, hi = _narrow(
                    0.0, sl, dx * gc + dy * gs, mx * gc + my * gs, a + qa * ct + qb * st
                )
                lo, hi = _narrow(
                    lo, hi, dy * gc - dx * gs, my * gc - mx * gs, b + qa * st + qb * ct
                )
                lo, hi = _narrow(lo, hi, dx * fc + dy * fs, mx * fc + my * fs, qa + a * ct + b * st)
                lo, hi = _narrow(lo, hi, dy * fc - dx * fs, my * fc - mx * fs, qb + a * st + b * ct)
                if lo <= hi:
                    d = (sg + lo) - s1
                    if d < dmin:
                        dmin = d
                    break
            if dmin < np.inf:
                best = max(best, _decel_scalar(dmin, v, tau))
        out[r] = best
    return out


@_jit.jit()
def _narrow(lo, hi, p0, q, r):
    """_axis for one segment, the same arithmetic."""
    if q > 0.0:
        return max(lo, (p0 - r) / q), min(hi, (p0 + r) / q)
    if q < 0.0:
        return max(lo, (p0 + r) / q), min(hi, (p0 - r) / q)
    if abs(p0) <= r:
        return lo, hi
    return lo, -np.inf


@_jit.jit()
def _decel_scalar(d, v1, tau):
    """_decel for one value, the same arithmetic."""
    reach = v1 * tau
    if d <= 0.0:
        return np.inf
    if d >= reach:
        return 0.0
    if d >= 0.5 * reach:
        return 2.0 * (reach - d) / (tau * tau)
    return v1 * v1 / (2.0 * d)
