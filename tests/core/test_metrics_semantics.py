"""No conflict vs undefined, time grids, the registry and laziness of intermediates."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from occluscope.core.metrics import (
    METRICS,
    Context,
    MetricConfig,
    MetricTable,
    evaluate,
    metric_names,
    synthetic_case,
)
from occluscope.core.metrics.aligned import Aligned
from occluscope.core.types import PhantomPredictions, TrajectoryBatch

ALL = ("ttc", "wttc", "ttce", "dce", "cp", "harm", "risk", "btn")
NO_CONFLICT = {
    "ttc": math.inf,
    "wttc": math.inf,
    "ttce": math.inf,
    "dce": math.inf,
    "cp": 0.0,
    "harm": 0.0,
    "risk": 0.0,
    "btn": 0.0,
}


@pytest.fixture(scope="module")
def case():
    return synthetic_case(n=40, t=30, p=4, seed=1)


def with_preds(preds: PhantomPredictions, **arrays) -> PhantomPredictions:
    return replace(preds, **arrays)


def test_registry_names_and_docs():
    assert metric_names() == ALL
    for name, m in METRICS.items():
        assert m.name == name and m.doc and m.worse in ("higher", "lower")
        assert m.no_conflict == NO_CONFLICT[name]


def test_zero_predictions_is_no_conflict_and_defined(case):
    trajs, _, ego = case
    table = evaluate(trajs, PhantomPredictions.empty(trajs.t), ego)
    assert table.names == ALL
    assert table.defined.all()
    assert (table.worst == -1).all()
    for name, v in NO_CONFLICT.items():
        assert np.all(table.column(name) == v)


def test_far_phantom_is_no_conflict_except_distances(case):
    trajs, preds, ego = case
    far = with_preds(preds, x=preds.x + 1e4)
    table = evaluate(trajs, far, ego)
    assert table.defined.all()
    for name in ("ttc", "wttc"):
        assert np.all(table.column(name) == math.inf)
    for name in ("cp", "harm", "risk", "btn"):
        assert np.all(table.column(name) == 0.0)
        assert np.all(table.worst_of(name) == -1)
    assert np.all(np.isfinite(table.column("dce")))  # a distance exists, it is just large
    assert np.all(table.column("dce") > 9e3)


def test_nan_tail_is_ignored(case):
    trajs, preds, ego = case
    cut = 12
    x = preds.x.copy()
    x[:, cut:] = np.nan
    tail = with_preds(preds, x=x)
    far_x = preds.x.copy()
    far_x[:, cut:] = 1e7
    far_y = preds.y.copy()
    far_y[:, cut:] = 1e7
    far = with_preds(preds, x=far_x, y=far_y)
    a, b = evaluate(trajs, tail, ego), evaluate(trajs, far, ego)
    assert a.defined.all()
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.worst, b.worst)
    # and the tail really mattered: contacts after the cut are gone
    full = evaluate(trajs, preds, ego, ["ttc"]).column("ttc")
    assert np.all(a.column("ttc")[np.isfinite(a.column("ttc"))] < cut * 0.1)
    assert np.any(full >= cut * 0.1)


def test_prediction_nan_everywhere_makes_everything_undefined(case):
    trajs, preds, ego = case
    x = preds.x.copy()
    x[2] = np.nan
    table = evaluate(trajs, with_preds(preds, x=x), ego)
    assert not table.defined.any()
    assert np.isnan(table.values).all()
    assert (table.worst == -1).all()


def test_nan_in_one_trajectory_only_affects_its_row(case):
    trajs, preds, ego = case
    y = trajs.y.copy()
    y[3, 17] = np.nan
    bad = replace(trajs, y=y)
    table = evaluate(bad, preds, ego)
    ref = evaluate(trajs, preds, ego)
    assert not table.defined[3].any() and np.isnan(table.values[3]).all()
    keep = np.arange(trajs.n) != 3
    assert table.defined[keep].all()
    np.testing.assert_array_equal(table.values[keep], ref.values[keep])
    assert np.isnan(table.per_step["cp"][3]).all()


def test_inf_is_defined_and_distinct_from_undefined(case):
    trajs, preds, ego = case
    table = evaluate(trajs, preds, ego, ["ttc"])
    inf_rows = table.column("ttc") == math.inf
    assert inf_rows.any() and table.defined_of("ttc")[inf_rows].all()


def test_common_prefix_and_time_grid_errors(case):
    trajs, preds, ego = case
    short = PhantomPredictions(
        **{f: getattr(preds, f)[:, :20] for f in ("x", "y", "heading", "v", "cov")}
        | {f: getattr(preds, f)[:, :20] for f in ("occ_length", "occ_width")}
        | {f: getattr(preds, f) for f in ("agent", "spawn", "kind", "length", "width")},
        t=preds.t[:20],
    )
    a = evaluate(trajs, short, ego)
    b = evaluate(trajs.take(slice(None)), short, ego)
    np.testing.assert_array_equal(a.values, b.values)
    assert np.all(a.column("ttce")[np.isfinite(a.column("ttce"))] <= 1.9 + 1e-9)
    coarse = replace(short, t=np.arange(20) * 0.2)
    with pytest.raises(ValueError, match="dt"):
        evaluate(trajs, coarse, ego)
    late = replace(short, t=short.t + 0.5)
    with pytest.raises(ValueError, match="start"):
        evaluate(trajs, late, ego)


def test_unknown_metric_name(case):
    trajs, preds, ego = case
    with pytest.raises(ValueError, match="unknown metric"):
        evaluate(trajs, preds, ego, ["ttc", "nope"])


def test_intermediates_are_lazy_and_shared(case):
    trajs, preds, ego = case
    ctx = Context(Aligned.build(trajs, preds, ego))
    METRICS["ttc"].compute(ctx)

    def shared():  # "pairs" (flat offsets) is the numpy twins' own intermediate
        return [c for c in ctx.computed if c != "pairs"]

    assert shared() == ["contact"]
    for name in ("cp", "harm", "risk"):
        METRICS[name].compute(ctx)
    assert shared() == ["contact", "cp", "harm"]
    for name in ALL:
        METRICS[name].compute(ctx)
    assert sorted(ctx.computed) == sorted(set(ctx.computed))  # each computed once
    assert "brake" in ctx.computed and "closest" in ctx.computed


def test_subset_equals_full_table(case):
    trajs, preds, ego = case
    full = evaluate(trajs, preds, ego)
    part = evaluate(trajs, preds, ego, ["risk", "dce"])
    assert part.names == ("risk", "dce")
    np.testing.assert_array_equal(part.column("dce"), full.column("dce"))
    np.testing.assert_array_equal(part.column("risk"), full.column("risk"))


def test_table_helpers_and_immutability(case):
    trajs, preds, ego = case
    table = evaluate(trajs, preds, ego)
    row = table.row(0)
    assert list(row) == list(ALL) and row["dce"] == table.column("dce")[0]
    with pytest.raises(KeyError):
        table.column("speed")
    with pytest.raises(ValueError):
        table.values[0, 0] = 1.0
    with pytest.raises(ValueError):
        MetricTable(("a",), np.zeros((2, 2)), np.zeros((2, 2)), np.ones((2, 2)))
    assert set(table.per_step) == {"cp", "risk"}
    assert table.per_step["cp"].shape == (trajs.n, trajs.steps)
    np.testing.assert_allclose(table.per_step["cp"].max(axis=1), table.column("cp"))


def test_config_validation():
    with pytest.raises(ValueError):
        MetricConfig(harm_min_cp=2.0)


def test_synthetic_case_consistency():
    trajs, preds, ego = synthetic_case(n=200, t=30, p=4)
    assert trajs.x.shape == (200, 30) and preds.n == 4 and preds.cov.shape == (4, 30, 2, 2)
    table = evaluate(trajs, preds, ego)
    ttc, wttc, dce, ttce = (table.column(n) for n in ("ttc", "wttc", "dce", "ttce"))
    assert np.all(wttc <= ttc)
    np.testing.assert_array_equal(dce == 0.0, np.isfinite(ttc))
    np.testing.assert_array_equal(ttce[dce == 0], ttc[dce == 0])
    assert np.all(table.column("risk") <= table.column("cp") + 1e-12)
    # a mix of conflicts and free trajectories
    assert 0 < np.isfinite(ttc).sum() < 200
    assert (table.column("btn") > 0).any() and (table.column("btn") == 0).any()


def test_trajectory_batch_take_is_consistent(case):
    trajs, preds, ego = case
    full = evaluate(trajs, preds, ego)
    idx = [5, 1, 7]
    sub = evaluate(trajs.take(idx), preds, ego)
    np.testing.assert_array_equal(sub.values, full.values[idx])
    assert isinstance(trajs.take(idx), TrajectoryBatch)


def test_a_metric_name_registers_once():
    from occluscope.core.metrics.registry import intermediate, metric

    with pytest.raises(ValueError, match="registered twice"):
        metric("ttc", unit="s", worse="lower", no_conflict=math.inf, requires=())(lambda c: c)
    with pytest.raises(ValueError, match="registered twice"):
        intermediate("contact")(lambda c: c)
    assert METRICS["ttc"].compute is not None and len(METRICS) == 8


def test_declarations_drive_the_thresholds():
    """Whether a limit is a maximum, and whether it is a probability, is what each metric
    declares; the thresholds follow."""
    from occluscope.core.assess import MAXIMA, MINIMA, PROBABILITIES, ThresholdError, Thresholds

    assert set(MAXIMA) == {n for n, m in METRICS.items() if m.worse == "higher"}
    assert set(MINIMA) == {n for n, m in METRICS.items() if m.worse == "lower"}
    for name in PROBABILITIES:
        assert METRICS[name].probability and METRICS[name].limit_range == (0.0, 1.0)
        with pytest.raises(ThresholdError, match="cannot exceed 1"):
            Thresholds.from_mapping({name: 1.5})
    for m in METRICS.values():
        lo, hi = m.limit_range
        assert lo <= m.typical_limit <= hi and m.limit_kind in ("max", "min")
