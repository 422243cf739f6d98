"""The pruned fast paths of the metrics agree with slow, unpruned references.

The brake threat number prunes (trajectory, prediction, step) candidates by bounding boxes,
limits each candidate to a window of path segments (chord-frame search, reach, the step's own
contact point) and stops at the first segment in contact. The reference below does none of
that: every segment of every step, one Python loop per (trajectory, prediction, step), the
definition as written (lowest contact arc ahead of s(1) per step).
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from test_metrics_btn import curved_case

from occluscope.core.metrics import Context, evaluate, synthetic_case
from occluscope.core.metrics.aligned import Aligned
from occluscope.core.metrics.brake import required_deceleration
from occluscope.core.metrics.geometry import rect_overlap
from occluscope.core.types import EgoParams

EGO = EgoParams()


def _sigma_interval(p0: float, q: float, r: float, lo: float, hi: float):
    """Narrow [lo, hi] to sigma with |p0 + sigma q| <= r."""
    if q == 0.0:
        return (lo, hi) if abs(p0) <= r else (1.0, 0.0)
    c, h = -p0 / q, r / abs(q)
    return max(lo, c - h), min(hi, c + h)


def reference_a_req(al: Aligned) -> np.ndarray:
    """(N, P) required deceleration by the documented definition, without any pruning."""
    a, b = 0.5 * al.ego.length, 0.5 * al.ego.width
    n, p, steps = al.n, al.p, al.steps
    t = al.t
    out = np.zeros((n, p))
    for i in range(n):
        v1 = max(float(al.ev[i, 1]), 0.0)
        x, y = al.ex[i], al.ey[i]
        seg = np.hypot(np.diff(x), np.diff(y))
        arc = np.r_[0.0, np.cumsum(seg)]
        ext = max(arc[1] + v1 * (t[-1] - t[1]) - arc[-1], 0.0)
        vx = np.r_[x, x[-1] + ext * al.ec[i, -1]]
        vy = np.r_[y, y[-1] + ext * al.es[i, -1]]
        seg = np.r_[seg, ext]
        s = np.r_[0.0, np.cumsum(seg)]
        s1 = s[1]
        for j in range(p):
            pa, pb = 0.5 * al.pl[j], 0.5 * al.pw[j]
            own = [
                bool(
                    rect_overlap(
                        al.px[j, k] - x[k], al.py[j, k] - y[k], al.ec[i, k], al.es[i, k],
                        a, b, al.pc[j, k], al.ps[j, k], pa, pb,
                    )
                )
                and al.step_ok[j, k]
                for k in range(steps)
            ]  # fmt: skip
            if not any(own):
                continue
            if own[0] or own[1]:
                out[i, j] = math.inf
                continue
            best = 0.0
            for k in range(2, steps):
                if not al.step_ok[j, k]:
                    continue
                qx, qy = al.px[j, k], al.py[j, k]
                fc, fs = al.pc[j, k], al.ps[j, k]
                lowest = math.inf
                for g in range(1, steps):
                    hc, hs = al.ec[i, g], al.es[i, g]
                    if seg[g] > 0.0:
                        mx, my = (vx[g + 1] - vx[g]) / seg[g], (vy[g + 1] - vy[g]) / seg[g]
                    else:
                        mx, my = hc, hs
                    ct, st = abs(hc * fc + hs * fs), abs(hc * fs - hs * fc)
                    dx, dy = vx[g] - qx, vy[g] - qy
                    lo, hi = 0.0, seg[g]
                    for (ux, uy), r in (
                        ((hc, hs), a + pa * ct + pb * st),
                        ((-hs, hc), b + pa * st + pb * ct),
                        ((fc, fs), pa + a * ct + b * st),
                        ((-fs, fc), pb + a * st + b * ct),
                    ):
                        lo, hi = _sigma_interval(dx * ux + dy * uy, mx * ux + my * uy, r, lo, hi)
                    if lo <= hi:
                        lowest = min(lowest, s[g] + lo)
                if lowest < math.inf:
                    best = max(best, _decel(lowest - s1, v1, t[k] - t[1]))
            out[i, j] = best
    return out


def _decel(d: float, v1: float, tau: float) -> float:
    if d <= 0.0:
        return math.inf
    if d >= v1 * tau:
        return 0.0
    if d >= 0.5 * v1 * tau:
        return 2.0 * (v1 * tau - d) / (tau * tau)
    return v1 * v1 / (2.0 * d)


def _fast(al: Aligned) -> np.ndarray:
    return required_deceleration(al, Context(al).get("contact").mask)


def _close(fast: np.ndarray, ref: np.ndarray) -> None:
    both_inf = np.isinf(fast) & np.isinf(ref)
    with np.errstate(invalid="ignore"):
        diff = np.where(both_inf, 0.0, np.abs(fast - ref))
    scale = np.where(both_inf, 1.0, np.maximum(np.abs(ref), 1.0))
    assert np.all(diff <= 1e-9 * scale), np.argwhere(diff > 1e-9 * scale)


@pytest.mark.parametrize("seed", range(4))
def test_btn_equals_unpruned_reference_on_curved_paths(seed):
    traj, preds = curved_case(seed)
    al = Aligned.build(traj, preds, EGO)
    _close(_fast(al), reference_a_req(al))


@pytest.mark.parametrize("seed", range(3))
def test_btn_equals_unpruned_reference_on_the_benchmark_case(seed):
    traj, preds, ego = synthetic_case(n=24, t=30, p=4, seed=seed)
    al = Aligned.build(traj, preds, ego)
    ref = reference_a_req(al)
    assert (ref > 0).any()
    _close(_fast(al), ref)


def test_no_runtime_warnings_on_degenerate_trajectories():
    """Stopped ego (v0 = 0), zero-length segments, standing-still tails and ignored phantom
    steps must not make numpy warn (overflow in casts, inf - inf)."""
    traj, preds, ego = synthetic_case(n=40, t=30, p=4, seed=5)
    x = traj.x.copy()
    v = traj.v.copy()
    x[:10] = x[:10, :1]  # standing still the whole horizon
    v[:10] = 0.0
    x[10:20, 15:] = x[10:20, 15:16]  # stops half way
    px = preds.x.copy()
    px[1, 20:] = np.nan  # a trace that leaves the road network
    traj = type(traj)(t=traj.t, x=x, y=traj.y, heading=traj.heading, v=v, a=traj.a)
    preds = dataclasses.replace(preds, x=px)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        table = evaluate(traj, preds, ego)
    assert np.all(table.column("btn")[:10] >= 0.0)
