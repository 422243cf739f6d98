"""core.phantoms: predictions of phantom agents from spawn points (constant speed along
every successor route, pedestrians straight across), with growing uncertainty."""

from __future__ import annotations

import numpy as np
import pytest
from roadkit import build_crossing

from occluscope.core.phantoms import PhantomConfig, RouteCache, predict
from occluscope.core.roads import connect, make_lanelet, road_map, straight
from occluscope.core.spawn import DEFAULT_AGENTS, SpawnKind, SpawnPoints
from occluscope.core.types import AgentType

CROSSING = build_crossing()


def points(*rows) -> SpawnPoints:
    """Spawn points from rows (agent type, x, y, heading, lanelet)."""
    a = np.array([[int(r[0]), r[1], r[2], r[3], r[4]] for r in rows], dtype=float)
    n = len(rows)
    kind = np.where(a[:, 0] == AgentType.PEDESTRIAN, SpawnKind.STATIC, SpawnKind.DYNAMIC)
    return SpawnPoints(
        kind, np.full(n, 9), a[:, 0], a[:, 1], a[:, 2], a[:, 3], np.zeros(n), np.zeros(n), a[:, 4]
    )


def dead_end(speed_limit=None):
    """Lanelet 1 along y = 0 from x = 0 to 50 (vertices every 10 m), then lanelet 2 on to
    x = 55, where the road ends."""
    lls = {
        1: make_lanelet(
            1, straight((0.0, 0.0), 0.0, 50.0, step=10.0), 3.5, speed_limit=speed_limit
        ),
        2: make_lanelet(2, straight((50.0, 0.0), 0.0, 5.0, step=10.0), 3.5),
    }
    connect(lls, [(1, 2)])
    return road_map(lls)


def test_shapes_and_time_grid() -> None:
    sp = points(
        (AgentType.PEDESTRIAN, 23.0, -2.2, np.pi / 2, -1),
        (AgentType.BICYCLE, -10.0, -1.75, 0.0, 1),
    )
    cfg = PhantomConfig()
    pred = predict(sp, cfg, RouteCache(CROSSING))
    # 3 s at 0.1 s: 31 steps. One trace for the pedestrian, three for the cyclist.
    T = 31
    assert np.allclose(pred.t, np.arange(T) * 0.1)
    P = pred.n
    assert P == 4
    for name in ("x", "y", "heading", "v", "occ_length", "occ_width"):
        assert getattr(pred, name).shape == (P, T)
    assert pred.cov.shape == (P, T, 2, 2)
    assert pred.length.shape == pred.width.shape == pred.kind.shape == (P,)
    assert pred.agent.tolist() == [0, 1, 1, 1] and pred.spawn.tolist() == [0, 1, 1, 1]
    assert pred.kind.tolist() == [AgentType.PEDESTRIAN] + [AgentType.BICYCLE] * 3
    assert pred.length.tolist() == [0.3, 2.0, 2.0, 2.0]
    assert pred.width.tolist() == [0.5, 0.9, 0.9, 0.9]
    assert pred.route[0] == ()
    # Nothing to predict: an empty set on the same grid.
    none = predict(SpawnPoints.concat([]), cfg, RouteCache(CROSSING))
    assert none.n == 0 and none.x.shape == (0, T) and none.cov.shape == (0, T, 2, 2)


def test_pedestrian_walks_across_the_path_at_1_4_m_s() -> None:
    # Behind the parked car of the street fixture the pedestrian faces +90 deg, across the
    # eastbound path: x stays, y grows by 1.4 m/s * t (4.2 m after 3 s).
    sp = points((AgentType.PEDESTRIAN, 23.0, -2.18, np.pi / 2, -1))
    pred = predict(sp, PhantomConfig(), RouteCache(CROSSING))
    t = pred.t
    assert np.allclose(pred.x[0], 23.0)
    assert np.allclose(pred.y[0], -2.18 + 1.4 * t)
    assert np.allclose(pred.v[0], 1.4) and np.allclose(pred.heading[0], np.pi / 2)
    step = np.diff(np.column_stack([pred.x[0], pred.y[0]]), axis=0)
    assert np.allclose(np.linalg.norm(step, axis=1), 0.14)
    assert np.allclose(step @ np.array([1.0, 0.0]), 0.0)  # orthogonal to the path (+x)


def test_cyclist_follows_every_route_through_the_intersection() -> None:
    # A cyclist 1 m before the box on the west approach (lanelet 1, x = -8, s0 = 52 m of
    # 53 m): 15 m in 3 s at 5 m/s (need 52 + 15 + 1 = 68 m) take it across the box by each
    # of the three connectors and into the exits: straight (3 -> 22), right (4 -> 12) and
    # left (5 -> 32).
    sp = points((AgentType.BICYCLE, -8.0, -1.75, 0.0, 1))
    pred = predict(sp, PhantomConfig(), RouteCache(CROSSING))
    assert sorted(pred.route) == [(1, 3, 22), (1, 4, 12), (1, 5, 32)]
    assert np.all(pred.agent == 0) and np.all(pred.v == 5.0)
    assert np.all(np.isfinite(pred.x)) and np.all(np.isfinite(pred.heading))
    end = {r: (pred.x[i, -1], pred.y[i, -1], pred.heading[i, -1]) for i, r in enumerate(pred.route)}
    # After 15 m: straight to the box's far side (7, -1.75) heading east; right: past the
    # 8.24 m arc (of chords), 5.76 m down the south exit: (-1.75, -12.76) heading south;
    # left: past the 13.74 m arc, 0.26 m up the north exit: (1.75, 7.26) heading north.
    assert end[(1, 3, 22)] == pytest.approx((7.0, -1.75, 0.0), abs=0.02)
    assert end[(1, 4, 12)] == pytest.approx((-1.75, -12.76, -np.pi / 2), abs=0.02)
    assert end[(1, 5, 32)] == pytest.approx((1.75, 7.26, np.pi / 2), abs=0.02)
    # All traces start where the cyclist is.
    assert np.allclose(pred.x[:, 0], -8.0) and np.allclose(pred.y[:, 0], -1.75)
    # Further back the horizon does not reach the box: one trace on the approach.
    far = predict(
        points((AgentType.BICYCLE, -40.0, -1.75, 0.0, 1)), PhantomConfig(), RouteCache(CROSSING)
    )
    assert far.route == ((1,),)
    assert far.x[0, -1] == pytest.approx(-25.0)
    # max_routes caps the traces per agent.
    capped = predict(sp, PhantomConfig(max_routes=2), RouteCache(CROSSING))
    assert capped.n == 2


def test_trace_starts_at_the_spawn_point_between_vertices() -> None:
    # Lanelet 1 has vertices only every 10 m; a car spawned at x = 14 starts at x = 14
    # and drives at 10 m/s: x = 14 + 10 t.
    road = dead_end()
    pred = predict(points((AgentType.CAR, 14.0, 0.0, 0.0, 1)), PhantomConfig(), RouteCache(road))
    assert pred.x[0] == pytest.approx(14.0 + 10.0 * pred.t)
    assert np.allclose(pred.y[0], 0.0) and np.allclose(pred.heading[0], 0.0)


def test_nan_after_a_dead_end() -> None:
    # A car at x = 40 at 10 m/s reaches the end of lanelet 2 (x = 55) at t = 1.5 s; the
    # trace stops there: NaN from t = 1.6 s on.
    road = dead_end()
    pred = predict(points((AgentType.CAR, 40.0, 0.0, 0.0, 1)), PhantomConfig(), RouteCache(road))
    assert pred.route == ((1, 2),)
    t = pred.t
    on = t <= 1.5 + 1e-9
    assert pred.x[0, on] == pytest.approx(40.0 + 10.0 * t[on])
    assert pred.x[0, on][-1] == pytest.approx(55.0)
    for name in ("x", "y", "heading", "v"):
        a = getattr(pred, name)[0]
        assert np.all(np.isfinite(a[on])), name
        assert np.all(np.isnan(a[~on])), name


def test_speed_limit_for_vehicles_only() -> None:
    road = dead_end(speed_limit=8.0)
    car = points((AgentType.CAR, 5.0, 0.0, 0.0, 1))
    bike = points((AgentType.BICYCLE, 5.0, 0.0, 0.0, 1))
    assert np.all(predict(car, PhantomConfig(), RouteCache(road)).v == 8.0)
    assert np.all(predict(car, PhantomConfig(use_speed_limit=False), RouteCache(road)).v == 10.0)
    assert np.all(predict(bike, PhantomConfig(), RouteCache(road)).v == 5.0)
    pred = predict(car, PhantomConfig(), RouteCache(road))
    assert pred.x[0, -1] == pytest.approx(5.0 + 8.0 * 3.0)


def test_covariance_is_isotropic_0_1_m2_growing_by_the_factor() -> None:
    # The reference's model: 0.1 m^2 in x and in y at t = 0, uncorrelated, times 1.05 per
    # step, whatever the type and heading.
    sp = points(
        (AgentType.PEDESTRIAN, 0.0, 0.0, 0.3, -1),
        (AgentType.BICYCLE, -8.0, -1.75, 0.0, 1),
        (AgentType.CAR, -20.0, -1.75, 0.0, 1),
    )
    pred = predict(sp, PhantomConfig(), RouteCache(CROSSING))
    k = np.arange(pred.t.size)
    want = np.zeros((pred.n, k.size, 2, 2))
    want[..., 0, 0] = want[..., 1, 1] = 0.1 * 1.05**k
    assert np.allclose(pred.cov, want)
    faster = predict(sp, PhantomConfig(cov_growth=1.2, initial_variance=0.5), RouteCache(CROSSING))
    assert np.allclose(faster.cov[:, :, 0, 0], 0.5 * 1.2**k)
    assert np.allclose(faster.cov[:, :, 0, 1], 0.0)


def test_heading_covariance_grows_by_the_factor_and_stays_spd() -> None:
    sp = points(
        (AgentType.PEDESTRIAN, 0.0, 0.0, 0.3, -1),
        (AgentType.BICYCLE, -8.0, -1.75, 0.0, 1),
    )
    cfg = PhantomConfig(covariance="heading")
    pred = predict(sp, cfg, RouteCache(CROSSING))
    cov = pred.cov
    k = np.arange(pred.t.size)
    # The eigenvalues (variances along and across the heading) grow by 1.05 per step.
    for p in range(pred.n):
        kind = AgentType(int(pred.kind[p]))
        a = DEFAULT_AGENTS[kind]
        ev = np.linalg.eigvalsh(cov[p])  # ascending
        assert ev[:, 1] == pytest.approx(a.sigma_long**2 * 1.05**k)
        assert ev[:, 0] == pytest.approx(a.sigma_lat**2 * 1.05**k)
        # The larger one lies along the heading.
        h = pred.heading[p]
        u = np.stack([np.cos(h), np.sin(h)], axis=-1)
        along = np.einsum("ti,tij,tj->t", u, cov[p], u)
        assert along == pytest.approx(a.sigma_long**2 * 1.05**k)
    assert np.allclose(cov, np.swapaxes(cov, -1, -2))
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # At a constant heading (the pedestrian) each step is 1.05 times the one before.
    assert np.allclose(cov[0, 1:], 1.05 * cov[0, :-1])
    faster = predict(sp, PhantomConfig(covariance="heading", cov_growth=1.2), RouteCache(CROSSING))
    assert np.allclose(faster.cov[0, 1:], 1.2 * faster.cov[0, :-1])
    assert np.allclose(np.linalg.eigvalsh(faster.cov)[..., 0], 0.3**2 * 1.2**k)


SPOTS = (
    (AgentType.PEDESTRIAN, 0.0, 0.0, 0.3, -1),
    (AgentType.BICYCLE, -8.0, -1.75, 0.0, 1),
    (AgentType.CAR, -20.0, -1.75, 0.0, 1),
)


def test_occupancy_inflation_is_fixed_per_type() -> None:
    # The reference's model: bicycles take the long-term factors (length x1.4, width
    # x2.5), pedestrians and cars the short-term ones (x1.2, x1.3), at every step.
    pred = predict(points(*SPOTS), PhantomConfig(), RouteCache(CROSSING))
    bike = pred.kind == AgentType.BICYCLE
    assert bike.any() and (~bike).any()
    fl = pred.occ_length / pred.length[:, None]
    fw = pred.occ_width / pred.width[:, None]
    assert np.allclose(fl[bike], 1.4) and np.allclose(fw[bike], 2.5)
    assert np.allclose(fl[~bike], 1.2) and np.allclose(fw[~bike], 1.3)
    other = PhantomConfig(length_scale=(1.0, 1.1), width_scale=(1.5, 2.0))
    pred = predict(points(*SPOTS), other, RouteCache(CROSSING))
    bike = pred.kind == AgentType.BICYCLE
    assert np.allclose(pred.occ_length[bike] / 2.0, 1.1)
    assert np.allclose(pred.occ_width[~bike] / pred.width[~bike, None], 1.5)


def test_occupancy_inflation_ramp_within_the_configured_factors() -> None:
    sp = points(*SPOTS)
    for ls, ws in [((1.2, 1.4), (1.3, 2.5)), ((1.0, 1.0), (1.0, 3.0))]:
        cfg = PhantomConfig(inflation="ramp", length_scale=ls, width_scale=ws)
        pred = predict(sp, cfg, RouteCache(CROSSING))
        fl = pred.occ_length / pred.length[:, None]
        fw = pred.occ_width / pred.width[:, None]
        assert np.all(fl >= ls[0] - 1e-12) and np.all(fl <= ls[1] + 1e-12)
        assert np.all(fw >= ws[0] - 1e-12) and np.all(fw <= ws[1] + 1e-12)
        # Short term at t = 0, long term at the horizon, never shrinking in between.
        assert np.allclose(fl[:, 0], ls[0]) and np.allclose(fl[:, -1], ls[1])
        assert np.allclose(fw[:, 0], ws[0]) and np.allclose(fw[:, -1], ws[1])
        assert np.all(np.diff(fl, axis=1) >= -1e-12) and np.all(np.diff(fw, axis=1) >= -1e-12)
        assert np.all(pred.occ_length >= pred.length[:, None])


def test_config_is_validated() -> None:
    for bad in (
        dict(horizon=0.0),
        dict(dt=0.5, horizon=0.2),
        dict(cov_growth=0.9),
        dict(length_scale=(1.5, 1.2)),
        dict(width_scale=(0.9, 1.2)),
        dict(max_routes=0),
        dict(covariance="diagonal"),
        dict(initial_variance=0.0),
        dict(inflation="linear"),
    ):
        with pytest.raises(ValueError):
            PhantomConfig(**bad)
    assert PhantomConfig(horizon=1.0, dt=0.25).times.tolist() == [0.0, 0.25, 0.5, 0.75, 1.0]
