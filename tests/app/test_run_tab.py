"""The Run tab's charts and the event strip, on a scenario whose baseline collides with
the pedestrian stepping out between parked cars (the limited run brakes in time)."""

from __future__ import annotations

import numpy as np

from occluscope.app.inspector import plot, text
from occluscope.core.events import EventKind

INSPECTOR = {"scenario": "parked-cars-pedestrian", "max_time": 10.0, "max_runs": 4}


def series(labels: tuple[dict, ...], name: str) -> int:
    """Index into the chart data (x first) of the series labelled `name`."""
    return 1 + [s["label"] for s in labels].index(name)


def test_velocity_chart_marks_each_runs_events(insp, page):
    v = page.view()
    assert v.baseline is not None and v.baseline.collision, "the baseline should collide"
    chart = plot.velocity_chart(v)
    hit = chart.data[series(plot.VELOCITY_SERIES, "collision (baseline)")]
    assert np.isfinite(hit).sum() == 1  # the baseline's collision has its dot
    f = next(f for f in v.baseline.frames if any(e.kind == EventKind.COLLISION for e in f.events))
    x = chart.data[0][np.isfinite(hit)][0]
    assert abs(x - f.ego_s) < 0.01 and hit[np.isfinite(hit)][0] == f.ego.v
    for run in plot.RUNS:  # every detection dot says whose it is
        assert f"detected ({run})" in [s["label"] for s in plot.VELOCITY_SERIES]
    det_base = chart.data[series(plot.VELOCITY_SERIES, "detected (baseline)")]
    assert np.isfinite(det_base).sum() >= 1
    assert len({len(d) for d in chart.data}) == 1
    # hovering shows neither the gaps' NaN nor cursor dots on them
    assert page.panel.h_plot.legend == {"live": False}
    assert page.panel.h_plot.cursor == {"points": {"show": False}}


def test_metric_chart_against_the_limit(insp, page):
    page.panel.h_metric.value = "risk"
    v = page.view()
    chart = plot.metric_chart(v, "risk")
    names = [s["label"] for s in plot.METRIC_SERIES]
    limit = chart.data[1 + names.index("limit")]
    assert np.allclose(limit, v.limits["risk"])  # the page's limit as a line
    cur = chart.data[1 + names.index("current")]
    run = insp.runs[page.shown[page.scenario]]
    want = [f.chosen_metrics()["risk"] for f in run.frames]
    assert np.allclose(cur[: len(want)], want, equal_nan=True)
    assert np.isnan(chart.data[1 + names.index("baseline")]).all()  # no metrics there
    page.panel.h_enable["risk"].value = False
    assert np.isnan(plot.metric_chart(page.view(), "risk").data[1 + names.index("limit")]).all()
    page.panel.h_enable["risk"].value = True
    assert insp.wait_idle(120)


def test_event_strip_and_jumps(insp, page):
    page.panel.set_limits({}, occlusion=False)  # the baseline as the current run
    assert insp.wait_idle(120)
    v = page.view()
    events = plot.run_events(v)
    kinds = [k for _, k, _ in events]
    assert "collision" in kinds and "detected" in kinds
    strip = page.panel.h_events.content
    assert strip == text.event_strip_html(events, v.n_frames, v.step)
    assert strip.count('title="step') == len(events) and plot.EVENT_COLORS["collision"] in strip
    page.panel.h_step.value = 0
    page.panel.jump(1)
    assert page.step == events[0][0]
    page.panel.h_step.value = v.n_frames - 1
    page.panel.jump(-1)
    last_before = max(k for k, _, _ in events if k < v.n_frames - 1)
    assert page.step == last_before
    page.panel.reset_limits()
    assert insp.wait_idle(120)
