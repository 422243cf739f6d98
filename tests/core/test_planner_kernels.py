"""The funnel's compiled feasibility check and cost terms against their numpy twins: the
same masks and the same bits (numpy's pairwise row sums included), on random candidate
arrays with non-finite steps, limit values hit exactly, absent obstacle steps and rows
longer than numpy's 128-value blocks."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from occluscope.core.planner import PlannerConfig, checks
from occluscope.core.planner.costs import state_costs, state_costs_numpy
from occluscope.core.types import EgoParams, PhantomPredictions, TrajectoryBatch

EGO = EgoParams()


def _batch(seed: int, n: int, steps: int) -> TrajectoryBatch:
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * 0.1
    f = [rng.normal(0, 1, (n, steps)) * s for s in (20.0, 20.0, 3.0, 15.0, 6.0, 0.3)]
    x, y, heading, v, a, kappa = f
    # exactly at the limits, and beyond them
    a[rng.random((n, steps)) < 0.1] = -EGO.max_decel
    v[rng.random((n, steps)) < 0.1] = EGO.max_speed
    kappa[rng.random((n, steps)) < 0.1] = EGO.max_curvature
    for arr in (x, v, kappa):
        arr[rng.random((n, steps)) < 0.02] = rng.choice([np.nan, np.inf])
    d = rng.normal(0, 2, (n, steps))
    return TrajectoryBatch(t=t, x=x, y=y, heading=heading, v=v, a=a, kappa=kappa, s=x, d=d)


def _obstacles(seed: int, k: int, t: np.ndarray) -> PhantomPredictions:
    rng = np.random.default_rng(seed)
    shape = (k, t.size)
    x = rng.normal(0, 20, shape)
    x[rng.random(shape) < 0.2] = np.nan
    z = np.zeros(shape)
    return PhantomPredictions(
        t=t, agent=np.arange(k), spawn=np.arange(k), kind=np.full(k, 2), length=np.full(k, 4.5),
        width=np.full(k, 1.8), x=x, y=rng.normal(0, 20, shape), heading=z, v=z,
        cov=np.zeros(shape + (2, 2)), occ_length=z + 4.5, occ_width=z + 1.8,
    )  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 40), steps=st.integers(2, 300))
def test_feasibility_equals_its_twin(seed, n, steps):
    tr = _batch(seed, n, steps)
    cfg = PlannerConfig()
    kernel = checks.feasibility(tr, EGO, cfg)
    twin = checks.feasibility_numpy(tr, EGO, cfg)
    for name in checks.Feasibility.check_names + ("ok",):
        assert np.array_equal(getattr(kernel, name), getattr(twin, name)), name
    assert 0 < kernel.ok.sum() + (~kernel.ok).sum()


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 30),
    steps=st.integers(2, 300),
    k=st.integers(0, 6),
)
def test_state_costs_equal_their_twin(seed, n, steps, k):
    tr = _batch(seed, n, steps)
    cfg = PlannerConfig(desired_speed=8.0, obstacle_scale=3.0)
    obs = _obstacles(seed + 1, k, tr.t) if k else None
    kernel = state_costs(tr, cfg, obs)
    twin = state_costs_numpy(tr, cfg, obs)
    assert np.array_equal(kernel, twin, equal_nan=True)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 6), rows=st.integers(1, 30))
def test_polynomials_equal_their_twin(seed, n, rows):
    from occluscope.core.planner.polynomials import _poly_eval, _poly_eval_numpy

    rng = np.random.default_rng(seed)
    c = tuple(rng.normal(0, 10, rows) * 10.0 ** rng.integers(-6, 4) for _ in range(n))
    t = rng.uniform(-1.0, 6.0, (rows, 31))
    t[:, 0] = 0.0
    for k, tw in zip(_poly_eval(c, t), _poly_eval_numpy(c, t), strict=True):
        assert np.array_equal(k, tw)
