"""The inspector's rooms on their own: the run cache without viser, frozen views while a
run streams in, and an import that leaves the process alone."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np

from occluscope.app.inspector import plot
from occluscope.app.inspector.runs import Runs, baseline_key, run_key
from occluscope.app.inspector.snapshot import Setting, take_view
from occluscope.scenarios.generate import build


def _runs(max_time: float) -> Runs:
    return Runs(lambda name: build(name), max_runs=3, max_time=max_time)


def test_runs_produce_the_wanted_run_then_the_baseline_and_drop_stale_ones():
    runs = _runs(1.0)
    heard: list[tuple] = []
    runs.listen(lambda key, n: heard.append((key, n)))
    try:
        want = run_key("left-turn-cyclist", {"risk": 0.01}, True)
        runs.set_interest("page", want)
        deadline = time.monotonic() + 120
        while not runs.idle() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert want in runs and baseline_key("left-turn-cyclist") in runs
        assert (want, -1) in heard and any(k == want and n >= 1 for k, n in heard)
        # a run nobody wants any more stops at its next step and is never kept
        runs2 = run_key("left-turn-cyclist", {"risk": 0.02}, True)
        runs.set_interest("page", runs2)
        while runs.live is None and time.monotonic() < deadline:
            time.sleep(0.01)
        runs.set_interest("page", want)
        while not runs.idle() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert runs2 not in runs and runs.stats["runs_stopped"] >= 1
    finally:
        runs.close()
    assert not runs.worker.is_alive()


def test_views_stay_frozen_while_a_run_streams_in():
    """Many threads take views and chart them while frames stream in: a view never
    changes after it was taken, and its chart's series always have one length."""
    runs = _runs(3.0)
    scenario = "parked-cars-pedestrian"
    setting = Setting(scenario, (("risk", 0.01),), True, step=0)
    runs.set_interest("page", setting.want)
    problems: list[str] = []
    seen = [0]
    stop = threading.Event()

    def hammer() -> None:
        while not stop.is_set():
            v = take_view(setting, runs)
            if v.live is None:
                time.sleep(0.001)
                continue
            n = len(v.live.frames)
            seen[0] = max(seen[0], n)
            chart = plot.velocity_chart(v)
            if len({len(d) for d in chart.data}) != 1:
                problems.append(f"chart series of different lengths at {n} frames")
            time.sleep(0.002)  # frames keep streaming in meanwhile
            if len(v.live.frames) != n:
                problems.append(f"a view grew from {n} to {len(v.live.frames)} frames")

    threads = [threading.Thread(target=hammer) for _ in range(4)]
    for t in threads:
        t.start()
    try:
        deadline = time.monotonic() + 120
        while not runs.idle() and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        stop.set()
        for t in threads:
            t.join(10)
        runs.close()
    assert seen[0] > 5, "the hammer never saw the run stream in"
    assert not problems, problems[:3]
    final = take_view(setting, runs)
    assert final.live is None and final.shown is None  # the page had not adopted it
    assert isinstance(final.n_frames, int)
    assert np.isfinite(plot.velocity_chart(final).data[0]).all()


def test_importing_the_inspector_leaves_warning_filters_alone():
    """Hiding viser's warning about camera hints to closed pages is the server's business,
    done when it starts; third-party imports may add their own filters."""
    code = (
        "import warnings; import occluscope.app.inspector.serving; "
        "ours = [f for f in warnings.filters if f[1] and 'closed connection' in f[1].pattern]; "
        "assert not ours, ours"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


def test_colour_key_names_every_mark_once_in_its_own_colour():
    from occluscope.app.inspector.text import legend_items
    from occluscope.core.spawn import SpawnKind
    from occluscope.layers import drawables as d
    from occluscope.layers.spawn_points import KIND_COLORS

    items = legend_items()
    colours = [tuple(round(c, 4) for c in col) for col, _ in items]
    assert len(set(colours)) == len(colours), "two marks of the key share a colour"
    texts = " | ".join(t for _, t in items)
    assert "collision" in texts and "moving obstacle" in texts
    keyed = set(colours)
    for col in (d.COLLISION, d.HIDDEN, d.EGO, d.OBSTACLE, *KIND_COLORS.values()):
        assert tuple(round(c, 4) for c in col) in keyed
    assert KIND_COLORS[SpawnKind.DYNAMIC] != d.PHANTOM
    # ego and detected obstacles are told apart by more than a shade of blue
    assert np.abs(np.subtract(d.EGO, d.OBSTACLE)).sum() > 0.5


def test_hidden_ground_truth_is_drawn_on_top_and_labelled():
    from occluscope.core.simulation import SimConfig, simulate
    from occluscope.layers import all_frame_drawables

    run = simulate(build("left-turn-cyclist"), SimConfig(max_time=1.0))
    f = next(f for f in run.frames if f.hidden)
    ds = {x.name: x for x in all_frame_drawables(f, run.config)}
    hidden = ds["obstacles/hidden"]
    others = [x.z for n, x in ds.items() if not n.startswith("obstacles/hidden")]
    assert hidden.z > max(others)
    labels = ds["obstacles/hidden_labels"]
    assert len(labels.texts) == len(f.hidden) and all(t.startswith("hidden ") for t in labels.texts)


def test_a_scenario_opens_on_the_ego_and_the_road_ahead():
    """A reference path that starts 100 m behind the ego and a goal 500 m ahead: the view
    is the ego and the next 60 m (plus a margin), not the road behind or the whole map."""
    from types import SimpleNamespace

    import shapely

    from occluscope.app.inspector.scene import route_bounds

    x = np.linspace(-100.0, 600.0, 701)
    ref = SimpleNamespace(xy=np.column_stack([x, np.zeros_like(x)]), s=x + 100.0)
    goal = SimpleNamespace(area=shapely.box(495, -2, 505, 2), lanelets=())
    world = SimpleNamespace(problem=SimpleNamespace(x=0.0, y=0.0, heading=0.0, goal=goal))
    assert route_bounds(world, ref) == (-10.0, -10.0, 70.0, 10.0)
    near = SimpleNamespace(area=shapely.box(35, -2, 45, 2), lanelets=())
    world_near = SimpleNamespace(problem=SimpleNamespace(x=0.0, y=0.0, heading=0.0, goal=near))
    assert route_bounds(world_near, ref)[2] == 55.0  # up to the goal's far edge


def test_step_tab_says_which_phantoms_the_intention_and_the_fallback():
    """The Step tab names the phantoms placed (kind, blind spot, where), the ego's
    intention, and which fallback the planner took and why."""
    import dataclasses
    from types import SimpleNamespace

    from occluscope.app.inspector import text
    from occluscope.core.simulation import SimConfig, simulate

    run = simulate(build("left-turn-cyclist"), SimConfig(max_time=3.5))
    f = next(f for f in run.frames if f.predictions.n)
    _, table = text.facts(SimpleNamespace(frame=f))
    assert "| phantoms placed | bicycle (moving) at (" in table
    assert f"| intention | {f.intention.text} |" in table and "| fallback | no |" in table
    fb = dataclasses.replace(
        f, fallback=True, fallback_kind="least_violation", fallback_reason="why"
    )
    assert "| fallback | yes, least violation: why |" in text.facts(SimpleNamespace(frame=fb))[1]
