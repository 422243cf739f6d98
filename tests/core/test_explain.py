"""core.explain on real frames: the phantom and the horizon step behind a failed limit."""

from __future__ import annotations

import numpy as np
import pytest

from occluscope.core.explain import explain, one_prediction
from occluscope.core.metrics import evaluate
from occluscope.core.simulation import SimConfig, simulate
from occluscope.core.types import EgoParams
from occluscope.scenarios.generate import build


@pytest.fixture(scope="module")
def frames():
    run = simulate(build("parked-cars-pedestrian"), SimConfig(max_time=2.0))
    return [f for f in run.frames if f.metrics is not None and f.predictions.n]


def _candidates(frames, metric, cond):
    for f in frames:
        j = f.metrics.index(metric)
        v = f.metrics.values[:, j]
        for i in np.flatnonzero(np.isfinite(v) & cond(v)):
            yield f, int(i), float(v[i])


def test_risk_fails_at_the_first_step_over_the_limit(frames):
    limit = 1e-4
    found = 0
    for f, i, v in _candidates(frames, "risk", lambda v: v > limit):
        e = explain(f, i, "risk", limit)
        assert e is not None and e.value == v and e.limit == limit
        assert e.prediction == f.metrics.worst_of("risk")[i]
        assert e.agent == f.predictions.agent[e.prediction]
        assert e.spawn == f.predictions.spawn[e.prediction] and 0 <= e.spawn < f.spawn.n
        one = evaluate(
            f.candidates.take([i]), one_prediction(f.predictions, e.prediction), EgoParams()
        )
        assert one.column("risk")[0] == pytest.approx(v)  # that prediction is the worst
        series = one.per_step["risk"][0]
        assert series[e.step] > limit and np.all(np.nan_to_num(series[: e.step]) <= limit)
        assert e.time == pytest.approx(f.candidates.t[e.step] - f.candidates.t[0])
        assert "first step with risk above" in e.how
        found += 1
        if found >= 5:
            break
    assert found, "no candidate fails the risk limit in these frames"


def test_times_point_at_their_step_and_no_conflict_has_no_explanation(frames):
    hits = list(_candidates(frames, "ttc", np.isfinite))[:3]
    assert hits, "no candidate ever touches a phantom"
    for f, i, v in hits:
        e = explain(f, i, "ttc", 99.0)
        assert e is not None and e.how == "first contact"
        assert e.time == pytest.approx(v, abs=1e-9)
    f = frames[0]
    free = np.flatnonzero(f.metrics.worst_of("cp") < 0)
    if free.size:
        assert explain(f, int(free[0]), "cp", 0.1) is None
    checked = 0
    for name in ("harm", "dce", "btn", "wttc", "ttce", "cp"):
        for f2, i2, _ in list(_candidates(frames, name, lambda v: v > 0))[:1]:
            e = explain(f2, i2, name, 0.0)
            assert e is not None and 0 <= e.step < f2.candidates.steps, name
            checked += 1
    assert checked >= 4
