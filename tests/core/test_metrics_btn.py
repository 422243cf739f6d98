"""Brake threat number against an independent braking simulation with shapely.

The oracle re-implements the documented path model: the polyline through the trajectory's
points, extended straight along the final heading as far as coasting at v[1] from t[1]
reaches; on segment k the ego has the trajectory's heading at point k. Braking with constant a
from s(1) at v1 = v[1] puts the ego at s(1) + v1 tau - a tau^2 / 2 (s(1) + v1^2 / (2 a) once
stopped), tau = t - t[1]. It keeps the ego behind the contact at step k when the area the ego
sweeps from s(1) to there misses the prediction's footprint of step k; a rectangle moving
along a segment with fixed heading sweeps the convex hull of its two end positions.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from occluscope.core.metrics import Context, evaluate
from occluscope.core.metrics.aligned import Aligned
from occluscope.core.metrics.brake import required_deceleration
from occluscope.core.types import AgentType, EgoParams, PhantomPredictions, TrajectoryBatch

EGO = EgoParams()
A_MAX = EGO.max_decel
REFERENCE_CAP = 5.0 / 11.5  # the reference implementation's largest BTN (5 m/s^2 search cap)


def rectangles(x, y, h, length, width) -> np.ndarray:
    c, s = np.cos(h), np.sin(h)
    a, b = length / 2, width / 2
    corners = [(a, b), (-a, b), (-a, -b), (a, -b)]
    pts = np.stack(
        [np.stack([x + c * u - s * v, y + s * u + c * v], axis=-1) for u, v in corners], axis=-2
    )
    return shapely.polygons(pts)


def a_req_and_contact(traj: TrajectoryBatch, preds: PhantomPredictions, ego: EgoParams = EGO):
    """(N, P) a_req and (N, P) whether the trajectory touches the prediction (ttc finite)."""
    ctx = Context(Aligned.build(traj, preds, ego))
    mask = ctx.get("contact").mask
    return required_deceleration(ctx.al, mask), mask.any(axis=2)


class Sweep:
    """The braking simulation of trajectory i against prediction j."""

    def __init__(self, traj, preds, i, j, ego=EGO):
        t = traj.t - traj.t[0]
        x, y, h = traj.x[i], traj.y[i], traj.heading[i]
        self.t, self.v1, self.ego = t, max(float(traj.v[i, 1]), 0.0), ego
        seg = np.hypot(np.diff(x), np.diff(y))
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        ext = max(arc[1] + self.v1 * (t[-1] - t[1]) - arc[-1], 0.0)
        self.vx = np.r_[x, x[-1] + ext * math.cos(h[-1])]
        self.vy = np.r_[y, y[-1] + ext * math.sin(h[-1])]
        self.arc = np.r_[arc, arc[-1] + ext]
        self.h = np.asarray(h, float)
        seg = np.diff(self.arc)
        ok = seg > 0
        self.dx = np.where(ok, np.diff(self.vx) / np.where(ok, seg, 1), np.cos(self.h))
        self.dy = np.where(ok, np.diff(self.vy) / np.where(ok, seg, 1), np.sin(self.h))
        finite = np.isfinite(preds.x[j]) & np.isfinite(preds.y[j]) & np.isfinite(preds.heading[j])
        self.steps = [k for k in range(2, len(t)) if finite[k]]
        ph = rectangles(preds.x[j], preds.y[j], preds.heading[j], preds.length[j], preds.width[j])
        self.ph = ph
        own = rectangles(x, y, h, ego.length, ego.width)
        hit = np.zeros(len(t), bool)
        hit[finite] = shapely.intersects(own[finite], ph[finite])
        self.touches, self.early = bool(hit.any()), bool(hit[0] or hit[1])
        # whole segments g >= 1 swept, against each step's footprint: [k, g]
        g = np.arange(1, len(self.h))
        self.full = np.zeros((len(t), len(self.h)), bool)
        for k in self.steps:
            self.full[k, 1:] = shapely.intersects(self._hull(g, self.arc[g + 1]), ph[k])

    def _rect(self, g, s):
        sig = s - self.arc[g]
        return self.vx[g] + sig * self.dx[g], self.vy[g] + sig * self.dy[g], self.h[g]

    def _hull(self, g, end):
        x0, y0, h = self._rect(g, self.arc[g])
        x1, y1, _ = self._rect(g, end)
        pts = np.concatenate(
            [
                shapely.get_coordinates(rectangles(x0, y0, h, self.ego.length, self.ego.width)),
                shapely.get_coordinates(rectangles(x1, y1, h, self.ego.length, self.ego.width)),
            ]
        ).reshape(2, -1, 5, 2)
        both = np.concatenate([pts[0], pts[1]], axis=1)
        return shapely.convex_hull(shapely.multipoints(both))

    def stays_behind(self, a: float) -> bool:
        """True if braking with a keeps the ego off the footprint at every step >= 2."""
        if not self.steps:
            return True
        k = np.array(self.steps)
        tau = self.t[k] - self.t[1]
        v1 = self.v1
        if a > 0:
            travel = np.where(a * tau < v1, v1 * tau - 0.5 * a * tau**2, v1 * v1 / (2 * a))
        else:
            travel = v1 * tau
        sb = np.minimum(self.arc[1] + travel, self.arc[-1])
        g = np.clip(np.searchsorted(self.arc, sb, side="right") - 1, 1, len(self.h) - 1)
        for kk, gg in zip(k, g, strict=True):
            if self.full[kk, 1:gg].any():
                return False
        part = self._hull(g, np.minimum(sb, self.arc[g + 1]))
        return not shapely.intersects(part, self.ph[k]).any()


def check_against_sweep(traj, preds, a_req, i, j) -> None:
    sw = Sweep(traj, preds, i, j)
    a = a_req[i, j]
    if not sw.touches:
        assert a == 0.0, (i, j, a)
        return
    if sw.early:
        assert a == math.inf, (i, j, a)
        return
    if a == math.inf:
        assert not sw.stays_behind(1e9), (i, j)
        return
    above = a * (1 + 1e-6) + 1e-7
    below = a * (1 - 1e-6) - 1e-7
    grid = np.r_[np.linspace(0.0, 2 * a + 1.0, 13), a * np.array([0.5, 0.9, 0.99, 1.01, 1.1])]
    for g in np.r_[grid, above, below]:
        if g >= above or g == a == 0.0:
            assert sw.stays_behind(g), (i, j, a, g)
        elif 0 <= g <= below:
            assert not sw.stays_behind(g), (i, j, a, g)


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


@pytest.mark.parametrize("seed", range(6))
def test_required_deceleration_keeps_the_ego_behind_by_the_oracle(seed):
    traj, preds = curved_case(seed)
    a_req, _ = a_req_and_contact(traj, preds)
    for i in range(traj.n):
        for j in range(preds.n):
            check_against_sweep(traj, preds, a_req, i, j)


def test_the_cases_contain_every_kind_of_value():
    values = np.concatenate([a_req_and_contact(*curved_case(seed))[0].ravel() for seed in range(6)])
    assert (values == 0).any() and np.isinf(values).any()
    assert ((values > 0) & np.isfinite(values)).sum() >= 10


def test_btn_metric_is_max_over_predictions():
    traj, preds = curved_case(3)
    a_req, _ = a_req_and_contact(traj, preds)
    table = evaluate(traj, preds, EGO, ["btn"])
    np.testing.assert_allclose(table.column("btn"), a_req.max(axis=1) / A_MAX)
    hit = a_req.max(axis=1) > 0
    np.testing.assert_array_equal(table.worst_of("btn")[hit], a_req.argmax(axis=1)[hit])
    assert np.all(table.worst_of("btn")[~hit] == -1)


# ------------------------------------------------- a pedestrian crossing a straight road

STEPS = 31
T = np.arange(STEPS) * 0.1


def straight(acc: np.ndarray, v0: float = 8.0) -> TrajectoryBatch:
    """Trajectories along +x from the origin at v0 with constant accelerations acc."""
    acc = np.asarray(acc, float)[:, None]
    with np.errstate(divide="ignore"):
        t_stop = np.where(acc < 0, -v0 / np.where(acc < 0, acc, -1.0), np.inf)
    tt = np.minimum(T[None], t_stop)
    x = v0 * tt + 0.5 * acc * tt * tt
    z = np.zeros_like(x)
    return TrajectoryBatch(t=T, x=x, y=z, heading=z, v=np.maximum(v0 + acc * T, 0.0), a=z + acc)


def walker(x0: float, y0: float, heading: float, speed: float, size=(0.3, 0.5)):
    """One pedestrian at constant velocity (length along its heading, width across)."""
    shape = (1, STEPS)
    return PhantomPredictions(
        t=T,
        agent=[0],
        spawn=[0],
        kind=[int(AgentType.PEDESTRIAN)],
        length=[size[0]],
        width=[size[1]],
        x=(x0 + speed * math.cos(heading) * T)[None],
        y=(y0 + speed * math.sin(heading) * T)[None],
        heading=np.full(shape, heading),
        v=np.full(shape, speed),
        cov=np.broadcast_to(np.eye(2) * 0.01, shape + (2, 2)),
        occ_length=np.full(shape, size[0]),
        occ_width=np.full(shape, size[1]),
    )


# 14 m ahead, its top edge reaches the ego's side y = -0.9 at t = 1.39 s
CROSSING = walker(14.0, -3.0, math.pi / 2, 1.4)


def test_the_trajectory_decides_the_btn():
    # coasting at 8 m/s: contact from t = 1.5 s, while the ego centre is in [11.5, 16.5]
    # (x in [13.75, 14.25] +- 2.25); braking from s(1) = 0.8 at 8 m/s it must stop short of
    # 11.5 m: 64 / (2 * 10.7) = 2.99 m/s^2. Braking at 4 m/s^2 stops at 8 m, 3.5 m short:
    # no contact, 0. Accelerating at 1.5 m/s^2: contact at 1.4 s, and from s(1) = 0.8075 at
    # 8.15 m/s it needs 8.15^2 / (2 * 10.6925) = 3.11 m/s^2.
    trajs = straight([0.0, -4.0, 1.5])
    table = evaluate(trajs, CROSSING, EGO, ["ttc", "dce", "btn"])
    np.testing.assert_allclose(table.column("ttc"), [1.5, math.inf, 1.4])
    assert table.column("dce")[1] == pytest.approx(3.5)
    coast, brake, accel = table.column("btn")
    assert brake == 0.0
    assert coast == pytest.approx(64 / (2 * 10.7) / A_MAX, rel=1e-12)
    assert accel == pytest.approx(8.15**2 / (2 * 10.6925) / A_MAX, rel=1e-12)
    assert accel >= coast > 0


def test_a_trajectory_that_gets_past_first_is_contact_free_and_gets_zero():
    # BTN is 0 for a trajectory that never touches, even when a slower one does: at 12 m/s
    # the ego is past the pedestrian before it reaches the lane, at 8 m/s it is not.
    fast, slow = straight([2.0]), straight([0.0])
    late = walker(14.0, -3.6, math.pi / 2, 1.4)
    a_fast, touch_fast = a_req_and_contact(fast, late)
    a_slow, touch_slow = a_req_and_contact(slow, late)
    assert not touch_fast[0, 0] and a_fast[0, 0] == 0.0
    assert touch_slow[0, 0] and a_slow[0, 0] > 0.0


def test_btn_above_the_reference_cap_when_the_encounter_is_close():
    # standing pedestrian 6 m ahead at 8 m/s: the centre must stop short of 6 - 2.25 - 0.25
    # = 3.5 m, from s(1) = 0.8: 64 / (2 * 2.7) = 11.85 m/s^2, more than the car can do
    table = evaluate(straight([0.0]), walker(6.0, 0.0, math.pi / 2, 0.0, (0.5, 0.5)), EGO)
    assert table.column("btn")[0] == pytest.approx(64 / 5.4 / A_MAX, rel=1e-12)
    assert table.column("btn")[0] > max(REFERENCE_CAP, 1.0)


def test_contact_at_step_0_or_1_is_infinite():
    at_0 = walker(2.0, 0.0, 0.0, 0.0, (0.5, 0.5))  # overlaps the ego's front now
    at_1 = walker(3.1, -1.5, math.pi / 2, 6.0, (0.5, 0.5))  # steps in at t = 0.1 only
    a0, _ = a_req_and_contact(straight([0.0]), at_0)
    a1, _ = a_req_and_contact(straight([0.0]), at_1)
    ctx = Context(Aligned.build(straight([0.0]), at_1, EGO))
    assert ctx.get("contact").first[0, 0] == 1
    assert a0[0, 0] == math.inf and a1[0, 0] == math.inf


def test_contact_covering_the_braking_start_is_infinite():
    # the pedestrian walks into the ego's standing position from the side
    x = np.full((1, STEPS), 5.0)
    z = np.zeros_like(x)
    standing = TrajectoryBatch(t=T, x=x, y=z, heading=z, v=z, a=z)
    a_req, touch = a_req_and_contact(standing, walker(5.0, -4.0, math.pi / 2, 2.0))
    assert touch[0, 0] and a_req[0, 0] == math.inf


def test_zero_speed():
    # standing still 10 m short of a pedestrian crossing: never touches
    x = np.zeros((1, STEPS))
    standing = TrajectoryBatch(t=T, x=x, y=x, heading=x, v=x, a=x)
    a_req, touch = a_req_and_contact(standing, CROSSING)
    assert not touch[0, 0] and a_req[0, 0] == 0.0
    # v[1] = 0 but the positions move into the pedestrian: braking "from rest" stays at s(1)
    moving = replace(straight([0.0]), v=np.zeros((1, STEPS)))
    a_req, touch = a_req_and_contact(moving, CROSSING)
    assert touch[0, 0] and a_req[0, 0] == 0.0


def test_zero_length_path_extends_along_the_heading():
    # positions never move, v = 8: the path is the extension along the heading, 8 * 2.9 m;
    # the pedestrian ahead on it (not touching the standing poses) needs no braking
    x = np.zeros((1, STEPS))
    frozen = TrajectoryBatch(t=T, x=x, y=x, heading=x, v=x + 8.0, a=x)
    a_req, touch = a_req_and_contact(frozen, CROSSING)
    assert not touch[0, 0] and a_req[0, 0] == 0.0
    # a pedestrian that walks into the standing pose touches it at s(1) = 0: inf
    a_req, touch = a_req_and_contact(frozen, walker(0.0, -4.0, math.pi / 2, 2.0))
    assert touch[0, 0] and a_req[0, 0] == math.inf
    # the oracle agrees on both
    for ped in (CROSSING, walker(0.0, -4.0, math.pi / 2, 2.0)):
        check_against_sweep(frozen, ped, a_req_and_contact(frozen, ped)[0], 0, 0)


def test_non_finite_prediction_steps_are_ignored():
    # the crossing pedestrian's trace ends (NaN) before it reaches the lane: no contact
    x = CROSSING.x.copy()
    x[0, 12:] = np.nan
    gone = replace(CROSSING, x=x)
    table = evaluate(straight([0.0]), gone, EGO, ["ttc", "btn"])
    assert table.column("ttc")[0] == math.inf and table.column("btn")[0] == 0.0
    assert table.defined.all()
    # a trace that is NaN only for some steps inside the conflict: the rest still counts
    x = CROSSING.x.copy()
    x[0, 20:24] = np.nan
    a_req, touch = a_req_and_contact(straight([0.0]), replace(CROSSING, x=x))
    assert touch[0, 0] and 0 < a_req[0, 0] < math.inf


def test_undefined_rows_and_predictions_without_finite_steps():
    trajs = straight([0.0, -4.0, 1.5])
    x = trajs.x.copy()
    x[1, 5] = np.nan
    table = evaluate(replace(trajs, x=x), CROSSING, EGO, ["btn"])
    assert np.isnan(table.column("btn")[1]) and table.worst_of("btn")[1] == -1
    assert np.isfinite(table.column("btn")[[0, 2]]).all()
    nowhere = replace(CROSSING, x=np.full((1, STEPS), np.nan))
    table = evaluate(trajs, nowhere, EGO, ["btn"])
    assert np.isnan(table.column("btn")).all() and not table.defined.any()


# ---------------------------------------------------------------------------- properties


def _profile(v0: float, acc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Speeds and arc lengths of per-step accelerations acc (T-1,) from v0, never reversing."""
    v = [v0]
    s = [0.0]
    for a in acc:
        u = v[-1]
        if u + a * dt >= 0.0:
            s.append(s[-1] + u * dt + 0.5 * a * dt * dt)
            v.append(u + a * dt)
        else:  # stops within the step
            s.append(s[-1] + u * u / (2 * -a))
            v.append(0.0)
    return np.array(v), np.array(s)


steps_st = st.integers(min_value=4, max_value=25)


@settings(max_examples=60, deadline=None)
@given(
    steps=steps_st,
    v0=st.floats(0.0, 15.0),
    base=st.lists(st.floats(-6.0, 3.0), min_size=24, max_size=24),
    extra=st.lists(st.floats(0.0, 6.0), min_size=24, max_size=24),
    heading=st.floats(-math.pi, math.pi),
    ph=st.tuples(
        st.floats(0.0, 40.0),
        st.floats(-6.0, 6.0),
        st.floats(-math.pi, math.pi),
        st.floats(0.0, 4.0),
        st.floats(0.2, 5.0),
        st.floats(0.2, 2.0),
    ),
)
def test_braking_harder_at_every_step_never_raises_btn(steps, v0, base, extra, heading, ph):
    """Same straight path, same start; the slower trajectory decelerates more at every step.
    Among trajectories that touch the prediction, the slower one never needs more braking."""
    dt = 0.1
    t = np.arange(steps) * dt
    acc_fast = np.array(base[: steps - 1])
    acc_slow = acc_fast - np.array(extra[: steps - 1])
    rows = [_profile(v0, acc, dt) for acc in (acc_fast, acc_slow)]
    v = np.stack([r[0] for r in rows])
    s = np.stack([r[1] for r in rows])
    c, sn = math.cos(heading), math.sin(heading)
    h = np.full_like(s, heading)
    trajs = TrajectoryBatch(t=t, x=s * c, y=s * sn, heading=h, v=v, a=np.zeros_like(s))
    along, across, ph_h, ph_v, length, width = ph
    x0 = along * c - across * sn
    y0 = along * sn + across * c
    shape = (1, steps)
    preds = PhantomPredictions(
        t=t,
        agent=[0],
        spawn=[0],
        kind=[int(AgentType.CAR)],
        length=[length],
        width=[width],
        x=(x0 + ph_v * math.cos(ph_h) * t)[None],
        y=(y0 + ph_v * math.sin(ph_h) * t)[None],
        heading=np.full(shape, ph_h),
        v=np.full(shape, ph_v),
        cov=np.broadcast_to(np.eye(2) * 0.01, shape + (2, 2)),
        occ_length=np.full(shape, length),
        occ_width=np.full(shape, width),
    )
    a_req, touch = a_req_and_contact(trajs, preds)
    assume(touch[0, 0])
    fast, slow = a_req[0, 0], a_req[1, 0]
    assert slow <= fast * (1 + 1e-9) + 1e-9, (fast, slow)


@settings(max_examples=60, deadline=None)
@given(
    steps=steps_st,
    v0=st.floats(0.5, 15.0),
    brake=st.lists(st.floats(0.0, 8.0), min_size=24, max_size=24),
    kappa=st.floats(-0.15, 0.15),
    ph=st.tuples(
        st.floats(-5.0, 40.0),
        st.floats(-8.0, 8.0),
        st.floats(-math.pi, math.pi),
        st.floats(0.0, 5.0),
        st.floats(0.2, 5.0),
        st.floats(0.2, 2.0),
    ),
)
def test_btn_is_zero_exactly_when_the_trajectory_never_touches(steps, v0, brake, kappa, ph):
    """For trajectories that never speed up (so never run ahead of coasting at v[1]), BTN is
    0 if and only if TTC is inf; on curved paths too."""
    dt = 0.1
    t = np.arange(steps) * dt
    v, s = _profile(v0, -np.array(brake[: steps - 1]), dt)
    heading = kappa * s
    x = np.where(kappa == 0, s, np.sin(kappa * s) / np.where(kappa == 0, 1.0, kappa))
    y = np.where(kappa == 0, 0.0, (1 - np.cos(kappa * s)) / np.where(kappa == 0, 1.0, kappa))
    trajs = TrajectoryBatch(
        t=t, x=x[None], y=y[None], heading=heading[None], v=v[None], a=np.zeros((1, steps))
    )
    along, across, ph_h, ph_v, length, width = ph
    shape = (1, steps)
    preds = PhantomPredictions(
        t=t,
        agent=[0],
        spawn=[0],
        kind=[int(AgentType.CAR)],
        length=[length],
        width=[width],
        x=(along + ph_v * math.cos(ph_h) * t)[None],
        y=(across + ph_v * math.sin(ph_h) * t)[None],
        heading=np.full(shape, ph_h),
        v=np.full(shape, ph_v),
        cov=np.broadcast_to(np.eye(2) * 0.01, shape + (2, 2)),
        occ_length=np.full(shape, length),
        occ_width=np.full(shape, width),
    )
    table = evaluate(trajs, preds, EGO, ["ttc", "btn"])
    ttc, btn = table.column("ttc")[0], table.column("btn")[0]
    assert (btn == 0.0) == (ttc == math.inf), (ttc, btn)
