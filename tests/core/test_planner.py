"""Frenet sampling planner: geometry, boundary conditions, feasibility, costs, funnel.

Expected values are worked out by hand from the geometry (circle radius, smoothstep
peaks, 68 % of a normal within one sigma, ...), not read back from the planner.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from occluscope.core import planner as pl
from occluscope.core.assess import Thresholds, judge
from occluscope.core.metrics import MetricTable
from occluscope.core.roads import arc, straight
from occluscope.core.route import ReferencePath
from occluscope.core.types import EgoParams, EgoState, PhantomPredictions, TrajectoryBatch

EGO = EgoParams()  # 4.5 x 1.8 m, accel 3, decel 11.5, curvature 0.3, max speed 20
R = 20.0


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@pytest.fixture(scope="module")
def line() -> ReferencePath:
    return ReferencePath.from_polyline(np.array([[-20.0, 0.0], [300.0, 0.0]]))


@pytest.fixture(scope="module")
def circle() -> ReferencePath:
    """Counter-clockwise circle of radius 20 m around (0, 20), starting at the origin."""
    return ReferencePath.from_polyline(arc((0.0, 0.0), 0.0, R, 1.5 * np.pi))


@pytest.fixture(scope="module")
def tight_right() -> ReferencePath:
    a = straight((0.0, 0.0), 0.0, 20.0)
    b = arc(tuple(a[-1]), 0.0, 3.5, -np.pi / 2)
    c = straight(tuple(b[-1]), -np.pi / 2, 20.0)
    return ReferencePath.from_polyline(np.vstack([a, b[1:], c[1:]]))


def on_circle(phi: float, d: float = 0.0) -> tuple[float, float, float]:
    """Point at angle phi along the circle, d to the left (towards the centre)."""
    r = R - d
    return r * np.sin(phi), R - r * np.cos(phi), phi


def parked(t: np.ndarray, x, y, heading=0.0, length=4.5, width=1.8, cov=0.0):
    """Static obstacles (arrays of one value per obstacle) as predictions on grid t."""
    x, y, heading = (np.atleast_1d(np.asarray(v, float)) for v in (x, y, heading))
    p, n = x.size, t.size
    rep = lambda v: np.repeat(np.broadcast_to(v, (p,))[:, None], n, axis=1)  # noqa: E731
    c = np.zeros((p, n, 2, 2))
    c[..., 0, 0] = c[..., 1, 1] = cov
    length = np.broadcast_to(np.asarray(length, float), (p,))
    width = np.broadcast_to(np.asarray(width, float), (p,))
    return PhantomPredictions(
        t=t, agent=np.arange(p), spawn=np.full(p, -1), kind=np.full(p, 6), length=length,
        width=width, x=rep(x), y=rep(y), heading=rep(heading), v=np.zeros((p, n)), cov=c,
        occ_length=rep(length), occ_width=rep(width),
    )  # fmt: skip


# --------------------------------------------------------------------------- config


def test_default_config_matches_the_paper_and_the_brief():
    cfg = pl.PlannerConfig()
    assert cfg.steps == 31 and cfg.t[-1] == pytest.approx(3.0)
    assert cfg.n_samples == 4 * 11 * 7
    assert tuple(cfg.t_samples) == pytest.approx((1.5, 2.0, 2.5, 3.0))
    assert tuple(cfg.d_samples) == pytest.approx((-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5))
    v = cfg.v_samples
    assert v[0] == 0.0 and np.any(np.isclose(v, 10.0)) and v[-1] > 10.0
    weights = (cfg.w_jerk_lat, cfg.w_jerk_lon, cfg.w_distance_ref, cfg.w_velocity,
               cfg.w_distance_obstacles, cfg.w_collision_prob)  # fmt: skip
    assert weights == (1.0, 1.0, 3.0, 0.1, 0.1, 200.0)
    assert pl.PlannerConfig(n_t=8, n_v=25, n_d=15).n_samples == 3000
    assert np.any(np.isclose(cfg.with_speed(7.0).v_samples, 7.0))


def test_replace_dt_keeps_a_whole_horizon():
    cfg = pl.replace_dt(pl.PlannerConfig(), 0.07)
    assert cfg.dt == 0.07 and cfg.steps == 44  # 43 steps of 0.07 s = 3.01 s
    assert pl.replace_dt(pl.PlannerConfig(), 0.2).steps == 16


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"dt": 0.0}, "dt"),
        ({"horizon": 3.05}, "multiple of dt"),
        ({"n_d": 6}, "odd"),
        ({"n_v": 2}, "n_v"),
        ({"t_end_min": 4.0}, "t_end_min"),
        ({"end_velocities": (3.0, 6.0)}, "contain 0"),
        ({"lateral_offsets": (-1.0, 1.0)}, "contain 0"),
        ({"end_times": (1.0, 3.5)}, "end_times"),
        ({"w_velocity": -1.0}, "w_velocity"),
        ({"desired_speed": float("nan")}, "desired_speed"),
    ],
)
def test_config_rejects_bad_values(kw, words):
    with pytest.raises(ValueError, match=words):
        pl.PlannerConfig(**kw)


# --------------------------------------------------------------------------- geometry


def test_straight_constant_speed_sample_is_a_straight_line(line):
    cfg = pl.PlannerConfig(end_velocities=(0.0, 3.0, 6.0, 9.0))
    fs = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 6.0, 0.0))
    c = pl.sample(line, fs, cfg)
    t = cfg.t
    for t_end in cfg.t_samples:
        i = c.index_of(0.0, 6.0, t_end)
        tr = c.traj.take([i])
        np.testing.assert_allclose(tr.x[0], 10.0 + 6.0 * t, atol=1e-9)
        np.testing.assert_allclose(tr.y[0], 0.0, atol=1e-9)
        np.testing.assert_allclose(tr.heading[0], 0.0, atol=1e-9)
        np.testing.assert_allclose(tr.v[0], 6.0, atol=1e-9)
        np.testing.assert_allclose(tr.a[0], 0.0, atol=1e-9)
        np.testing.assert_allclose(tr.kappa[0], 0.0, atol=1e-9)
    # The sample ending 1 m to the left at 2 s sits at y = 1 from then on.
    j = c.index_of(1.0, 6.0, 2.0)
    assert np.allclose(c.traj.y[j, t >= 2.0], 1.0) and np.allclose(c.traj.heading[j, t >= 2.0], 0)


def test_circle_zero_offset_sample_has_curvature_of_the_circle(circle):
    x, y, h = on_circle(np.radians(60))
    fs = pl.frenet_state(circle, EgoState(x, y, h, 8.0, 0.0), kappa=1 / R)
    cfg = pl.PlannerConfig(end_velocities=(0.0, 4.0, 8.0, 12.0))
    c = pl.sample(circle, fs, cfg)
    tr = c.traj
    i = c.index_of(0.0, 8.0, 3.0)
    # The smoothed polyline lies ~2.5 cm inside the ideal circle.
    np.testing.assert_allclose(np.hypot(tr.x[i], tr.y[i] - R), R, atol=0.05)
    np.testing.assert_allclose(tr.kappa[i], 1 / R, atol=1e-3)
    tangent = np.arctan2(tr.y[i] - R, tr.x[i]) + np.pi / 2
    assert np.max(np.abs(wrap(tr.heading[i] - tangent))) < 3e-3
    np.testing.assert_allclose(tr.v[i], 8.0, atol=1e-2)
    np.testing.assert_allclose(tr.a[i], 0.0, atol=1e-2)
    # 1 m to the left (inside) after the lateral move: a circle of radius 19.
    j = c.index_of(1.0, 8.0, 2.0)
    late = cfg.t > 2.0
    np.testing.assert_allclose(tr.kappa[j, late], 1 / 19, atol=1e-3)
    np.testing.assert_allclose(np.hypot(tr.x[j, late], tr.y[j, late] - R), 19.0, atol=0.05)
    # At 8 m/s on radius 19: speed at the path is 8 * 20/19... and the ego speed is 8.
    np.testing.assert_allclose(tr.v[j, late], 8.0 * 19 / (R - 0.025), rtol=5e-3)


def test_cartesian_states_agree_with_finite_differences():
    """Heading, speed, acceleration and curvature against the xy path itself (on a finely
    resampled circle: between vertices the path's heading is interpolated, the points lie
    on chords, 0.5 m chords would differ by up to 0.0125 rad)."""
    circle = ReferencePath.from_polyline(arc((0.0, 0.0), 0.0, R, 1.5 * np.pi, 0.1), 0.1)
    x, y, h = on_circle(np.radians(40), 0.3)
    fs = pl.frenet_state(circle, EgoState(x, y, h + 0.05, 6.0, 0.5), kappa=0.04)
    cfg = pl.PlannerConfig(dt=0.01, horizon=3.0, end_velocities=(0.0, 9.0))
    c = pl.sample(circle, fs, cfg)
    tr = c.traj
    for i in (c.index_of(-1.0, 9.0, 3.0), c.index_of(1.5, 9.0, 2.5), c.index_of(0.5, 0.0, 3.0)):
        dt = cfg.dt
        dx, dy = np.gradient(tr.x[i], dt), np.gradient(tr.y[i], dt)
        sl = slice(2, -2)
        speed = np.hypot(dx, dy)
        moving = speed[sl] > 0.5
        np.testing.assert_allclose(tr.v[i][sl], speed[sl], atol=2e-2)
        hd = np.arctan2(dy, dx)
        assert np.max(np.abs(wrap(tr.heading[i] - hd)[sl][moving])) < 5e-3
        np.testing.assert_allclose(tr.a[i][sl], np.gradient(tr.v[i], dt)[sl], atol=5e-2)
        yaw = np.gradient(np.unwrap(tr.heading[i]), dt)
        k_fd = yaw[sl][moving] / tr.v[i][sl][moving]
        np.testing.assert_allclose(tr.kappa[i][sl][moving], k_fd, atol=5e-3)


def test_tight_right_turn_stays_finite_and_has_slow_feasible_samples(tight_right):
    for v0 in (0.0, 2.0, 6.0):
        fs = pl.frenet_state(tight_right, EgoState(17.0, 0.0, 0.0, v0, 0.0))
        c = pl.sample(tight_right, fs, pl.PlannerConfig())
        tr = c.traj
        for arr in (tr.x, tr.y, tr.heading, tr.v, tr.a, tr.kappa, tr.s, tr.d):
            assert np.all(np.isfinite(arr)), v0
        feas = pl.feasibility(c, EGO, pl.PlannerConfig())
        assert feas.finite.all()
        if v0 <= 2.0:
            assert feas.ok.sum() > 0, feas.failures()
            # Curvature 1/3.5 = 0.29 needs v <= 1.2 / 0.29 = 4.2 m/s for the yaw rate.
            through = feas.ok & (tr.s[:, -1] > 25.0)
            assert np.all(tr.v[through] <= 1.2 * 3.5 + 0.1)
    # Driving fast into the turn is infeasible: the curve limits curvature or yaw rate.
    fast = c.index_of(0.0, 11.1, 3.0)
    assert not feas.ok[fast]
    assert set(feas.failed(fast)) & {"curvature", "yaw_rate", "curvature_rate"}


@settings(max_examples=60, deadline=None)
@given(
    phi=st.floats(0.3, 4.0),
    d=st.floats(-2.0, 2.0),
    dth=st.floats(-1.0, 1.0),
    v=st.floats(0.0, 15.0),
    a=st.floats(-6.0, 3.0),
    kappa=st.floats(-0.2, 0.2),
)
def test_frenet_state_round_trip(circle, phi, d, dth, v, a, kappa):
    x, y, h = on_circle(phi, d)
    ego = EgoState(x, y, float(wrap(h + dth)), v, a)
    fs = pl.frenet_state(circle, ego, kappa)
    back = pl.frenet_to_cartesian(circle, fs.s, fs.s_dot, fs.s_ddot, fs.d, fs.d_prime,
                                  fs.d_pprime)  # fmt: skip
    xb, yb, hb, vb, ab, kb = (float(np.asarray(z)) for z in back)
    assert abs(xb - x) < 1e-6 and abs(yb - y) < 1e-6
    assert abs(wrap(hb - ego.heading)) < 1e-9
    assert vb == pytest.approx(v, abs=1e-9) and ab == pytest.approx(a, abs=1e-7)
    assert kb == pytest.approx(kappa, abs=1e-9)
    # Every sample starts exactly at the ego state.
    c = pl.sample(circle, fs, pl.PlannerConfig(n_t=1, n_v=3, n_d=3))
    tr = c.traj
    np.testing.assert_allclose(tr.x[:, 0], x, atol=1e-6)
    np.testing.assert_allclose(tr.y[:, 0], y, atol=1e-6)
    np.testing.assert_allclose(wrap(tr.heading[:, 0] - ego.heading), 0, atol=1e-9)
    np.testing.assert_allclose(tr.v[:, 0], v, atol=1e-9)
    np.testing.assert_allclose(tr.a[:, 0], a, atol=1e-7)
    np.testing.assert_allclose(tr.kappa[:, 0], kappa, atol=1e-9)


def test_frenet_state_rejects_reversed_heading(line):
    with pytest.raises(ValueError, match="90 deg"):
        pl.frenet_state(line, EgoState(10.0, 0.0, np.pi, 3.0))


# --------------------------------------------------------------------------- polynomials


@settings(max_examples=80, deadline=None)
@given(
    b=st.lists(st.floats(-20, 20), min_size=6, max_size=6),
    T=st.floats(0.5, 5.0),
)
def test_polynomial_boundary_conditions(b, T):
    x0, v0, a0, x1, v1, a1 = b
    p = np.polynomial.Polynomial(pl.quintic_coeffs(x0, v0, a0, x1, v1, a1, T))
    for poly, want in ((p, (x0, x1)), (p.deriv(), (v0, v1)), (p.deriv(2), (a0, a1))):
        assert poly(0.0) == pytest.approx(want[0], abs=1e-8)
        assert poly(T) == pytest.approx(want[1], abs=1e-7 * (1 + abs(want[1])))
    q = np.polynomial.Polynomial(pl.quartic_coeffs(x0, v0, a0, v1, a1, T))
    assert q(0.0) == pytest.approx(x0) and q.deriv()(0.0) == pytest.approx(v0, abs=1e-9)
    assert q.deriv(2)(0.0) == pytest.approx(a0, abs=1e-9)
    assert q.deriv()(T) == pytest.approx(v1, abs=1e-7)
    assert q.deriv(2)(T) == pytest.approx(a1, abs=1e-7)


@settings(max_examples=40, deadline=None)
@given(
    s0=st.floats(0.0, 50.0),
    v0=st.floats(0.0, 14.0),
    a0=st.floats(-3.0, 2.0),
    d0=st.floats(-1.5, 1.5),
    dp=st.floats(-0.2, 0.2),
    dpp=st.floats(-0.05, 0.05),
)
# rolls 0.3 m forward and back with a 7 degree heading offset (found by hypothesis in CI)
@example(s0=0.0, v0=1.0, a0=-2.0, d0=0.0, dp=0.125, dpp=0.0)
def test_samples_meet_their_boundary_conditions(line, s0, v0, a0, d0, dp, dpp):
    fs = pl.FrenetState(s0, v0, a0, d0, dp * v0, dpp * v0**2 + dp * a0, dp, dpp)
    cfg = pl.PlannerConfig(n_v=5)
    c = pl.sample(line, fs, cfg)
    tr = c.traj
    # t = 0: the current state.
    np.testing.assert_allclose(tr.s[:, 0], s0, atol=1e-9)
    np.testing.assert_allclose(c.s_dot[:, 0], v0, atol=1e-9)
    np.testing.assert_allclose(c.s_ddot[:, 0], a0, atol=1e-9)
    np.testing.assert_allclose(tr.d[:, 0], d0, atol=1e-9)
    np.testing.assert_allclose(c.d_dot[:, 0], fs.d_dot, atol=1e-9)
    np.testing.assert_allclose(c.d_ddot[:, 0], fs.d_ddot, atol=1e-8)
    # t = t_end (on the grid): the end state, kept until the horizon.
    k = np.rint(c.t_end / cfg.dt).astype(int)
    rows = np.arange(c.n)
    moved = tr.s[rows, k] - s0 >= cfg.min_lateral_run  # standing samples cannot move sideways
    np.testing.assert_allclose(c.s_dot[rows, k], c.v_end, atol=1e-8)
    np.testing.assert_allclose(c.s_ddot[rows, k], 0.0, atol=1e-8)
    np.testing.assert_allclose(tr.d[rows, k][moved], c.d_end[moved], atol=1e-8)
    np.testing.assert_allclose(c.d_dot[rows, k][moved], 0.0, atol=1e-8)
    np.testing.assert_allclose(c.d_ddot[rows, k][moved], 0.0, atol=1e-7)
    np.testing.assert_allclose(c.s_dot[:, -1], c.v_end, atol=1e-8)
    np.testing.assert_allclose(tr.d[moved, -1], c.d_end[moved], atol=1e-8)
    # Samples that end where they started (some roll forward and back: those reverse and
    # are infeasible) keep the initial offset and slope along the path, d(s) = d0 + d' x
    # + d'' x^2 / 2 for x = s - s0 >= 0.
    x = np.maximum(tr.s[~moved] - s0, 0.0)
    np.testing.assert_allclose(tr.d[~moved], d0 + dp * x + 0.5 * dpp * x * x, atol=1e-9)


# --------------------------------------------------------------------------- feasibility


def test_feasibility_flags_over_acceleration(line):
    cfg = pl.PlannerConfig(end_velocities=(0.0, 3.0, 12.0), end_times=(1.5, 3.0))
    fs = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 0.0, 0.0))
    c = pl.sample(line, fs, cfg)
    feas = pl.feasibility(c, EGO, cfg)
    hard = c.index_of(0.0, 12.0, 1.5)  # smoothstep 0 -> 12 m/s in 1.5 s peaks at 12 m/s^2
    soft = c.index_of(0.0, 3.0, 3.0)  # 0 -> 3 m/s in 3 s peaks at 1.5 m/s^2
    assert c.traj.a[hard].max() == pytest.approx(12.0, rel=0.01)
    assert c.traj.a[soft].max() == pytest.approx(1.5, rel=0.01)
    assert not feas.accel[hard] and not feas.ok[hard] and "accel" in feas.failed(hard)
    assert feas.ok[soft] and feas.failed(soft) == ()
    slow_car = EgoParams(max_speed=5.0)
    f2 = pl.feasibility(c, slow_car, cfg)
    assert not f2.speed[c.index_of(0.0, 12.0, 3.0)] and f2.speed[soft]
    assert set(pl.Feasibility.check_names) == set(feas.failures())


def test_feasibility_rejects_nan():
    t = np.arange(3) * 0.1
    z = np.zeros((2, 3))
    x = np.array([[0.0, 0.1, 0.2], [0.0, np.nan, 0.2]])
    tr = TrajectoryBatch(t=t, x=x, y=z, heading=z, v=z + 1.0, a=z)
    feas = pl.feasibility(tr, EGO, pl.PlannerConfig())
    assert feas.ok.tolist() == [True, False] and feas.finite.tolist() == [True, False]


# --------------------------------------------------------------------------- costs


def test_cost_terms_against_closed_forms(line):
    cfg = pl.PlannerConfig(end_velocities=(0.0, 4.0, 10.0), dt=0.01)
    fs = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 10.0, 0.0))
    c = pl.sample(line, fs, cfg)
    cost = pl.costs(c, cfg, None, EGO)
    keep = c.index_of(0.0, 10.0, 3.0)
    assert cost.total[keep] == pytest.approx(0.0, abs=1e-12)
    # Rest-to-rest quintic over T: integral of jerk^2 = 720 h^2 / T^5.
    move = c.index_of(1.0, 10.0, 3.0)
    assert cost.raw["jerk_lat"][move] == pytest.approx(720 / 3**5, rel=1e-3)
    assert cost.jerk_lat[move] == pytest.approx(cfg.w_jerk_lat * 720 / 3**5, rel=1e-3)
    # Smoothstep speed change dv over T: integral of jerk^2 = 12 dv^2 / T^3.
    slow = c.index_of(0.0, 4.0, 2.0)
    assert cost.raw["jerk_lon"][slow] == pytest.approx(12 * 36 / 8, rel=1e-9)
    # d follows the quintic smoothstep 10 u^3 - 15 u^4 + 6 u^5, u = t / 3; on a straight
    # path the speed is then sqrt(10^2 + d_dot^2).
    u = cfg.t / 3.0
    smooth = 10 * u**3 - 15 * u**4 + 6 * u**5
    d_dot = (30 * u**2 - 60 * u**3 + 30 * u**4) / 3.0
    v_move = np.hypot(10.0, d_dot)
    assert cost.raw["velocity"][move] == pytest.approx(np.sum((v_move - 10) ** 2), rel=1e-9)
    assert cost.raw["distance_ref"][move] == pytest.approx(np.sum(smooth**2), rel=1e-9)
    assert cost.distance_ref[move] == pytest.approx(3.0 * np.sum(smooth**2), rel=1e-9)
    # Speed 10 -> 4 m/s in 2 s, then 4 m/s: offsets from 10 m/s summed over the grid.
    v = np.where(cfg.t < 2.0, 10.0 - 6.0 * (3 * (cfg.t / 2) ** 2 - 2 * (cfg.t / 2) ** 3), 4.0)
    assert cost.raw["velocity"][slow] == pytest.approx(np.sum((v - 10.0) ** 2), rel=1e-9)
    total = sum(cost.terms().values())
    np.testing.assert_allclose(cost.total, total)


def test_obstacle_costs_penalise_the_trajectory_through_a_parked_car(line):
    cfg = pl.PlannerConfig()
    fs = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 10.0, 0.0))
    c = pl.sample(line, fs, cfg)
    car = parked(cfg.t, 30.0, 0.0)
    cost = pl.costs(c, cfg, car, EGO)
    through = c.index_of(0.0, 10.0, 3.0)
    stop = c.index_of(0.0, 0.0, 1.5)
    assert cost.raw["collision_prob"][through] > 0.99
    assert cost.raw["collision_prob"][stop] < 1e-6
    assert cost.collision_prob[through] == pytest.approx(200 * cost.raw["collision_prob"][through])
    assert cost.raw["distance_obstacles"][through] > cost.raw["distance_obstacles"][stop]
    far = pl.costs(c, cfg, parked(cfg.t, 5000.0, 0.0), EGO)
    assert np.all(far.raw["distance_obstacles"] < 1e-100)


def test_obstacle_table_skips_only_obstacles_out_of_reach(line):
    """Dropping far obstacles before the evaluation must not change any ttc or cp."""
    from occluscope.core.metrics import evaluate

    cfg = pl.PlannerConfig()
    fs = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 10.0, 0.0))
    c = pl.sample(line, fs, cfg)
    rng = np.random.default_rng(3)
    # one beside the fan, beyond footprint contact but within reach of its Gaussian
    contact = 0.5 * np.hypot(EGO.length, EGO.width) + np.hypot(4.5, 1.8)
    beside = float(np.max(c.traj.y)) + contact + 1.0
    x = np.r_[30.0, 25.0, 40.0, rng.uniform(-100.0, 200.0, 10)]
    y = np.r_[0.0, 4.0, beside, rng.uniform(-60.0, 60.0, 10)]
    cars = parked(cfg.t, x, y, rng.uniform(-3, 3, x.size), cov=4.0)
    table = pl.obstacle_table(c, cars, EGO)
    full = evaluate(c.traj, cars, EGO, names=["ttc", "cp"])
    assert np.array_equal(table.values, full.values, equal_nan=True)
    assert np.array_equal(table.defined, full.defined)
    assert np.any(np.isfinite(table.column("ttc")))
    # beside and far ones only: the Gaussian's reach decides what is kept
    some = parked(cfg.t, np.r_[x[3:], x[2]], np.r_[y[3:], y[2]], cov=4.0)
    table = pl.obstacle_table(c, some, EGO)
    assert np.max(table.column("cp")) > 1e-3
    assert np.array_equal(table.values, evaluate(c.traj, some, EGO, ["ttc", "cp"]).values)
    # every obstacle out of reach: no conflict anywhere, still defined
    gone = pl.obstacle_table(c, parked(cfg.t, [5000.0, -4000.0], [0.0, 0.0]), EGO)
    assert np.all(np.isinf(gone.column("ttc"))) and np.all(gone.column("cp") == 0.0)


# --------------------------------------------------------------------------- collisions


def test_collision_free_flags_the_sample_driving_through_a_parked_car(line):
    cfg = pl.PlannerConfig()
    fs = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 10.0, 0.0))
    c = pl.sample(line, fs, cfg)
    free = pl.collision_free(c, parked(cfg.t, 30.0, 0.0), EGO)
    assert not free[c.index_of(0.0, 10.0, 3.0)]  # reaches x = 30 at t = 2 s
    # Braking to 0 in 1.5 s covers 7.5 m: front at 10 + 7.5 + 2.25 < 27.75 (car's rear).
    assert free[c.index_of(0.0, 0.0, 1.5)]
    # Lateral clearance 0.9 + 0.9 = 1.8 m: passing 1.5 m to the side still touches.
    assert not free[c.index_of(1.5, 10.0, 1.5)]
    # A car 2 m to the left of the path only blocks samples moving left.
    side = pl.collision_free(c, parked(cfg.t, 30.0, 2.0), EGO)
    assert side[c.index_of(0.0, 10.0, 3.0)] and not side[c.index_of(1.5, 10.0, 1.5)]
    assert pl.collision_free(c, None, EGO).all()


def test_collision_ignores_steps_where_the_obstacle_is_gone(line):
    cfg = pl.PlannerConfig()
    fs = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 10.0, 0.0))
    c = pl.sample(line, fs, cfg)
    car = parked(cfg.t, 30.0, 0.0)
    x = np.array(car.x)
    x[:, 10:] = np.nan  # leaves the map after 1 s, before the ego gets there
    car = PhantomPredictions(**{**car.__dict__, "x": x})
    assert pl.collision_free(c, car, EGO)[c.index_of(0.0, 10.0, 3.0)]


# --------------------------------------------------------------------------- the funnel


def test_choose_picks_the_cheapest_that_passes_every_stage():
    cost = np.array([5.0, 1.0, 3.0, 2.0])
    feas = np.array([True, True, True, False])
    free = np.array([True, False, True, True])
    valid = np.array([True, True, False, True])
    ch = pl.choose(feas, cost, free, valid)
    assert ch.index == 0 and not ch.fallback and not ch.emergency
    assert ch.rank.tolist() == [2, 0, 1, -1] and ch.order.tolist() == [1, 2, 0]
    assert pl.choose(feas, cost, free, None).index == 2  # occlusion module off
    nan_cost = pl.choose(feas, np.array([5.0, np.nan, 3.0, 2.0]), np.ones(4, bool))
    assert nan_cost.index == 2


def test_choose_falls_back_to_braking_then_to_an_emergency_stop():
    cost = np.array([5.0, 1.0, 3.0, 2.0, 4.0])
    feas = np.array([True, True, True, False, True])
    free = np.array([True, False, True, True, True])
    none_valid = np.zeros(5, bool)
    end_speed = np.array([5.0, 0.0, 2.0, 0.0, 2.0])
    ch = pl.choose(feas, cost, free, none_valid, end_speed=end_speed)
    # Feasible and free: 0 (5 m/s), 2 (2 m/s, cost 3), 4 (2 m/s, cost 4) -> 2.
    assert ch.index == 2 and ch.fallback and not ch.emergency and "braking" in ch.reason
    nothing = pl.choose(feas, cost, np.zeros(5, bool), none_valid, end_speed=end_speed)
    assert nothing.index == -1 and nothing.fallback and nothing.emergency
    assert "emergency" in nothing.reason


def test_emergency_stop_brakes_at_max_decel(line):
    cfg = pl.PlannerConfig()
    fs = pl.frenet_state(line, EgoState(10.0, 0.4, 0.0, 10.0, 0.0))
    tr = pl.emergency_stop(line, fs, cfg, EGO)
    assert tr.n == 1 and tr.steps == cfg.steps
    # 10 m/s at the largest deceleration: stops after 10 / dec s and 100 / (2 dec) m.
    dec = EGO.max_decel
    t_stop, t = 10.0 / dec, tr.t
    assert 0.5 < t_stop < 2.0  # some steps brake, some stand
    np.testing.assert_allclose(tr.v[0, 5], 10.0 - 0.5 * dec, atol=1e-9)
    braking = (t >= 0.1) & (t + cfg.dt <= t_stop)
    np.testing.assert_allclose(tr.a[0, braking], -dec, atol=1e-9)
    np.testing.assert_allclose(tr.v[0, t >= t_stop + cfg.dt], 0.0, atol=1e-9)
    np.testing.assert_allclose(tr.x[0, -1], 10.0 + 100.0 / (2 * dec), atol=1e-9)
    np.testing.assert_allclose(tr.y[0], 0.4, atol=1e-9)


def test_plan_runs_the_funnel(line):
    cfg = pl.PlannerConfig()
    ego_state = EgoState(10.0, 0.0, 0.0, 10.0, 0.0)
    p = pl.plan(line, ego_state, EGO, cfg)
    assert not p.choice.fallback and p.valid is None and p.trajectory.n == 1
    assert p.candidates.v_end[p.choice.index] == pytest.approx(10.0)
    assert set(p.timings) == {"planning", "total"}

    def reject_all(traj, usable):
        """An occlusion check that finds every candidate too risky."""
        n = traj.n
        table = MetricTable(
            ("risk",), np.ones((n, 1)), np.zeros((n, 1), int), np.ones((n, 1), bool)
        )
        return table, judge(table, Thresholds(risk=0.5)), {"metrics": 0.0, "assessment": 0.0}

    # The occlusion check rejects everything: brake (the stop samples, not an emergency).
    p2 = pl.plan(line, ego_state, EGO, cfg, occlusion=reject_all)
    assert set(p2.timings) == {"planning", "metrics", "assessment", "total"}
    assert not p2.valid.any() and p2.decision().fallback
    assert p2.choice.fallback and not p2.choice.emergency
    assert p2.candidates.v_end[p2.choice.index] == 0.0
    # A parked car 20 m ahead: straight on at 10 m/s collides; the choice avoids it.
    p3 = pl.plan(line, ego_state, EGO, cfg, obstacles=parked(cfg.t, 30.0, 0.0))
    i = p3.choice.index
    straight_on = p3.candidates.index_of(0.0, 10.0, 3.0)
    assert not p3.collision_free[straight_on]
    assert p3.collision_free[i] and not p3.choice.fallback and i != straight_on
    # Boxed in: nothing is collision-free, the emergency stop is appended.
    box = parked(cfg.t, 10.0, 0.0, length=100.0, width=10.0)
    p4 = pl.plan(line, ego_state, EGO, cfg, obstacles=box)
    assert p4.choice.emergency and p4.emergency is not None
    assert p4.batch.n == p4.candidates.n + 1 and p4.chosen_index == p4.candidates.n
    assert p4.trajectory.v[0, -1] == 0.0
    d = p4.decision()
    assert d.emergency and d.fallback and d.chosen == p4.candidates.n
    assert d.feasible[-1] and d.collision_free[-1] and d.valid.all() and np.isnan(d.cost[-1])
    assert d.reasons[d.chosen] == "emergency stop"
    # With an occlusion check the stop is judged too, and never counted as valid.
    p5 = pl.plan(line, ego_state, EGO, cfg, obstacles=box, occlusion=reject_all)
    assert p5.metrics.n == p5.batch.n and not p5.valid[-1]


def test_three_thousand_samples(line):
    cfg = pl.PlannerConfig(n_t=8, n_v=25, n_d=15)
    fs = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 8.0, 0.0))
    p = pl.plan(line, fs, EGO, cfg, obstacles=parked(cfg.t, [40.0, 60.0], [0.0, -2.0]))
    # the grid, plus the candidates that stop in front of the car ahead (3 stopping times;
    # the ego is on the reference path, so one lateral offset)
    n = p.candidates.n
    assert cfg.n_samples == 3000 and n == 3003 and p.candidates.traj.x.shape == (n, 31)
    assert np.all(p.candidates.v_end[3000:] == 0.0)
    for arr in (p.feasibility.ok, p.costs.total, p.collision_free, p.choice.rank):
        assert arr.shape == (n,)
    assert p.feasibility.ok.sum() > 100 and not p.choice.fallback


def test_standstill_keeps_pose_and_can_wait(line):
    """At standstill, stop samples cannot move sideways: they keep offset and heading."""
    fs = pl.frenet_state(line, EgoState(10.0, 0.3, 0.1, 0.0, 0.0))
    cfg = pl.PlannerConfig()
    c = pl.sample(line, fs, cfg)
    feas = pl.feasibility(c, EGO, cfg)
    wait = np.flatnonzero(c.v_end == 0.0)
    assert c.lat_in_s[wait].all()
    np.testing.assert_allclose(c.traj.x[wait], 10.0, atol=1e-12)
    np.testing.assert_allclose(c.traj.y[wait], 0.3, atol=1e-12)
    np.testing.assert_allclose(c.traj.heading[wait], 0.1, atol=1e-12)
    assert feas.ok[wait].all()
    # Pulling away: d follows s, so even 1.8 m sideways over 0.8 m of travel stays a
    # (steep, infeasible) path ahead, never a sideways or backwards jump.
    assert np.all(np.isfinite(c.traj.heading)) and np.all(np.abs(c.traj.heading) < np.pi / 2)
    assert np.all(np.abs(c.traj.heading[feas.ok]) < 0.3)
    stop = pl.emergency_stop(line, fs, cfg, EGO)
    np.testing.assert_allclose(stop.x, 10.0, atol=1e-12)
    np.testing.assert_allclose(stop.v, 0.0, atol=1e-12)


def test_collision_margin_and_vanished_obstacles(line):
    cfg = pl.PlannerConfig()
    fs = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 10.0, 0.0))
    c = pl.sample(line, fs, cfg)
    i = c.index_of(0.0, 10.0, 3.0)
    side = parked(cfg.t, 30.0, 2.0)  # 2.0 - 0.9 - 0.9 = 0.2 m lateral gap
    assert pl.collision_free(c, side, EGO)[i]
    assert pl.collision_free(c, side, EGO, margin=0.15)[i]
    assert not pl.collision_free(c, side, EGO, margin=0.25)[i]
    # A prediction without any finite step (the obstacle left) changes nothing.
    gone = parked(cfg.t, [30.0, 30.0], [0.0, 5.0])
    x = np.array(gone.x)
    x[0] = np.nan
    gone = PhantomPredictions(**{**gone.__dict__, "x": x})
    cost = pl.costs(c, cfg, gone, EGO)
    assert np.all(np.isfinite(cost.total))
    assert cost.raw["collision_prob"][i] < 1e-6 and pl.collision_free(c, gone, EGO)[i]


def test_stop_before_an_obstacle_at_any_speed(line):
    """At 20 m/s with a car parked 40 m ahead, the grid's stop samples stop too late or
    too hard; the stop-before-obstacle candidates stop just behind it within the car's
    deceleration, and the funnel does not hit it."""
    cfg = pl.PlannerConfig()
    fs = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 20.0, 0.0))
    car = parked(cfg.t, 50.0, 0.0)
    s_stop = pl.sampling.stop_point(line, fs, car, EGO)
    # the line starts at x = -20; the car's half diagonal, half the ego, a 1 m gap
    assert s_stop == pytest.approx(70.0 - 0.5 * np.hypot(4.5, 1.8) - 2.25 - 1.0)
    extra = pl.sampling.stop_candidates(line, fs, cfg, s_stop, np.array([0.0]), EGO.max_decel)
    assert extra.n == 3
    feas = pl.feasibility(extra, EGO, cfg)
    # the first takes as long as a constant deceleration (3.4 s, past the 3 s horizon)
    assert feas.ok[0] and extra.t_end[0] == pytest.approx(2 * (s_stop - fs.s) / 20.0)
    assert np.all(extra.traj.s[feas.ok, -1] <= s_stop + 1e-9)  # never beyond the stop
    assert np.all(np.diff(extra.traj.s[feas.ok], axis=1) >= -1e-9)  # never backwards
    near = pl.sampling.stop_candidates(line, fs, cfg, fs.s + 25.0, np.array([0.0]), EGO.max_decel)
    assert near.traj.s[0, -1] == pytest.approx(fs.s + 25.0) and near.traj.v[0, -1] == 0.0
    p = pl.plan(line, fs, EGO, cfg, obstacles=car)
    grid = cfg.t_samples.size * cfg.velocities_from(20.0).size * cfg.d_samples.size
    assert p.collision_free[p.chosen_index] and p.candidates.n == grid + 3
    assert pl.sampling.stop_point(line, fs, None, EGO) is None
    # too near to stop at, even at full deceleration (20^2 / (2 11.5) = 17.4 m): none,
    # rather than a stop within a step that the grid-point feasibility check cannot see
    assert (
        pl.sampling.stop_candidates(line, fs, cfg, fs.s + 17.0, np.zeros(1), EGO.max_decel) is None
    )
    slow = pl.frenet_state(line, EgoState(10.0, 0.0, 0.0, 8.33, 0.0))
    assert pl.sampling.stop_candidates(line, slow, cfg, slow.s + 0.21, np.zeros(1), 11.5) is None
    ok = pl.sampling.stop_candidates(line, slow, cfg, slow.s + 6.0, np.zeros(1), 11.5)
    assert ok is not None and np.all(ok.t_end >= 3 * cfg.dt)
    assert np.all(8.33 / ok.t_end <= 11.5 + 1e-9)
    behind = parked(cfg.t, 0.0, 0.0)
    assert pl.sampling.stop_point(line, fs, behind, EGO) is None


def test_end_velocities_reach_a_fast_egos_own_speed():
    cfg = pl.PlannerConfig(desired_speed=5.0)
    np.testing.assert_array_equal(cfg.velocities_from(3.0), cfg.v_samples)
    fast = cfg.velocities_from(20.0)
    assert fast[: cfg.n_v].tolist() == cfg.v_samples.tolist()
    assert fast.size == cfg.n_v + cfg.n_fast and fast.max() > 20.0
    assert np.all(np.diff(fast) > 0)


def test_least_violation_fallback(line):
    """Nothing passes the occlusion limit: the candidate that fails it least is taken (the
    one whose value is nearest the limit), not merely the slowest."""
    cfg = pl.PlannerConfig()
    ego_state = EgoState(10.0, 0.0, 0.0, 10.0, 0.0)

    def risk_by_end_speed(traj, usable):
        """A 'risk' that is lowest for an end speed of 5 m/s, above the limit everywhere."""
        n = traj.n
        r = 0.02 + 0.01 * np.abs(traj.v[:, -1] - 5.0)
        table = MetricTable(("risk",), r[:, None], np.zeros((n, 1), int), np.ones((n, 1), bool))
        return table, judge(table, Thresholds(risk=0.01)), {"metrics": 0.0, "assessment": 0.0}

    p = pl.plan(line, ego_state, EGO, cfg, occlusion=risk_by_end_speed)
    assert p.choice.fallback and p.choice.kind == "least_violation"
    assert p.trajectory.v[0, -1] == pytest.approx(5.0, abs=0.7)
    assert p.decision().fallback_kind == "least_violation"
    assert "violates the limits least" in p.decision().fallback_reason
