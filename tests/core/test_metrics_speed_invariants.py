"""The pruned, float32 fast paths of the metrics agree with slow, unpruned references.

The brake threat number prunes (trajectory, prediction, step) candidates by bounding boxes,
limits each candidate to a window of path segments (chord-frame lookup, coasting segment)
and computes the per-segment intervals in float32. The reference below does none of that:
float64, every segment of every step, one Python loop per (trajectory, prediction, step).
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from test_metrics_btn import curved_case

from occluscope.core.metrics import evaluate, synthetic_case
from occluscope.core.metrics.aligned import Aligned
from occluscope.core.metrics.brake import required_deceleration
from occluscope.core.types import EgoParams

EGO = EgoParams()


def _sigma_interval(p0: float, q: float, r: float, lo: float, hi: float):
    """Narrow [lo, hi] to sigma with |p0 + sigma q| <= r."""
    if q == 0.0:
        return (lo, hi) if abs(p0) <= r else (1.0, 0.0)
    c, h = -p0 / q, r / abs(q)
    return max(lo, c - h), min(hi, c + h)


def reference_a_req(al: Aligned) -> np.ndarray:
    """(N, P) required deceleration by the documented path model, without any pruning."""
    a, b = 0.5 * al.ego.length, 0.5 * al.ego.width
    n, p, steps = al.n, al.p, al.steps
    out = np.zeros((n, p))
    for i in range(n):
        v0 = max(float(al.ev[i, 0]), 0.0)
        x, y = al.ex[i], al.ey[i]
        seg = np.hypot(np.diff(x), np.diff(y))
        ext = max(v0 * al.t[-1] - seg.sum(), 0.0)
        vx = np.r_[x, x[-1] + ext * al.ec[i, -1]]
        vy = np.r_[y, y[-1] + ext * al.es[i, -1]]
        seg = np.r_[seg, ext]
        s = np.r_[0.0, np.cumsum(seg)]
        for j in range(p):
            pa, pb = 0.5 * al.pl[j], 0.5 * al.pw[j]
            lo_d, hi_d = [], []
            coast_hit = False
            for k in range(steps):
                if not al.step_ok[j, k]:
                    continue
                tk, reach = al.t[k], v0 * al.t[k]
                qx, qy = al.px[j, k], al.py[j, k]
                fc, fs = al.pc[j, k], al.ps[j, k]
                pieces = []
                for g in range(steps):
                    hc, hs = al.ec[i, g], al.es[i, g]
                    if seg[g] > 1e-12:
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
                    s1, s2 = s[g] + lo, min(s[g] + hi, reach)
                    if hi >= lo and s2 >= s1:
                        pieces.append((s1, s2))
                runs: list[list[float]] = []
                for s1, s2 in pieces:
                    if runs and s1 <= runs[-1][1] + 1e-6 or len(runs) == 2:
                        runs[-1][0] = min(runs[-1][0], s1)
                        runs[-1][1] = max(runs[-1][1], s2)
                    else:
                        runs.append([s1, s2])
                for s1, s2 in runs:
                    if reach <= 0.0:
                        lo_d.append(0.0)
                        hi_d.append(math.inf)
                    else:
                        lo_d.append(_decel(s2, v0, tk))
                        hi_d.append(_decel(s1, v0, tk))
                # coasting pose of this step
                coast_hit |= any(s1 <= reach <= s2 for s1, s2 in runs)
            if not coast_hit:
                continue
            order = np.argsort(lo_d, kind="stable")
            reach_a = 0.0
            if lo_d[order[0]] > 0.0:
                continue
            for o in order:
                if lo_d[o] > reach_a:
                    break
                reach_a = max(reach_a, hi_d[o])
            out[i, j] = reach_a
    return out


def _decel(s: float, v0: float, t: float) -> float:
    if s <= 0.0:
        return math.inf
    if s >= v0 * t:
        return 0.0
    if s >= 0.5 * v0 * t:
        return 2.0 * (v0 * t - s) / (t * t)
    return v0 * v0 / (2.0 * s)


def _close(fast: np.ndarray, ref: np.ndarray) -> None:
    both_inf = np.isinf(fast) & np.isinf(ref)
    with np.errstate(invalid="ignore"):
        diff = np.where(both_inf, 0.0, np.abs(fast - ref))
    assert np.all(diff <= 1e-3), np.argwhere(diff > 1e-3)


@pytest.mark.parametrize("seed", range(4))
def test_btn_equals_unpruned_reference_on_curved_paths(seed):
    traj, preds = curved_case(seed)
    al = Aligned.build(traj, preds, EGO)
    _close(required_deceleration(al), reference_a_req(al))


@pytest.mark.parametrize("seed", range(3))
def test_btn_equals_unpruned_reference_on_the_benchmark_case(seed):
    traj, preds, ego = synthetic_case(n=24, t=30, p=4, seed=seed)
    al = Aligned.build(traj, preds, ego)
    ref = reference_a_req(al)
    assert (ref > 0).any()
    _close(required_deceleration(al), ref)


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
