"""Brake threat number against a brute-force braking simulation with shapely.

The brute force re-implements the documented path model independently: the polyline
through the trajectory's points, extended straight along the final heading; on segment k
the ego has the trajectory's heading at point k. Braking with constant a from v0 puts the
ego at arc length v0 t - a t^2 / 2 (v0^2 / (2 a) after stopping).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from occluscope.core.metrics import evaluate
from occluscope.core.metrics.aligned import Aligned
from occluscope.core.metrics.brake import required_deceleration
from occluscope.core.types import AgentType, EgoParams, PhantomPredictions, TrajectoryBatch

EGO = EgoParams()


def rectangles(x, y, h, length, width) -> np.ndarray:
    c, s = np.cos(h), np.sin(h)
    a, b = length / 2, width / 2
    corners = [(a, b), (-a, b), (-a, -b), (a, -b)]
    pts = np.stack(
        [np.stack([x + c * u - s * v, y + s * u + c * v], axis=-1) for u, v in corners], axis=-2
    )
    return shapely.polygons(pts)


def braked_poses(tx, ty, th, v0, t, a):
    """(G, T) ego poses along the path for decelerations a (G,)."""
    seg = np.hypot(np.diff(tx), np.diff(ty))
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    a = np.asarray(a, float)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_stop = np.where(a > 0, v0 / a, np.inf)
        s = np.where(t[None] < t_stop, v0 * t[None] - 0.5 * a * t[None] ** 2, v0**2 / (2 * a))
    k = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(tx) - 1)
    beyond = k == len(tx) - 1
    kk = np.minimum(k, len(tx) - 2)
    dirx = np.where(seg > 0, np.diff(tx) / np.where(seg > 0, seg, 1), np.cos(th[:-1]))
    diry = np.where(seg > 0, np.diff(ty) / np.where(seg > 0, seg, 1), np.sin(th[:-1]))
    ds = s - arc[kk]
    x = np.where(beyond, tx[-1] + (s - arc[-1]) * np.cos(th[-1]), tx[kk] + ds * dirx[kk])
    y = np.where(beyond, ty[-1] + (s - arc[-1]) * np.sin(th[-1]), ty[kk] + ds * diry[kk])
    h = np.where(beyond, th[-1], th[kk])
    return x, y, h


def in_contact(traj: TrajectoryBatch, preds: PhantomPredictions, i: int, j: int, a) -> np.ndarray:
    """(G,) True where braking with a[g] touches prediction j at some step."""
    t = traj.t
    x, y, h = braked_poses(traj.x[i], traj.y[i], traj.heading[i], max(traj.v[i, 0], 0.0), t, a)
    ego = rectangles(x, y, h, EGO.length, EGO.width)
    ph = rectangles(preds.x[j], preds.y[j], preds.heading[j], preds.length[j], preds.width[j])
    return shapely.intersects(ego, ph[None, :]).any(axis=1)


def curved_case(seed: int):
    """Trajectories with curvature and speed changes, phantoms near their paths."""
    rng = np.random.default_rng(seed)
    steps, dt = 30, 0.1
    t = np.arange(steps) * dt
    n = 6
    v0 = rng.uniform(4, 12, n)
    acc = rng.uniform(-3, 2, n)
    v = np.maximum(v0[:, None] + acc[:, None] * t, 0.3)
    kappa = rng.uniform(-0.12, 0.12, n)
    heading = rng.uniform(-0.5, 0.5, n)[:, None] + np.cumsum(kappa[:, None] * v * dt, axis=1)
    x = np.cumsum(v * np.cos(heading) * dt, axis=1) - v[:, :1] * dt
    y = np.cumsum(v * np.sin(heading) * dt, axis=1)
    traj = TrajectoryBatch(t=t, x=x, y=y, heading=heading, v=v, a=np.zeros_like(x))
    p = 3
    anchor = rng.integers(5, steps, p)
    row = rng.integers(0, n, p)
    px0 = x[row, anchor] + rng.uniform(-3, 3, p)
    py0 = y[row, anchor] + rng.uniform(-3, 3, p)
    ph = rng.uniform(-np.pi, np.pi, p)
    pv = rng.uniform(0, 3, p)
    length = np.array([0.5, 2.0, 4.8])
    width = np.array([0.5, 0.9, 2.0])
    shape = (p, steps)
    preds = PhantomPredictions(
        t=t,
        agent=np.arange(p),
        spawn=np.arange(p),
        kind=[int(AgentType.PEDESTRIAN), int(AgentType.BICYCLE), int(AgentType.CAR)],
        length=length,
        width=width,
        x=px0[:, None] + pv[:, None] * np.cos(ph)[:, None] * t,
        y=py0[:, None] + pv[:, None] * np.sin(ph)[:, None] * t,
        heading=np.broadcast_to(ph[:, None], shape),
        v=np.broadcast_to(pv[:, None], shape),
        cov=np.broadcast_to(np.eye(2) * 0.01, shape + (2, 2)),
        occ_length=np.broadcast_to(length[:, None], shape),
        occ_width=np.broadcast_to(width[:, None], shape),
    )
    return traj, preds


@pytest.mark.parametrize("seed", range(8))
def test_required_deceleration_is_the_smallest_contact_free_one(seed):
    traj, preds = curved_case(seed)
    a_req = required_deceleration(Aligned.build(traj, preds, EGO))
    checked = 0
    for i in range(traj.n):
        for j in range(preds.n):
            a = a_req[i, j]
            below = np.arange(0.0, min(a, 60.0) - 0.02, 0.01)
            if below.size:  # everything below a_req (to 0.02 m/s^2) touches
                assert in_contact(traj, preds, i, j, below).all(), (i, j, a)
            if math.isfinite(a):  # just above it the ego gets through
                above = in_contact(traj, preds, i, j, a + np.array([1e-4, 0.005, 0.01, 0.02]))
                assert not above.all(), (i, j, a)
            checked += a > 0
    assert checked > 0  # the cases do contain conflicts


def test_btn_metric_is_max_over_predictions():
    traj, preds = curved_case(3)
    al = Aligned.build(traj, preds, EGO)
    a_req = required_deceleration(al)
    table = evaluate(traj, preds, EGO, ["btn"])
    np.testing.assert_allclose(table.column("btn"), a_req.max(axis=1) / EGO.max_decel)
    hit = a_req.max(axis=1) > 0
    np.testing.assert_array_equal(table.worst_of("btn")[hit], a_req.argmax(axis=1)[hit])
    assert np.all(table.worst_of("btn")[~hit] == -1)
