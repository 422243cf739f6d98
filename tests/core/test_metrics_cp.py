"""Collision probability against scipy's numerical 2D integration (dblquad)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from occluscope.core.metrics import MetricConfig, evaluate
from occluscope.core.metrics.gauss import ndtr, rect_probability
from occluscope.core.types import AgentType, EgoParams, PhantomPredictions, TrajectoryBatch


def reference(mean, cov, centre, heading, a, b) -> float:
    """dblquad of the Gaussian pdf over the rectangle centre +- (a, b) rotated by heading.

    Integrated in the Gaussian's principal frame (z along the minor axis outside, t along
    the major axis inside) with the rectangle's chord [t1(z), t2(z)] as inner limits: the
    integrand is then smooth and the rectangle exact, so the quadrature also converges for
    nearly singular covariances. Limits are cut to +-9 sigma."""
    lam, vec = np.linalg.eigh(cov)  # ascending: minor, major
    s_minor, s_major = np.sqrt(lam)
    e_minor, e_major = vec[:, 0], vec[:, 1]
    c, s = math.cos(heading), math.sin(heading)
    axes = [(np.array([c, s]), a), (np.array([-s, c]), b)]
    rel = np.asarray(centre, float) - np.asarray(mean, float)  # rectangle centre
    ct, cz = rel @ e_major, rel @ e_minor

    def chord(z):
        lo, hi = -9 * s_major, 9 * s_major
        for u, half in axes:
            ut, uz = u @ e_major, u @ e_minor
            # |(t - ct) ut + (z - cz) uz| <= half
            off = (z - cz) * uz
            if abs(ut) < 1e-15:
                if abs(off) > half:
                    return 0.0, 0.0
                continue
            t1, t2 = ct + (-half - off) / ut, ct + (half - off) / ut
            lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
        return lo, max(lo, hi)

    corners_z = [
        cz + su * a * (axes[0][0] @ e_minor) + sv * b * (axes[1][0] @ e_minor)
        for su in (-1, 1)
        for sv in (-1, 1)
    ]
    z0, z1 = max(min(corners_z), -9 * s_minor), min(max(corners_z), 9 * s_minor)
    if z0 >= z1:
        return 0.0
    norm = 1.0 / (2 * math.pi * s_minor * s_major)

    def pdf(t, z):
        return norm * math.exp(-0.5 * ((t / s_major) ** 2 + (z / s_minor) ** 2))

    val, _ = integrate.dblquad(
        pdf, z0, z1, lambda z: chord(z)[0], lambda z: chord(z)[1], epsabs=1e-11, epsrel=1e-9
    )
    return val


def covariance(s1: float, s2: float, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    r = np.array([[c, -s], [s, c]])
    return r @ np.diag([s1 * s1, s2 * s2]) @ r.T


CASES = [
    # mean, (sigma1, sigma2, axis angle), ego centre, ego heading
    ((3.0, 0.5), (0.5, 0.5, 0.0), (0.0, 0.0), 0.0),  # isotropic, straddles the front
    ((2.0, 1.5), (1.0, 0.3, 0.7), (0.5, -0.2), 0.4),  # correlated, rotated ego
    ((-2.4, 1.1), (0.8, 0.05, 2.1), (0.0, 0.0), -1.0),  # strongly correlated, thin
    ((2.6, 1.2), (0.01, 0.004, 0.3), (0.0, 0.0), 0.0),  # tiny sigma on a corner
    ((1.0, 0.0), (0.002, 0.002, 0.0), (0.0, 0.0), 0.2),  # tiny sigma inside: ~1
    ((0.0, 1.25), (0.3, 0.001, 1.2), (0.0, 0.0), 0.0),  # nearly singular across an edge
    ((10.0, 3.0), (2.0, 1.0, 0.5), (4.0, 1.0), 0.3),  # wide Gaussian, far
    ((0.0, 0.0), (3.0, 0.2, 0.78), (0.0, 0.0), 0.0),  # rho close to 1 in the ego frame
]


@pytest.mark.parametrize("mean,sig,centre,heading", CASES)
def test_rect_probability_vs_dblquad(mean, sig, centre, heading):
    a, b = 2.5, 1.2
    cov = covariance(*sig)
    ref = reference(mean, cov, centre, heading, a, b)
    c, s = math.cos(heading), math.sin(heading)
    d = np.asarray(mean) - np.asarray(centre)
    rot = np.array([[c, -s], [s, c]])
    m = rot.T @ d
    cv = rot.T @ cov @ rot
    got = rect_probability(m[0], m[1], cv[0, 0], cv[1, 1], cv[0, 1], a, b)[0]
    assert got == pytest.approx(ref, abs=1e-3)


@pytest.mark.parametrize("inflated", [True, False])
def test_cp_metric_vs_dblquad_end_to_end(inflated):
    # One trajectory, one pedestrian; the metric grows the ego by sqrt(l w / pi) on every
    # side, (l, w) the phantom's occupancy footprint (0.4 x 0.7 m) or with inflated False
    # its nominal one (0.3 x 0.5 m), and takes the max over steps. Compare every step's
    # value with dblquad.
    steps = 6
    t = np.arange(steps) * 0.1
    ex, ey = 1.0 + 8.0 * t, 0.3 * t
    eh = np.full(steps, 0.35)
    traj = TrajectoryBatch(
        t=t,
        x=ex[None],
        y=ey[None],
        heading=eh[None],
        v=np.full((1, steps), 8.0),
        a=np.zeros((1, steps)),
    )
    px, py = np.full(steps, 5.2), -1.6 + 1.4 * t
    cov = np.stack([covariance(0.4 + 0.1 * k, 0.2, 0.9) for k in range(steps)])[None]
    preds = PhantomPredictions(
        t=t,
        agent=[0],
        spawn=[0],
        kind=[int(AgentType.PEDESTRIAN)],
        length=[0.3],
        width=[0.5],
        x=px[None],
        y=py[None],
        heading=np.full((1, steps), math.pi / 2),
        v=np.full((1, steps), 1.4),
        cov=cov,
        occ_length=np.full((1, steps), 0.4),
        occ_width=np.full((1, steps), 0.7),
    )
    ego = EgoParams()
    r = math.sqrt((0.4 * 0.7 if inflated else 0.3 * 0.5) / math.pi)
    table = evaluate(traj, preds, ego, ["cp"], MetricConfig(inflated_footprint=inflated))
    ref = [
        reference(
            (px[k], py[k]), cov[0, k], (ex[k], ey[k]), eh[k], ego.length / 2 + r, ego.width / 2 + r
        )
        for k in range(steps)
    ]
    assert max(ref) > 0.05  # a meaningful case
    assert table.column("cp")[0] == pytest.approx(max(ref), abs=1e-3)
    np.testing.assert_allclose(table.per_step["cp"][0], ref, atol=1e-3)
    assert table.worst_of("cp")[0] == 0


def test_ndtr_accuracy():
    from scipy.special import ndtr as reference_ndtr

    x = np.linspace(-40, 40, 400001)
    assert np.max(np.abs(ndtr(x) - reference_ndtr(x))) < 1e-7


def test_rect_probability_many_random_cases():
    # Quick broad check against scipy's bivariate normal CDF (4-corner formula).
    from scipy.stats import multivariate_normal

    rng = np.random.default_rng(3)
    for _ in range(60):
        a, b = rng.uniform(0.5, 3.0), rng.uniform(0.5, 1.5)
        s1, s2 = 10 ** rng.uniform(-2, 0.5, 2)
        rho = rng.uniform(-0.999, 0.999)
        cov = [[s1 * s1, rho * s1 * s2], [rho * s1 * s2, s2 * s2]]
        mx, my = rng.uniform(-a - 2 * s1, a + 2 * s1), rng.uniform(-b - 2 * s2, b + 2 * s2)
        mvn = multivariate_normal([mx, my], cov)
        ref = mvn.cdf([a, b]) - mvn.cdf([-a, b]) - mvn.cdf([a, -b]) + mvn.cdf([-a, -b])
        got = rect_probability(mx, my, cov[0][0], cov[1][1], cov[0][1], a, b)[0]
        assert got == pytest.approx(ref, abs=1e-4)
