"""The pair kernels (contact, closest encounter, collision probability, harm and risk)
against their numpy twins, on the random and adversarial scenes of the BTN kernel's tests
(degenerate rectangles, zero speed, exactly touching boxes on a grid, paths that come back,
NaN prediction steps) plus correlated and degenerate covariances: cp, harm and risk equal to
1e-9 relative (1e-15 absolute for tail probabilities; inf == inf); contact and the closest
encounter bit for bit."""

from __future__ import annotations

import contextlib
import math
import os
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import ndtr as exact_ndtr
from test_metrics_jit import KINDS, scene

from occluscope.core.metrics import Context, MetricConfig, _jit, evaluate, registry
from occluscope.core.metrics.aligned import Aligned
from occluscope.core.metrics.gauss import EXP_MIN, exp_neg, rect_probability
from occluscope.core.types import AgentType, EgoParams, PhantomPredictions, TrajectoryBatch

EGO = EgoParams()


def _covariances(preds: PhantomPredictions, seed: int, kind: str) -> PhantomPredictions:
    """The scene's predictions with other covariances: correlated (random axes, up to
    nearly singular), zero, or with NaN steps."""
    rng = np.random.default_rng(seed)
    p, steps = preds.n, preds.t.size
    if kind == "zero":
        cov = np.zeros((p, steps, 2, 2))
    else:
        s1 = 10 ** rng.uniform(-3, 0.5, (p, steps))
        s2 = s1 * rng.choice([1.0, 0.5, 1e-3, 1e-6], (p, steps))
        ang = rng.uniform(-math.pi, math.pi, (p, steps))
        c, s = np.cos(ang), np.sin(ang)
        cov = np.empty((p, steps, 2, 2))
        cov[..., 0, 0] = (c * s1) ** 2 + (s * s2) ** 2
        cov[..., 1, 1] = (s * s1) ** 2 + (c * s2) ** 2
        cov[..., 0, 1] = cov[..., 1, 0] = c * s * (s1 * s1 - s2 * s2)
        if kind == "nan":
            cov[rng.random((p, steps)) < 0.2] = np.nan
    grow = rng.uniform(1.0, 2.0, (p, steps))
    return replace(
        preds,
        cov=cov,
        occ_length=preds.length[:, None] * grow,
        occ_width=preds.width[:, None] * grow,
    )


@contextlib.contextmanager
def _switch(value: str):
    """OCCLUSCOPE_NO_JIT set to value inside the block, restored after it."""
    old = os.environ.get(_jit.ENV_SWITCH)
    os.environ[_jit.ENV_SWITCH] = value
    try:
        yield
    finally:
        if old is None:
            del os.environ[_jit.ENV_SWITCH]
        else:
            os.environ[_jit.ENV_SWITCH] = old


def _both(ctx_args, name: str):
    """(kernel, twin) of one intermediate on fresh contexts."""
    al, config = ctx_args
    out = []
    for off in ("0", "1"):
        with _switch(off):
            out.append(Context(al, config).get(name))
    return out


def assert_close(kernel: np.ndarray, twin: np.ndarray, exact: bool) -> None:
    assert kernel.shape == twin.shape and kernel.dtype == twin.dtype
    if exact:
        assert np.array_equal(kernel, twin)
        return
    assert np.array_equal(np.isinf(kernel), np.isinf(twin))
    assert not np.isnan(kernel).any() and not np.isnan(twin).any()
    fin = np.isfinite(twin)
    # probabilities: relative 1e-9, and 1e-15 absolute where a tail probability is the
    # small difference of order-one terms (the quadrature sums its nodes in another order)
    np.testing.assert_allclose(kernel[fin], twin[fin], rtol=1e-9, atol=1e-15)


def check_scene(trajs, preds, ego, config) -> None:
    al = Aligned.build(trajs, preds, ego)
    args = (al, config)
    for name in ("contact", "occupancy_contact"):
        k, t = _both(args, name)
        assert_close(k.mask, t.mask, exact=True)
        assert_close(k.first, t.first, exact=True)
    k, t = _both(args, "closest")
    for field in ("distance", "step", "worst"):
        assert_close(getattr(k, field), getattr(t, field), exact=True)
    k, t = _both(args, "cp")
    assert_close(k.cp, t.cp, exact=False)
    k, t = _both(args, "harm")
    assert_close(k.harm, t.harm, exact=False)
    assert_close(k.risk, t.risk, exact=False)


scenes = st.builds(
    dict,
    seed=st.integers(0, 2**32 - 1),
    steps=st.integers(2, 30),
    n=st.integers(1, 6),
    p=st.integers(1, 4),
    kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=3),
    nan_rate=st.sampled_from([0.0, 0.0, 0.1, 0.5]),
)


@settings(max_examples=120, deadline=None)
@given(
    case=scenes,
    cov_seed=st.integers(0, 2**32 - 1),
    cov=st.sampled_from(["scene", "correlated", "zero", "nan"]),
    inflated=st.booleans(),
    tiny=st.booleans(),
)
def test_kernels_equal_twins_on_random_scenes(case, cov_seed, cov, inflated, tiny):
    trajs, preds = scene(**case)
    if cov != "scene":
        preds = _covariances(preds, cov_seed, cov)
    kinds = np.random.default_rng(cov_seed).integers(0, len(AgentType), preds.n)
    preds = replace(preds, kind=kinds)
    ego = EgoParams(length=1e-6, width=1e-6) if tiny else EGO
    check_scene(trajs, preds, ego, MetricConfig(inflated_footprint=inflated))


def test_kernels_equal_twins_on_the_benchmark_case():
    from occluscope.core.metrics import synthetic_case

    trajs, preds, ego = synthetic_case(200, 30, 6, seed=4)
    check_scene(trajs, preds, ego, MetricConfig())
    table = evaluate(trajs, preds, ego)
    assert (table.column("cp") > 0.01).sum() > 20 and (table.column("ttc") < np.inf).sum() > 20


def test_the_scenes_reach_every_branch():
    """Touching and clear rows, cp in the tails and near 1, harm of both injury models."""
    seen = {"touch": 0, "clear": 0, "cp_small": 0, "cp_big": 0, "harm": 0}
    for s in range(30):
        trajs, preds = scene(s, 20, 6, 4, list(KINDS), 0.1)
        preds = _covariances(preds, s, "correlated")
        al = Aligned.build(trajs, preds, EGO)
        ctx = Context(al)
        first = ctx.get("contact").first.min(axis=1)
        seen["touch"] += int((first < al.steps).sum())
        seen["clear"] += int((first == al.steps).sum())
        cp = ctx.get("cp").cp
        seen["cp_small"] += int(((cp > 0) & (cp < 1e-6)).sum())
        seen["cp_big"] += int((cp > 0.9).sum())
        seen["harm"] += int((ctx.get("harm").harm > 0).sum())
    assert all(v > 0 for v in seen.values()), seen


def test_a_pair_in_every_cp_tier():
    """One Gaussian per integration tier of the correlation (|rho| 0, 0.3 .. 0.9999)."""
    t = np.arange(2) * 0.1
    rhos = np.array([0.0, 0.3, -0.6, 0.8, 0.95, -0.9999])
    p = rhos.size
    z = np.zeros((1, 2))
    trajs = TrajectoryBatch(t=t, x=z, y=z, heading=z + 0.3, v=z, a=z)
    cov = np.zeros((p, 2, 2, 2))
    cov[..., 0, 0], cov[..., 1, 1] = 0.8, 0.3
    cov[..., 0, 1] = cov[..., 1, 0] = (rhos * math.sqrt(0.8 * 0.3))[:, None]
    shape = (p, 2)
    preds = PhantomPredictions(
        t=t,
        agent=np.arange(p),
        spawn=np.arange(p),
        kind=[int(AgentType.PEDESTRIAN)] * p,
        length=np.full(p, 0.3),
        width=np.full(p, 0.5),
        x=np.full(shape, 2.4),
        y=np.full(shape, 1.0),
        heading=np.zeros(shape),
        v=np.ones(shape),
        cov=cov,
        occ_length=np.full(shape, 0.3),
        occ_width=np.full(shape, 0.5),
    )
    check_scene(trajs, preds, EGO, MetricConfig())
    assert (Context(Aligned.build(trajs, preds, EGO)).get("cp").cp > 0.01).all()


# -------------------------------------------------------------------- exactness of cp


def test_exp_neg_within_two_ulp_of_the_exact_exponential():
    x = np.concatenate(
        [np.random.default_rng(0).uniform(EXP_MIN, 0.0, 200_000), [0.0, -0.0, EXP_MIN, -1e-300]]
    )
    ref = np.exp(x)  # glibc's exp is correctly rounded to within 1 ulp here
    assert np.max(np.abs(exp_neg(x) - ref) / np.spacing(ref)) <= 2.0
    assert exp_neg(np.array([0.0]))[0] == 1.0


def test_uncorrelated_cp_is_the_product_of_normal_probabilities_in_double_precision():
    """Without correlation the rectangle probability is a product of two normal
    probabilities: float64 throughout holds it to the normal CDF's 7.5e-8 (float32, as cp
    was computed before, is off by up to ~1e-6)."""
    rng = np.random.default_rng(5)
    k = 2000
    mx, my = rng.uniform(-4, 4, k), rng.uniform(-3, 3, k)
    sx, sy = 10 ** rng.uniform(-1.5, 0.5, k), 10 ** rng.uniform(-1.5, 0.5, k)
    a, b = rng.uniform(1.0, 3.0, k), rng.uniform(0.5, 1.5, k)
    exact = (exact_ndtr((a - mx) / sx) - exact_ndtr((-a - mx) / sx)) * (
        exact_ndtr((b - my) / sy) - exact_ndtr((-b - my) / sy)
    )
    got = rect_probability(mx, my, sx * sx, sy * sy, 0.0, a, b)
    assert np.max(np.abs(got - exact)) < 2.5e-7
    single = rect_probability(mx, my, sx * sx, sy * sy, 0.0, a, b, dtype=np.float32)
    assert np.max(np.abs(single - exact)) > 2.5e-7  # what the double precision is for


@pytest.mark.parametrize("jit", ["0", "1"])
def test_the_cp_metric_is_computed_in_double_precision(jit, monkeypatch):
    monkeypatch.setenv(_jit.ENV_SWITCH, jit)
    t = np.arange(3) * 0.1
    z = np.zeros((1, 3))
    trajs = TrajectoryBatch(t=t, x=z, y=z, heading=z, v=z, a=z)
    shape = (1, 3)
    preds = PhantomPredictions(
        t=t,
        agent=[0],
        spawn=[0],
        kind=[int(AgentType.PEDESTRIAN)],
        length=[0.3],
        width=[0.5],
        x=np.full(shape, 2.9),
        y=np.full(shape, 0.7),
        heading=np.zeros(shape),
        v=np.zeros(shape),
        cov=np.broadcast_to(np.eye(2) * 0.1, shape + (2, 2)),
        occ_length=np.full(shape, 0.3),
        occ_width=np.full(shape, 0.5),
    )
    r = math.sqrt(0.3 * 0.5 / math.pi)
    a, b, s = EGO.length / 2 + r, EGO.width / 2 + r, math.sqrt(0.1)
    exact = (exact_ndtr((a - 2.9) / s) - exact_ndtr((-a - 2.9) / s)) * (
        exact_ndtr((b - 0.7) / s) - exact_ndtr((-b - 0.7) / s)
    )
    cp = evaluate(trajs, preds, EGO, ["cp"], MetricConfig(inflated_footprint=False))
    assert abs(cp.column("cp")[0] - exact) < 2e-7


def test_intermediates_the_kernels_skip():
    """With the kernels the flat pair offsets (the twins' "pairs") are never built."""
    trajs, preds = scene(1, 10, 3, 2, ["straight"], 0.0)
    ctx = Context(Aligned.build(trajs, preds, EGO))
    for name in registry.METRICS:
        registry.METRICS[name].compute(ctx)
    assert ("pairs" in ctx.computed) is (not _jit.enabled())
