"""The Frenet frame's compiled kernels against their numpy twins: projection onto the
reference path and its Newton refinement return the same bits, on random paths (straight,
curved, coming back on themselves, short) and points (on the path, at its vertices, beyond
its ends, far away, non-finite)."""

from __future__ import annotations

import os

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from occluscope.core.metrics import _jit
from occluscope.core.route import ReferencePath


def _path(seed: int, kind: str) -> ReferencePath:
    rng = np.random.default_rng(seed)
    if kind == "straight":
        k = np.linspace(0.0, rng.uniform(2, 80), 30)
        xy = np.column_stack([k, 0.0 * k]) @ _rotation(rng.uniform(-3, 3))
    elif kind == "hairpin":  # out and back, 6 m apart
        th = np.linspace(-np.pi / 2, np.pi / 2, 200)
        xy = np.vstack(
            [np.column_stack([np.linspace(-40, 0, 50), np.full(50, -3.0)]),
             np.column_stack([3 * np.cos(th), 3 * np.sin(th)]),
             np.column_stack([np.linspace(0, -40, 50), np.full(50, 3.0)])]
        )  # fmt: skip
    else:  # a random smooth curve
        steps = rng.uniform(0.5, 3.0, 40)
        heading = np.cumsum(rng.uniform(-0.25, 0.25, 40))
        xy = np.column_stack(
            [np.cumsum(steps * np.cos(heading)), np.cumsum(steps * np.sin(heading))]
        )
    return ReferencePath.from_polyline(xy, smoothing=float(rng.choice([0.0, 1.0])))


def _rotation(a: float) -> np.ndarray:
    return np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])


def _points(ref: ReferencePath, seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = ref.xy.min(axis=0) - 15.0, ref.xy.max(axis=0) + 15.0
    pts = rng.uniform(lo, hi, (n, 2))
    k = rng.integers(0, len(ref.xy), n)
    kind = rng.integers(0, 5, n)
    pts[kind == 1] = ref.xy[k[kind == 1]]  # vertices
    near = kind == 2
    s = rng.uniform(-5.0, ref.length + 5.0, near.sum())
    pts[near] = ref.to_cartesian(s, rng.uniform(-4, 4, s.size))  # beside, beyond the ends
    pts[kind == 3] *= 1e4  # far away
    bad = rng.random(n) < 0.05
    pts[bad, rng.integers(0, 2, bad.sum())] = rng.choice([np.nan, np.inf, -np.inf], bad.sum())
    return pts


def _twin(fn, *args):
    """fn(*args) with the compiled kernels switched off."""
    old = os.environ.get(_jit.ENV_SWITCH)
    os.environ[_jit.ENV_SWITCH] = "1"
    try:
        with np.errstate(invalid="ignore"):  # non-finite points
            return fn(*args)
    finally:
        if old is None:
            del os.environ[_jit.ENV_SWITCH]
        else:
            os.environ[_jit.ENV_SWITCH] = old


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    kind=st.sampled_from(["straight", "hairpin", "curve"]),
    n=st.integers(1, 300),
    max_distance=st.sampled_from([np.inf, 3.0]),
)
def test_projection_equals_its_twin(seed, kind, n, max_distance):
    ref = _path(seed, kind)
    pts = _points(ref, seed + 1, n)
    kernel = ref.to_frenet(pts, max_distance)
    twin = _twin(ref.to_frenet, pts, max_distance)
    for k, t in zip(kernel, twin, strict=True):
        assert k.dtype == t.dtype and k.shape == t.shape
        assert np.array_equal(k, t, equal_nan=True)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    kind=st.sampled_from(["straight", "hairpin", "curve"]),
    iters=st.sampled_from([0, 1, 4, 20]),
)
def test_refinement_equals_its_twin(seed, kind, iters):
    ref = _path(seed, kind)
    rng = np.random.default_rng(seed)
    s0 = rng.uniform(0.0, ref.length, 40)
    pts = ref.to_cartesian(s0 + rng.normal(0, 0.5, 40), rng.uniform(-4, 4, 40))
    kernel = ref.refine(pts, s0, iters)
    twin = _twin(ref.refine, pts, s0, iters)
    for k, t in zip(kernel, twin, strict=True):
        assert np.array_equal(k, t, equal_nan=True)


def test_shapes_and_the_switch():
    ref = _path(3, "curve")
    grid = _points(ref, 4, 60).reshape(3, 4, 5, 2)
    s, d, inside = ref.to_frenet(grid)
    assert s.shape == d.shape == inside.shape == (3, 4, 5)
    one = ref.to_frenet(np.array([1.0, 2.0]))
    assert one[0].shape == ()
    empty = ref.to_frenet(np.zeros((0, 2)))
    assert empty[0].shape == (0,)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), kind=st.sampled_from(["straight", "hairpin", "curve"]))
def test_frenet_to_cartesian_equals_its_twin(seed, kind):
    """Reference sampled beyond both ends, offsets up to and past the curvature centre
    (NaN there), reversing and standing states, a row map with repeats."""
    from occluscope.core.planner import frenet

    ref = _path(seed, kind)  # the hairpin's 3 m radius puts d = 20 past its centre
    rng = np.random.default_rng(seed)
    r, n, steps = 5, 12, 8
    s = rng.uniform(-10.0, ref.length + 10.0, (r, steps))
    rows = rng.integers(0, r, n)
    states = [rng.normal(0, 3, (n, steps)) for _ in range(5)]
    states[2] = rng.choice([0.0, 1.0, 20.0], (n, 1)) * rng.normal(0, 1, (n, steps))
    refs = frenet._ref_at(ref, s)
    twin_refs = _twin(frenet._ref_at, ref, s)
    for k, t in zip(refs, twin_refs, strict=True):
        assert np.array_equal(k, t, equal_nan=True)
    kernel = frenet._cartesian_rows(refs, rows, *states)
    twin = _twin(frenet._cartesian_rows, refs, rows, *states)
    for k, t in zip(kernel, twin, strict=True):
        assert k.shape == (n, steps) and np.array_equal(k, t, equal_nan=True)
