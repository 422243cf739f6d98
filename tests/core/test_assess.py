"""Thresholds and the verdict."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from occluscope.core.assess import MAXIMA, MINIMA, NAMES, ThresholdError, Thresholds, judge
from occluscope.core.metrics import MetricTable, evaluate, synthetic_case

ORDER = ("ttc", "wttc", "ttce", "dce", "cp", "harm", "risk", "btn")


def table_from(values: np.ndarray, defined: np.ndarray | None = None) -> MetricTable:
    n = values.shape[0]
    defined = np.ones(values.shape, bool) if defined is None else defined
    values = np.where(defined, values, np.nan)
    return MetricTable(ORDER, values, np.zeros((n, len(ORDER)), int), defined)


metric_value = st.one_of(st.floats(0, 5), st.just(0.0), st.just(math.inf))
probability = st.floats(0, 1)


@st.composite
def tables(draw):
    n = draw(st.integers(1, 12))
    cols = []
    for name in ORDER:
        elem = probability if name in ("cp", "harm", "risk") else metric_value
        cols.append(draw(st.lists(elem, min_size=n, max_size=n)))
    values = np.array(cols, dtype=float).T
    defined = np.array(draw(st.lists(st.booleans(), min_size=n * 8, max_size=n * 8))).reshape(n, 8)
    defined |= draw(st.booleans())  # often everything defined
    return table_from(values, defined)


@st.composite
def thresholds(draw):
    kw = {}
    for name in NAMES:
        if draw(st.booleans()):
            kw[name] = draw(st.floats(0, 1) if name in ("cp", "harm", "risk") else st.floats(0, 5))
    return Thresholds(**kw)


@settings(max_examples=150, deadline=None)
@given(table=tables(), th=thresholds(), undefined_fails=st.booleans())
def test_valid_is_the_conjunction_of_the_checks(table, th, undefined_fails):
    verdict = judge(table, th, undefined_fails=undefined_fails)
    expected = np.ones(table.n, bool)
    for name, limit in th.enabled().items():
        v = table.column(name)
        ok = v <= limit if name in MAXIMA else v >= limit
        ok = np.where(table.defined_of(name), ok, not undefined_fails)
        np.testing.assert_array_equal(verdict.passed[:, table.index(name)], ok)
        expected &= ok
    np.testing.assert_array_equal(verdict.valid, expected)
    assert verdict.checked == tuple(th.enabled())
    for i in range(table.n):
        failed = verdict.failed(i)
        assert set(failed) <= set(verdict.checked)
        assert (len(failed) == 0) == verdict.valid[i]


@settings(max_examples=150, deadline=None)
@given(table=tables(), th=thresholds(), data=st.data())
def test_tightening_never_validates(table, th, data):
    tight = {}
    for name in NAMES:
        cur = getattr(th, name)
        if cur is None:
            if data.draw(st.booleans()):  # enabling a threshold is a tightening too
                top = 1.0 if name in ("cp", "harm", "risk") else 5.0
                tight[name] = data.draw(st.floats(0, top))
        elif name in MAXIMA:
            tight[name] = data.draw(st.floats(0, cur))
        else:
            tight[name] = data.draw(st.floats(cur, cur + 5))
    before = judge(table, th).valid
    after = judge(table, th.replace(**tight)).valid
    assert not np.any(after & ~before)


def test_non_strict_limits():
    values = np.array(
        [
            [math.inf, math.inf, math.inf, math.inf, 0.0, 0.0, 0.0, 0.0],
            [1.0, 1.0, 1.0, 2.0, 0.5, 0.2, 0.1, 1.0],
        ]
    )
    table = table_from(values)
    th = Thresholds(cp=0, harm=0, risk=0, btn=0, ttc=1, wttc=1, ttce=1, dce=2)
    v = judge(table, th)
    assert v.valid[0]  # "no conflict" passes everything, a maximum of 0 admits 0
    assert v.failed(1) == ("cp", "harm", "risk", "btn")  # the minima hold with equality


def test_undefined_fails_unless_told_otherwise():
    values = np.zeros((2, 8))
    defined = np.ones((2, 8), bool)
    defined[1, ORDER.index("dce")] = False
    table = table_from(values, defined)
    th = Thresholds(risk=0.5)
    assert judge(table, th).valid.all()  # the undefined column is not checked
    th = Thresholds(dce=0.0)
    assert judge(table, th).valid.tolist() == [True, False]
    assert judge(table, th, undefined_fails=False).valid.tolist() == [True, True]


def test_every_configured_threshold_is_applied():
    # each threshold alone must be able to reject
    values = np.array([[0.5, 0.5, 0.5, 0.5, 0.9, 0.9, 0.9, 2.0]])
    table = table_from(values)
    limits = {
        "ttc": 1.0,
        "wttc": 1.0,
        "ttce": 1.0,
        "dce": 1.0,
        "cp": 0.5,
        "harm": 0.5,
        "risk": 0.5,
        "btn": 1.0,
    }
    for name, limit in limits.items():
        v = judge(table, Thresholds(**{name: limit}))
        assert not v.valid[0] and v.failed(0) == (name,)


def test_missing_metric_column():
    trajs, preds, ego = synthetic_case(n=5)
    table = evaluate(trajs, preds, ego, ["ttc", "cp"])
    judge(table, Thresholds(ttc=1.0, cp=0.1))
    with pytest.raises(ThresholdError, match="btn"):
        judge(table, Thresholds(btn=0.5))


def test_rejudging_is_cheap_and_pure():
    trajs, preds, ego = synthetic_case(n=100)
    table = evaluate(trajs, preds, ego)
    a = judge(table, Thresholds(risk=0.01, dce=1.0))
    b = judge(table, Thresholds(risk=0.2))
    c = judge(table, Thresholds(risk=0.01, dce=1.0))
    np.testing.assert_array_equal(a.valid, c.valid)
    assert np.all(b.valid | ~a.valid)  # b is looser than a
    assert a.names == table.names


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"speed": 1.0}, "unknown threshold 'speed'; valid: harm, risk, cp, btn, ttc"),
        ({"dce": -1.0}, "dce.*negative"),
        ({"risk": float("nan")}, "risk.*NaN"),
        ({"btn": float("inf")}, "btn.*finite"),
        ({"ttc": float("inf")}, "ttc.*finite"),
        ({"ttc": -float("inf")}, "ttc.*negative"),
        ({"cp": 1.5}, "cp.*probability"),
        ({"harm": 1.01}, "harm.*probability"),
        ({"wttc": "soon"}, "wttc.*not a number"),
        ({"ttce": True}, "ttce.*not a number"),
        ({"dce": [1.0]}, "dce.*not a number"),
    ],
)
def test_bad_thresholds(kw, match):
    with pytest.raises(ThresholdError, match=match):
        Thresholds.from_mapping(kw)
    if "speed" not in kw:
        with pytest.raises(ThresholdError, match=match):
            Thresholds(**kw)


def test_threshold_error_is_a_value_error_with_one_line():
    with pytest.raises(ValueError) as info:
        Thresholds.parse(["risk=2"])
    assert "\n" not in str(info.value)


def test_parse_and_helpers():
    th = Thresholds.parse(["risk=0.01", " dce = 2 ", "btn=off", "ttc=1.5"])
    assert th.enabled() == {"risk": 0.01, "ttc": 1.5, "dce": 2.0}
    assert th.as_dict() == dict.fromkeys(NAMES) | {"risk": 0.01, "ttc": 1.5, "dce": 2.0}
    assert th.replace(risk=None).enabled() == {"ttc": 1.5, "dce": 2.0}
    assert Thresholds.from_mapping({"cp": "0.2", "harm": None}).enabled() == {"cp": 0.2}
    assert Thresholds().enabled() == {}
    for bad in (["risk"], ["=1"], ["risk=1", "risk=0.5"], ["nope=1"]):
        with pytest.raises(ThresholdError):
            Thresholds.parse(bad)
    with pytest.raises(ThresholdError, match="unknown"):
        th.replace(speed=1)
    assert Thresholds.is_maximum("btn") and not Thresholds.is_maximum("dce")
    assert set(MAXIMA) | set(MINIMA) == set(NAMES)


def test_verdict_is_frozen():
    table = table_from(np.zeros((3, 8)))
    v = judge(table, Thresholds(cp=0.1))
    with pytest.raises(ValueError):
        v.valid[0] = False


def test_violation_is_the_largest_normalised_excess():
    from occluscope.core.assess import violation

    names = ("risk", "ttc", "btn")
    values = np.array(
        [
            [0.005, 3.0, 0.0],  # passes
            [0.02, 3.0, 0.0],  # risk twice the limit: excess 1
            [0.005, 0.5, 0.0],  # ttc 1.5 s short of 2 s: 0.75
            [0.03, 1.0, 0.0],  # both: the larger, 2
            [np.nan, 3.0, 0.0],  # undefined
            [0.005, 3.0, np.inf],  # an infinite btn against a limit
        ]
    )
    defined = ~np.isnan(values)
    table = MetricTable(names, values, np.full(values.shape, -1), defined)
    v = violation(table, Thresholds(risk=0.01, ttc=2.0))
    np.testing.assert_allclose(v[:5], [0.0, 1.0, 0.75, 2.0, np.inf])
    assert v[5] == 0.0  # btn has no limit here
    assert violation(table, Thresholds(btn=0.0))[5] == np.inf
    # a limit of 0 is scaled by the metric's declared step
    zero = violation(table, Thresholds(risk=0.0))
    np.testing.assert_allclose(zero[1], 0.02 / 0.001)
    assert np.all(violation(table, Thresholds()) == 0.0)
