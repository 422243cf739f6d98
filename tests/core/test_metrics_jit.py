"""Compiled kernels against their numpy twins, the switch, warm-up and the cache.

The BTN kernel and its twin read the same batched arrays; on random and adversarial scenes
(degenerate rectangles, zero speed, touching boxes on an exact grid, paths that come back,
NaN prediction steps, arbitrary contact masks) they agree to 1e-9 relative, inf == inf.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from dataclasses import fields
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from occluscope.core.metrics import Context, _jit, brake, evaluate, synthetic_case
from occluscope.core.metrics.aligned import Aligned
from occluscope.core.types import AgentType, EgoParams, PhantomPredictions, TrajectoryBatch

KINDS = ("straight", "curve", "loop", "standing", "stop-go", "grid", "reverse")


def _trajectory(rng: np.random.Generator, kind: str, t: np.ndarray) -> tuple[np.ndarray, ...]:
    steps, dt = t.size, t[1] - t[0]
    v0 = float(rng.choice([0.0, rng.uniform(0.5, 15.0)]))
    if kind == "grid":  # exact multiples of 1/8 m, axis-aligned headings
        h = float(rng.choice([0.0, math.pi / 2, math.pi]))
        ds = rng.integers(0, 9, steps) / 8.0
        ds[0] = 0.0
        s = np.cumsum(ds)
        x, y = s * round(math.cos(h)), s * round(math.sin(h))
        return x, y, np.full(steps, h), ds / dt
    if kind == "standing":
        x0, y0 = rng.uniform(-5, 5, 2)
        speed = np.full(steps, rng.choice([0.0, v0]))
        return np.full(steps, x0), np.full(steps, y0), np.full(steps, rng.uniform(-3, 3)), speed
    acc = rng.uniform(-6, 3)
    v = np.maximum(v0 + acc * t, 0.0)
    if kind == "stop-go":
        v[steps // 3 : 2 * steps // 3] = 0.0
    kappa = {"curve": rng.uniform(-0.3, 0.3), "loop": rng.choice([-1.0, 1.0]) * 2.5}.get(kind, 0.0)
    heading = rng.uniform(-math.pi, math.pi) + np.cumsum(kappa * v * dt)
    if kind == "reverse":  # drives forward, then backs up along the same line
        v = np.abs(v0 - 2 * v0 * t / t[-1])
        sign = np.where(t < t[-1] / 2, 1.0, -1.0)
        step = sign * v * dt
    else:
        step = v * dt
    x = np.cumsum(step * np.cos(heading)) - step[0] * np.cos(heading[0])
    y = np.cumsum(step * np.sin(heading)) - step[0] * np.sin(heading[0])
    return x, y, heading, v * rng.choice([1.0, 1.0, 0.0])  # sometimes v = 0 while moving


def scene(seed: int, steps: int, n: int, p: int, kinds: list[str], nan_rate: float):
    """Trajectories of the given kinds and phantoms near them (some exactly touching)."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * 0.1
    rows = [_trajectory(rng, kinds[i % len(kinds)], t) for i in range(n)]
    x, y, h, v = (np.stack([r[k] for r in rows]) for k in range(4))
    trajs = TrajectoryBatch(t=t, x=x, y=y, heading=h, v=v, a=np.zeros_like(x))
    size = np.array([[0.0, 0.0], [1e-9, 0.5], [0.3, 0.5], [2.0, 0.9], [4.8, 2.0], [12.0, 2.5]])
    pick = size[rng.integers(0, len(size), p)]
    row, step = rng.integers(0, n, p), rng.integers(0, steps, p)
    exact = rng.random(p) < 0.4
    # exact: axis-aligned, on the 1/8 m grid, often exactly touching a grid trajectory
    px0 = np.where(exact, np.round(x[row, step] * 8) / 8 + 0.125 * rng.integers(-40, 41, p), 0.0)
    py0 = np.where(exact, np.round(y[row, step] * 8) / 8 + 0.125 * rng.integers(-12, 13, p), 0.0)
    # otherwise near the point, or beside it: just clear of the ego's side (a near miss that
    # only the ego's lateral axis separates)
    side = rng.choice([-1.0, 1.0], p) * (0.9 + np.hypot(*pick.T) * 0.5 + rng.uniform(0, 0.3, p))
    beside = rng.random(p) < 0.5
    hx, hy = np.cos(h[row, step]), np.sin(h[row, step])
    off_x = np.where(beside, -hy * side + hx * rng.uniform(-3, 3, p), rng.uniform(-4, 4, p))
    off_y = np.where(beside, hx * side + hy * rng.uniform(-3, 3, p), rng.uniform(-4, 4, p))
    px0 = np.where(exact, px0, x[row, step] + off_x)
    py0 = np.where(exact, py0, y[row, step] + off_y)
    ph = np.where(exact, rng.integers(0, 4, p) * (math.pi / 2), rng.uniform(-math.pi, math.pi, p))
    pv = np.where(exact, rng.integers(0, 3, p) * 1.25, rng.uniform(0, 6, p))
    px = px0[:, None] + np.round(pv * np.cos(ph), 12)[:, None] * t
    py = py0[:, None] + np.round(pv * np.sin(ph), 12)[:, None] * t
    px[rng.random(px.shape) < nan_rate] = np.nan
    shape = (p, steps)
    preds = PhantomPredictions(
        t=t,
        agent=np.arange(p),
        spawn=np.arange(p),
        kind=[int(AgentType.CAR)] * p,
        length=pick[:, 0],
        width=pick[:, 1],
        x=px,
        y=py,
        heading=np.broadcast_to(ph[:, None], shape),
        v=np.broadcast_to(pv[:, None], shape),
        cov=np.broadcast_to(np.eye(2) * 0.01, shape + (2, 2)),
        occ_length=np.broadcast_to(pick[:, :1], shape),
        occ_width=np.broadcast_to(pick[:, 1:], shape),
    )
    return trajs, preds


def _args(arr: brake.BrakeArrays) -> list:
    return [getattr(arr, f.name) for f in fields(arr)]


def assert_same(kernel: np.ndarray, twin: np.ndarray) -> None:
    assert kernel.shape == twin.shape
    assert np.array_equal(np.isinf(kernel), np.isinf(twin)), (kernel, twin)
    fin = np.isfinite(twin)
    np.testing.assert_allclose(kernel[fin], twin[fin], rtol=1e-9, atol=0.0)
    assert not np.isnan(kernel).any()


EGO = EgoParams()


def both(trajs, preds, ego=EGO, contact=None):
    """(kernel, twin) a_req of the touching pairs (or of those the contact mask names)."""
    al = Aligned.build(trajs, preds, ego)
    mask = Context(al).get("contact").mask if contact is None else contact
    rows = np.flatnonzero(mask.any(axis=2))
    if rows.size == 0 or al.steps < 3:
        return None
    args = _args(brake.brake_arrays(al, mask, rows))
    return brake.a_req_kernel(*args), brake.a_req_numpy(*args)


scenes = st.builds(
    dict,
    seed=st.integers(0, 2**32 - 1),
    steps=st.integers(3, 30),
    n=st.integers(1, 6),
    p=st.integers(1, 4),
    kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=3),
    nan_rate=st.sampled_from([0.0, 0.0, 0.1, 0.5]),
)


@settings(max_examples=150, deadline=None)
@given(case=scenes)
def test_kernel_equals_twin_on_random_scenes(case):
    out = both(*scene(**case))
    if out is not None:
        assert_same(*out)


@settings(max_examples=60, deadline=None)
@given(case=scenes, seed=st.integers(0, 2**32 - 1), tiny=st.booleans())
def test_kernel_equals_twin_for_any_contact_mask_and_ego(case, seed, tiny):
    """The arrays need not come from a consistent scene: arbitrary contact masks (incl. at
    steps 0 and 1), a degenerate ego."""
    trajs, preds = scene(**case)
    rng = np.random.default_rng(seed)
    mask = rng.random((trajs.n, preds.n, trajs.steps)) < rng.choice([0.02, 0.2, 0.9])
    ego = EgoParams(length=1e-6, width=1e-6) if tiny else EgoParams()
    out = both(trajs, preds, ego, contact=mask)
    if out is not None:
        assert_same(*out)


def test_kernel_equals_twin_on_the_benchmark_case():
    trajs, preds, ego = synthetic_case(300, 30, 4, seed=2)
    kernel, twin = both(trajs, preds, ego)
    assert (twin > 0).sum() > 100
    assert_same(kernel, twin)


def test_a_near_miss_that_only_the_lateral_axis_separates():
    """Along +x (heading exactly 0) the ego's lateral projection does not move (q = 0): a
    square turned 45 degrees 0.2 m beside the ego's side is separated by that axis alone."""
    t = np.arange(31) * 0.1
    x = (8.0 * t)[None]
    z = np.zeros_like(x)
    trajs = TrajectoryBatch(t=t, x=x, y=z, heading=z, v=z + 8.0, a=z)
    half = 0.5 * math.sqrt(2.0)
    shape = (1, 31)
    preds = PhantomPredictions(
        t=t,
        agent=[0],
        spawn=[0],
        kind=[int(AgentType.CAR)],
        length=[1.0],
        width=[1.0],
        x=np.full(shape, 10.0),
        y=np.full(shape, 0.9 + half + 0.2),
        heading=np.full(shape, math.pi / 4),
        v=np.zeros(shape),
        cov=np.broadcast_to(np.eye(2) * 0.01, shape + (2, 2)),
        occ_length=np.ones(shape),
        occ_width=np.ones(shape),
    )
    contact = np.zeros((1, 1, 31), bool)
    contact[0, 0, 20] = True  # force the pair to be worked on
    kernel, twin = both(trajs, preds, contact=contact)
    assert kernel[0] == twin[0] == 0.0


def test_the_cases_reach_every_branch():
    """The random scenes do produce zeros, finite values and infinities."""
    seen = np.concatenate(
        [
            out[1]
            for s in range(40)
            if (out := both(*scene(s, 25, 6, 4, list(KINDS), 0.1))) is not None
        ]
    )
    assert (seen == 0).any() and np.isinf(seen).any() and ((seen > 0) & np.isfinite(seen)).any()


# ------------------------------------------------------------------------ the switch


def test_the_switch_selects_the_twin(monkeypatch):
    trajs, preds, ego = synthetic_case(60, 30, 4, seed=3)
    compiled = evaluate(trajs, preds, ego, ["btn"]).column("btn")

    def refuse(*args):
        raise AssertionError("the kernel ran with OCCLUSCOPE_NO_JIT=1")

    monkeypatch.setenv(_jit.ENV_SWITCH, "1")
    monkeypatch.setattr(brake, "a_req_kernel", refuse)
    assert not _jit.enabled()
    twin = evaluate(trajs, preds, ego, ["btn"]).column("btn")
    np.testing.assert_allclose(twin, compiled, rtol=1e-9)
    for value, on in (("0", True), ("", True), ("false", True), ("yes", False)):
        monkeypatch.setenv(_jit.ENV_SWITCH, value)
        assert _jit.enabled() is on


def test_warm_up_compiles_every_kernel_once_for_the_real_argument_types():
    """After warm-up, a real closed loop (obstacles, phantoms, limits) and an evaluation
    compile nothing more: every kernel has the one signature warm-up made. In a fresh
    process, since other tests call kernels with hand-made arrays of other types."""
    assert "occluscope.core.metrics.brake.a_req_kernel" in _jit.KERNELS
    code = textwrap.dedent(
        """
        from occluscope.app.common import load_scenario
        from occluscope.core.assess import Thresholds
        from occluscope.core.metrics import _jit, evaluate, synthetic_case
        from occluscope.core.simulation import SimConfig, simulate

        assert _jit.warm_up() >= 0.0
        for name in ("left-turn-truck", "parked-cars-pedestrian"):
            cfg = SimConfig(thresholds=Thresholds(risk=0.01, btn=0.5), max_time=3.0)
            simulate(load_scenario(name), cfg)
        evaluate(*synthetic_case(50, 30, 4), ["btn"])
        for kernel in _jit.KERNELS.values():
            sigs = kernel.dispatcher().signatures
            print(kernel.__name__, len(sigs), sigs if len(sigs) != 1 else "")
        """
    )
    env = {k: v for k, v in os.environ.items() if k != _jit.ENV_SWITCH}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    counts = [ln.split(" ", 2) for ln in r.stdout.splitlines()]
    assert len(counts) >= 10, r.stdout
    assert all(n == "1" for _, n, *_ in counts), r.stdout


def test_warm_up_is_free_when_switched_off(monkeypatch):
    monkeypatch.setenv(_jit.ENV_SWITCH, "1")
    assert _jit.warm_up() == 0.0


def test_kernels_call_helpers_of_their_module(tmp_path):
    mod = tmp_path / "kernels_with_helper.py"
    mod.write_text(
        textwrap.dedent(
            """
            import numpy as np
            from occluscope.core.metrics._jit import jit

            @jit()
            def square(x):
                return x * x

            @jit(example=lambda: (np.arange(3.0),))
            def total(a):
                out = 0.0
                for v in a:
                    out += square(v)
                return out
            """
        )
    )
    sys.path.insert(0, str(tmp_path))
    try:
        import kernels_with_helper as m

        assert m.total(np.arange(4.0)) == 14.0
        assert m.square(3.0) == 9.0
    finally:
        sys.path.remove(str(tmp_path))
        _jit.KERNELS.pop("kernels_with_helper.total", None)
        sys.modules.pop("kernels_with_helper", None)


# ------------------------------------------------------------------------- the cache

_PROBE = """
from occluscope.core.metrics import _jit, brake
_jit.warm_up()
stats = brake.a_req_kernel.dispatcher().stats
print(sum(stats.cache_hits.values()), stats.cache_path)
"""


def _probe(env: dict[str, str]) -> tuple[int, str]:
    full = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "OCCLUSCOPE_"))}
    r = subprocess.run(
        [sys.executable, "-c", _PROBE],
        env={**full, **env},
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    hits, path = r.stdout.split()
    return int(hits), path


def test_user_wide_cache_when_the_package_folder_cannot_be_used(tmp_path):
    """Where __pycache__ beside the source is not writable (a system-wide install) numba's
    user-wide locator takes over; forced here, as root can write anywhere."""
    env = {"HOME": str(tmp_path), "NUMBA_CACHE_LOCATOR_CLASSES": "UserWideCacheLocator"}
    first, path = _probe(env)
    second, _ = _probe(env)
    assert Path(path).is_relative_to(tmp_path / ".cache" / "numba")
    assert first == 0 and second == 1  # compiled, then loaded from there


def test_kernels_still_run_without_any_writable_cache_folder(tmp_path):
    unwritable = tmp_path / "file"
    unwritable.write_text("")  # a file where the cache folder would have to be
    env = {"HOME": str(unwritable), "NUMBA_CACHE_LOCATOR_CLASSES": "UserWideCacheLocator"}
    hits, path = _probe(env)
    assert hits == 0 and path == "None"
