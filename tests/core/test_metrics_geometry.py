"""DCE, TTCE, TTC and WTTC against a brute-force shapely loop on random rectangles."""

from __future__ import annotations

import math

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from occluscope.core.metrics import evaluate
from occluscope.core.metrics.geometry import rect_distance, rect_overlap
from occluscope.core.types import EgoParams, PhantomPredictions, TrajectoryBatch


def poly(x: float, y: float, h: float, length: float, width: float) -> shapely.Polygon:
    c, s = math.cos(h), math.sin(h)
    a, b = length / 2, width / 2
    pts = [(x + c * u - s * v, y + s * u + c * v) for u, v in ((a, b), (-a, b), (-a, -b), (a, -b))]
    return shapely.Polygon(pts)


def random_case(seed: int, n: int, p: int, steps: int, spread: float):
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * 0.1
    shape = (n, steps)
    traj = TrajectoryBatch(
        t=t,
        x=rng.uniform(-spread, spread, shape),
        y=rng.uniform(-spread, spread, shape),
        heading=rng.uniform(-np.pi, np.pi, shape),
        v=rng.uniform(0, 10, shape),
        a=np.zeros(shape),
    )
    length = rng.uniform(0.3, 6.0, p)
    width = rng.uniform(0.3, 2.5, p)
    pshape = (p, steps)
    preds = PhantomPredictions(
        t=t,
        agent=np.arange(p),
        spawn=np.arange(p),
        kind=rng.integers(0, 6, p),
        length=length,
        width=width,
        x=rng.uniform(-spread, spread, pshape),
        y=rng.uniform(-spread, spread, pshape),
        heading=rng.uniform(-np.pi, np.pi, pshape),
        v=rng.uniform(0, 10, pshape),
        cov=np.broadcast_to(np.eye(2) * 0.04, pshape + (2, 2)),
        occ_length=length[:, None] * rng.uniform(1.0, 1.5, pshape),
        occ_width=width[:, None] * rng.uniform(1.0, 2.5, pshape),
    )
    ego = EgoParams(length=float(rng.uniform(2.0, 6.0)), width=float(rng.uniform(1.0, 2.5)))
    return traj, preds, ego


def brute_force(traj, preds, ego):
    n, steps = traj.x.shape
    p = preds.n
    dist = np.empty((n, p, steps))
    occ_hit = np.empty((n, p, steps), bool)
    for i in range(n):
        for j in range(p):
            for k in range(steps):
                e = poly(traj.x[i, k], traj.y[i, k], traj.heading[i, k], ego.length, ego.width)
                args = (preds.x[j, k], preds.y[j, k], preds.heading[j, k])
                q = poly(*args, preds.length[j], preds.width[j])
                o = poly(*args, preds.occ_length[j, k], preds.occ_width[j, k])
                dist[i, j, k] = e.distance(q)
                occ_hit[i, j, k] = e.intersects(o)
    return dist, occ_hit


def first_time(hit: np.ndarray, t: np.ndarray) -> np.ndarray:
    k = np.where(hit.any(axis=2), hit.argmax(axis=2), len(t))
    kmin = k.min(axis=1)
    return np.where(kmin < len(t), t[np.minimum(kmin, len(t) - 1)], np.inf)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(1, 4),
    p=st.integers(1, 3),
    steps=st.integers(1, 6),
    spread=st.sampled_from([3.0, 8.0, 25.0]),
)
def test_distance_and_contact_match_shapely(seed, n, p, steps, spread):
    traj, preds, ego = random_case(seed, n, p, steps, spread)
    table = evaluate(traj, preds, ego, ["dce", "ttce", "ttc", "wttc"])
    dist, occ_hit = brute_force(traj, preds, ego)
    t = traj.t
    dce = dist.reshape(n, -1).min(axis=1)
    np.testing.assert_allclose(table.column("dce"), dce, atol=1e-7)
    contact = dist <= 1e-12
    np.testing.assert_array_equal(table.column("ttc"), first_time(contact, t))
    np.testing.assert_array_equal(table.column("wttc"), first_time(occ_hit, t))
    # the closest encounter happens at ttce for the named prediction
    worst = table.worst_of("dce")
    k = np.round(table.column("ttce") / 0.1).astype(int)
    np.testing.assert_allclose(dist[np.arange(n), worst, k], dce, atol=1e-7)
    assert np.all(table.column("wttc") <= table.column("ttc"))


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-8, 8),
    y=st.floats(-8, 8),
    h1=st.floats(-math.pi, math.pi),
    h2=st.floats(-math.pi, math.pi),
    l1=st.floats(0.2, 6),
    w1=st.floats(0.2, 3),
    l2=st.floats(0.2, 6),
    w2=st.floats(0.2, 3),
)
def test_rectangle_kernels(x, y, h1, h2, l1, w1, l2, w2):
    a = poly(0.0, 0.0, h1, l1, w1)
    b = poly(x, y, h2, l2, w2)
    args = (
        np.array([x]),
        np.array([y]),
        math.cos(h1),
        math.sin(h1),
        l1 / 2,
        w1 / 2,
        math.cos(h2),
        math.sin(h2),
        l2 / 2,
        w2 / 2,
    )
    d = a.distance(b)
    assert abs(rect_distance(*args)[0] - d) < 1e-9
    if d > 1e-9:
        assert not rect_overlap(*args)[0]
    elif a.intersection(b).area > 1e-9:
        assert rect_overlap(*args)[0]


def test_many_near_pairs_exercise_every_pruning_branch():
    # A dense cloud: certain overlaps (inscribed discs), certain misses (circumscribed discs)
    # and the separating-axis cases in between, for one trajectory with several steps.
    traj, preds, ego = random_case(7, 2, 3, 40, 6.0)
    table = evaluate(traj, preds, ego, ["dce", "ttc", "wttc"])
    dist, occ_hit = brute_force(traj, preds, ego)
    np.testing.assert_allclose(table.column("dce"), dist.reshape(2, -1).min(axis=1), atol=1e-7)
    np.testing.assert_array_equal(table.column("ttc"), first_time(dist <= 1e-12, traj.t))
    np.testing.assert_array_equal(table.column("wttc"), first_time(occ_hit, traj.t))


def test_separating_axis_with_a_rotated_square():
    """A 1 m square turned 45 deg reaches 0.7071 m along x from its centre; the ego's
    front face is at x = 2.25."""
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    reach = 2.25 + np.sqrt(0.5)
    hit = rect_overlap(reach - 0.01, 0.0, 1.0, 0.0, 2.25, 0.9, c, s, 0.5, 0.5)
    miss = rect_overlap(reach + 0.01, 0.0, 1.0, 0.0, 2.25, 0.9, c, s, 0.5, 0.5)
    assert hit and not miss
    # Corner to corner: a bounding-box test would overlap, the rectangles do not.
    corner = rect_overlap(1.75, 1.75, 1.0, 0.0, 1.0, 1.0, c, s, 1.0, 1.0)
    assert not corner  # its edge x + y = 3.5 - 1.414 = 2.086 passes beyond the corner (1, 1)
    assert rect_overlap(1.6, 1.6, 1.0, 0.0, 1.0, 1.0, c, s, 1.0, 1.0)
