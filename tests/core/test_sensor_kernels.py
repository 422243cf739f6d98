"""The sensor's ray casting, compiled, against its numpy twin: the same distances and edges
for rays through edge end points, along edges, parallel to them, from on an edge, and
for edges beyond the range."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from occluscope.core import sensor


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 200), e=st.integers(1, 60))
def test_rays_equal_their_twin(seed, k, e):
    rng = np.random.default_rng(seed)
    o = rng.uniform(-5, 5, 2)
    grid = rng.random() < 0.5  # axis-aligned edges on a coarse grid: exact hits and ties
    if grid:
        a = np.round(rng.uniform(-30, 30, (e, 2)))
        b = a + rng.choice([-1.0, 1.0], (e, 1)) * np.array([[1.0, 0.0]]) * rng.integers(
            1, 10, (e, 1)
        )
        o = np.round(o)
    else:
        a = rng.uniform(-60, 60, (e, 2))
        b = a + rng.normal(0, 8, (e, 2))
    ends = np.concatenate([a, b])
    through = ends[rng.integers(0, len(ends), k)] - o
    ang = np.where(
        rng.random(k) < 0.5, np.arctan2(through[:, 1], through[:, 0]), rng.uniform(-np.pi, np.pi, k)
    )
    ang = ang + rng.choice([0.0, 1e-4, -1e-4], k)
    d = np.column_stack([np.cos(ang), np.sin(ang)])
    r = float(rng.choice([5.0, 50.0]))
    kernel = sensor.cast_rays(d, a, b, o, r)
    twin = sensor.cast_rays_numpy(d, a, b, o, r)
    for x, y in zip(kernel, twin, strict=True):
        assert x.shape == (k,) and np.array_equal(x, y)
