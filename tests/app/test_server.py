"""In-process tests of the inspector: set GUI values from Python (callbacks run
synchronously), then check the scene handles and the inspector's state."""

from __future__ import annotations

import socket
import stat
import threading
import time

import numpy as np
import pytest
from inspectkit import critical_step, ego_xy, headless, serving, valid_count

from occluscope.app.common import UserError
from occluscope.app.inspector import Inspector
from occluscope.app.inspector.serving import check_bind, open_server

MAX_TIME = 4.5  # short closed loops (behind parked cars phantoms matter from the start)
INSPECTOR = {"scenario": "parked-cars-pedestrian", "max_time": MAX_TIME, "max_runs": 4}


def test_binds_localhost_and_prints_url(insp):
    assert insp.host == "127.0.0.1"
    assert insp.url == f"http://127.0.0.1:{insp.port}"
    with socket.create_connection(("127.0.0.1", insp.port), timeout=2):
        pass


def test_busy_port_is_a_clear_error():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    port = s.getsockname()[1]
    try:
        with pytest.raises(UserError, match=f"port {port} .*already in use"):
            check_bind("127.0.0.1", port)
        with pytest.raises(UserError, match=f"port {port}"):
            open_server("127.0.0.1", port)
    finally:
        s.close()
    with pytest.raises(UserError, match="host"):
        check_bind("no-such-host.invalid", 0)


def test_cli_busy_port_one_line(capsys):
    from occluscope.app.cli import main

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        code = main(["serve", "--port", str(s.getsockname()[1])])
    finally:
        s.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "already in use" in err[0]


def test_scene_has_every_layer_and_ready_status(insp, page):
    names = page.scene.sink.names
    for n in (
        "road/lanelets",
        "road/reference",
        "visibility/visible",
        "ego/body",
        "trajectories/chosen",
        "obstacles/detected",
    ):
        assert n in names, n
    assert "Ready" in page.panel.h_status.content
    assert page.panel.h_progress.value == 100.0
    assert valid_count(page) >= 0
    assert "candidates" in page.panel.h_facts.content and "timings" in page.panel.h_facts.content
    assert "current" in page.panel.h_summary.content and "baseline" in page.panel.h_summary.content


def test_timestep_moves_ego_and_slider_range(insp, page):
    n = page.n_frames()
    assert n > 5 and page.panel.h_step.max == n - 1
    page.panel.h_step.value = 0
    a = ego_xy(page)
    page.panel.h_step.value = n - 1
    b = ego_xy(page)
    assert np.linalg.norm(b - a) > 1.0
    page.panel.step_by(-1)
    assert page.step == n - 2
    page.panel.h_step.value = 0


def test_threshold_rejudges_at_once_then_reruns_keeping_the_timestep(insp, page):
    page.panel.set_limits({"harm": 1.0})
    assert insp.wait_idle(120)
    k = critical_step(insp, page)
    page.panel.h_step.value = k
    loose = valid_count(page)
    old_key = page.shown[page.scenario]
    t0 = time.perf_counter()
    page.panel.set_limits({"harm": 0.0, "cp": 0.0})  # re-judged synchronously on the stored table
    strict = valid_count(page)
    assert strict < loose
    assert insp.wait_idle(120)
    took = time.perf_counter() - t0
    new_key = page.shown[page.scenario]
    assert new_key == page.wanted_key() != old_key
    assert page.previous[page.scenario] == old_key
    assert page.step == k and int(page.panel.h_step.value) == k
    assert "previous" in page.panel.h_summary.content
    print(f"threshold change to new run shown: {took:.2f} s")


def test_trajectory_inspector_by_rank_and_index(insp, page):
    page.panel.set_limits({"harm": 0.0})
    insp.wait_idle(120)
    page.panel.h_pick_mode.value = "rank"
    page.panel.h_pick.value = 0
    page.refresh(wait=True)
    text = page.panel.h_inspect.content
    assert "rank 0" in text and "cost" in text and "| harm |" in text
    page.panel.h_pick_mode.value = "index"
    page.panel.h_pick.value = 2
    page.refresh(wait=True)
    assert "**#2**" in page.panel.h_inspect.content
    assert "trajectories/selected" in page.scene.sink.names
    # a candidate inside the funnel lists its metrics and failed limits; one rejected
    # before it (infeasible or colliding) says so instead of a column of n/a
    page.refresh(wait=True)
    frame = page.view().frame
    inside = np.flatnonzero(frame.feasible & frame.collision_free)
    outside = np.flatnonzero(~(frame.feasible & frame.collision_free))
    assert inside.size and outside.size
    page.panel.h_pick.value = int(inside[0])
    page.refresh(wait=True)
    assert "failed limits:" in page.panel.h_inspect.content
    page.panel.h_pick.value = int(outside[0])
    page.refresh(wait=True)
    text = page.panel.h_inspect.content
    assert "metrics not evaluated" in text and "| harm |" not in text
    page.panel.h_pick.value = 0


def test_out_of_range_inputs_are_corrected_with_a_message(insp, page):
    assert insp.wait_idle(120)
    page.panel.h_value["btn"].value = -5.0
    page.refresh(wait=True)
    assert page.panel.h_value["btn"].value == "0" and page.panel.committed["btn"] == 0.0
    assert "Input corrected:** btn max: -5 is outside 0..3, using 0" in page.panel.h_status.content
    page.panel.h_value["btn"].value = 0.5  # a good value clears the message
    page.refresh(wait=True)
    assert "Input corrected" not in page.panel.h_status.content
    n = page.n_frames()
    page.panel.h_step.value = 99999
    page.refresh(wait=True)
    assert f"Timestep: 99999 is outside 0..{n - 1}, showing {n - 1}" in page.panel.h_status.content
    page.panel.h_step.value = 0
    page.refresh(wait=True)
    assert "Input corrected" not in page.panel.h_status.content
    page.panel.h_pick_mode.value = "index"
    page.panel.h_pick.value = 99999
    page.refresh(wait=True)
    m = page.view().frame.candidates.n
    assert page.panel.h_pick.value == m - 1  # the field shows the candidate actually shown
    assert f"**#{m - 1}**" in page.panel.h_inspect.content
    assert f"Candidate: 99999 is outside 0..{m - 1}" in page.panel.h_status.content
    page.panel.h_pick.value = 0
    page.refresh(wait=True)
    assert "Input corrected" not in page.panel.h_status.content


def test_camera_starts_near_the_ego_on_long_streets(insp, page):
    from occluscope.app.inspector.scene import route_bounds

    world = insp.runs.worlds[page.scenario]
    ref = insp.runs.refs[page.scenario]
    x0, y0, x1, y1 = route_bounds(world, ref)
    whole = route_bounds(world, ref, ahead=1e9)
    assert max(x1 - x0, y1 - y0) < max(whole[2] - whole[0], whole[3] - whole[1])
    p = world.problem
    assert x0 <= p.x <= x1 and y0 <= p.y <= y1
    # the window is the road ahead of the ego, not behind it
    s, xy = np.asarray(ref.s), np.asarray(ref.xy)
    i0 = int(np.argmin(np.linalg.norm(xy - [p.x, p.y], axis=1)))
    ahead = xy[int(np.searchsorted(s, s[i0] + 50))]
    assert x0 <= ahead[0] <= x1 and y0 <= ahead[1] <= y1


def test_layer_and_hidden_toggles(insp, page):
    page.panel.h_layer["visibility"].value = False
    assert page.scene.sink._layers["visibility"].visible is False
    page.panel.h_layer["visibility"].value = True
    assert page.scene.sink._layers["visibility"].visible is True
    page.panel.h_hidden.value = False
    page.refresh(wait=True)
    assert "obstacles/hidden" not in page.scene.sink.names
    page.panel.h_hidden.value = True
    page.refresh(wait=True)
    assert "obstacles/hidden" in page.scene.sink.names


def test_client_cannot_load_an_arbitrary_path(insp, page):
    before = page.scenario
    page.panel.h_scenario.value = "/etc/passwd"
    assert page.scenario == before and page.panel.h_scenario.value == before


def test_rapid_changes_from_many_threads_converge(insp, page):
    errors = []

    def hammer(k: int) -> None:
        try:
            for j in range(25):
                page.panel.h_value["harm"].value = round(0.01 * ((k * 25 + j) % 90), 2)
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    page.panel.h_enable["harm"].value = True
    started = insp.stats["runs_started"]
    ts = [threading.Thread(target=hammer, args=(k,)) for k in range(8)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(30)
    page.panel.h_value["harm"].value = 0.37  # the last word
    assert not errors
    assert insp.wait_idle(120)
    assert page.limits.get("harm") == 0.37
    assert page.shown[page.scenario] == page.wanted_key()
    assert insp.stats["runs_started"] - started < 200 / 4  # coalesced, not one per update
    assert len(insp.runs) <= insp.max_runs


def test_failing_run_shows_error_and_server_stays_usable(insp, page, monkeypatch):
    import occluscope.core.simulation as sim

    real = sim.simulate

    def boom(*a, **k):
        raise RuntimeError("boom in the loop")

    monkeypatch.setattr(sim, "simulate", boom)
    page.panel.set_limits({"harm": 0.123})
    assert insp.wait_idle(30)
    assert "Run failed" in page.panel.h_status.content and "boom" in page.panel.h_status.content
    monkeypatch.setattr(sim, "simulate", real)
    page.panel.set_limits({"harm": 0.124})
    assert insp.wait_idle(120)
    assert "Ready" in page.panel.h_status.content


def test_save_recording(insp, page):
    path = page.save_recording()
    assert path is not None and path.is_file() and path.suffix == ".rrd"
    assert str(path.resolve()) in page.panel.h_saved.content
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # others may read what was shared
    base = page.save_recording("baseline")
    assert base is not None and "__baseline__" in base.name and base != path


def test_playback_advances(insp, page):
    page.panel.h_step.value = 1
    page.panel.h_step.value = 0
    page.panel.h_speed.value = "2x"
    page.panel.toggle_play()
    assert page.playing and page.panel.h_play.label == "Pause"
    time.sleep(0.6)
    page.panel.toggle_play()
    assert not page.playing and page.panel.h_play.label == "Play"
    assert 2 <= page.step < page.n_frames()


def test_scenario_dir_and_switching(tmp_path):
    from occluscope.core.commonroad import write_world
    from occluscope.scenarios.generate import build

    write_world(build("parked-cars-pedestrian-clear"), tmp_path / "my-street.xml")
    (tmp_path / "broken.xml").write_text("<not commonroad")
    with serving("left-turn-cyclist", tmp_path, max_time=1.0) as insp, headless(insp) as page:
        opts = list(page.panel.h_scenario.options)
        assert "my-street" in opts and "broken" in opts
        assert opts.index("my-street") > opts.index("parked-cars-pedestrian")  # by folder
        assert page.panel.h_scenario.hint == "left-turn-cyclist: bundled with occluscope"
        page.panel.h_scenario.value = "my-street"
        assert insp.wait_idle(120)
        assert page.shown["my-street"] == page.wanted_key()
        assert page.panel.h_scenario.hint == f"my-street: {tmp_path / 'my-street.xml'}"
        page.panel.h_scenario.value = "broken"
        insp.wait_idle(30)
        assert (
            "Error" in page.panel.h_status.content and "broken.xml" in page.panel.h_status.content
        )
        page.panel.h_scenario.value = "my-street"  # still usable
        assert insp.wait_idle(30) and "Ready" in page.panel.h_status.content


def test_close_is_prompt_during_a_run():
    insp = Inspector("left-turn-truck", port=0, max_time=8.0)
    time.sleep(1.0)
    t0 = time.perf_counter()
    insp.close()
    assert time.perf_counter() - t0 < 10
    assert not insp.runs.worker.is_alive()


def test_limit_controls_log_sliders_disabled_when_off_and_reset(insp, page):
    ui = page.panel
    # harm, risk and cp slide on a log scale: one decade per unit of the slider
    assert ui.h_scale["risk"].min == -4 and ui.h_scale["risk"].max == 0
    ui.h_enable["risk"].value = True
    ui.h_scale["risk"].value = -2.5
    assert page.limits["risk"] == pytest.approx(10**-2.5, rel=1e-3)
    assert ui.h_value["risk"].value == f"{10**-2.5:.3g}"
    ui.h_scale["ttc"].value = 2.0  # times slide linearly
    assert ui.committed["ttc"] == 2.0
    # with the occlusion module off the limit controls are greyed out
    ui.h_occlusion.value = False
    assert all(ui.h_value[n].disabled and ui.h_enable[n].disabled for n in ui.h_value)
    ui.h_occlusion.value = True
    assert not any(ui.h_value[n].disabled for n in ui.h_value)
    ui.set_limits({"cp": 0.2, "dce": 2.0})
    ui.reset_limits()  # what the "Reset to the paper's defaults" button calls
    assert page.limits == {"risk": 0.01} and page.occlusion
    assert ui.h_value["risk"].value == "0.01" and ui.h_enable["risk"].value
    assert not ui.h_enable["cp"].value and ui.h_scale["risk"].value == -2.0
    assert insp.wait_idle(120)


def test_occlusion_memory_is_a_limit_of_the_page(insp, page):
    """The memory toggle lives in the Limits tab, per page: off at first (the paper's
    method), part of the run the page asks for, greyed out and left out of the run with
    the occlusion module off, off again after a reset."""
    ui = page.panel
    assert not ui.h_memory.value and not page.memory and not page.wanted_key()[3]
    ui.h_memory.value = True
    assert page.memory and page.wanted_key()[3]
    ui.h_occlusion.value = False
    assert ui.h_memory.disabled and not page.wanted_key()[3]
    ui.h_occlusion.value = True
    assert not ui.h_memory.disabled and page.wanted_key()[3]
    assert insp.wait_idle(180)
    run = insp.runs.get(page.wanted_key())
    assert run.config.memory and all(f.recall is not None for f in run.frames)
    page.refresh(wait=True)
    assert "· memory" in page.panel.h_summary.content  # the Run tab names the setting
    ui.reset_limits()
    assert not page.memory and not ui.h_memory.value
    assert insp.wait_idle(180)


def test_a_scenario_that_fails_to_load_clears_the_scene(tmp_path):
    """From a drawn scenario to a file with an obstacle of negative width: the scene is
    emptied (nothing of the previous scenario stays) and the page says what failed."""
    import re as _re

    from occluscope.core.commonroad import write_world
    from occluscope.scenarios.generate import build

    write_world(build("left-turn-cyclist"), tmp_path / "good.xml")
    xml = (tmp_path / "good.xml").read_text()
    # the first obstacle's width negative
    obst = xml.index("<dynamicObstacle")
    m = _re.compile(r"<width>[^<]*</width>").search(xml, obst)
    (tmp_path / "gap.xml").write_text(xml[: m.start()] + "<width>-1.8</width>" + xml[m.end() :])
    with serving("good", tmp_path, max_time=1.0) as insp, headless(insp) as page:
        assert "ego/body" in page.scene.sink.names and "road/lanelets" in page.scene.sink.names
        page.panel.h_scenario.value = "gap"
        assert insp.wait_idle(60)
        status = page.panel.h_status.content
        assert "gap" in status and "Error" in status and "negative size" in status, status
        assert "Traceback" not in status and "Error:** ValueError" not in status
        assert page.scene.sink.names == set(), page.scene.sink.names
        assert page.panel.h_valid.content == "Valid trajectories: -"
        page.panel.h_scenario.value = "good"  # and back: drawn again
        assert insp.wait_idle(60) and "ego/body" in page.scene.sink.names


def test_an_internal_error_reaches_the_page_as_one_line(insp, page, monkeypatch):
    import occluscope.core.simulation as sim

    def broken(*a, **k):
        raise ValueError("time grids differ: trajectories have dt=0.2 s\nsecond line")

    monkeypatch.setattr(sim, "simulate", broken)
    page.panel.set_limits({"harm": 0.321})
    assert insp.wait_idle(30)
    status = page.panel.h_status.content
    assert "time grids differ" in status and "internal error" in status
    assert "ValueError" not in status and "second line" not in status


def test_a_frame_is_drawn_whole_in_place(insp, page):
    """Stepping and playing update the scene's nodes in place: no node is removed and
    made again (a page showed such frames half drawn: the candidate fan without the ego
    box or the obstacles, whose nodes were being made anew)."""
    import asyncio

    from inspectkit import Client

    async def watch() -> dict[str, int]:
        c = await Client.connect(insp.port, insp)
        p = c.page
        assert p.wait_idle(60)
        p.panel.h_step.value = 1
        p.refresh(wait=True)
        await c.pump(seconds=1.0)
        before = dict(c.types)
        for k in range(2, 8):
            p.panel.h_step.value = k
            p.refresh(wait=True)
            await c.pump(seconds=0.2)
        await c.pump(seconds=1.0)
        await c.close()
        return {t: c.types.get(t, 0) - before.get(t, 0) for t in c.types}

    new = asyncio.run(watch())
    made = {t: n for t, n in new.items() if t.endswith("Message") and n and "Update" not in t}
    assert new.get("RemoveSceneNodeMessage", 0) == 0, new
    for t in ("BatchedMeshesMessage", "LineSegmentsMessage", "PointCloudMessage", "MeshMessage"):
        assert made.get(t, 0) == 0, made


def test_click_a_candidate_and_see_which_phantom_and_step_fail_it(insp, page):
    """A click in the scene on a candidate's path picks it; the Inspect tab says, for
    each limit it fails, which phantom and which horizon step make it fail, and the scene
    marks both positions at that step."""
    from types import SimpleNamespace

    from occluscope.core.assess import failed_limits

    page.panel.set_limits({"risk": 1e-4, "cp": 1e-3})
    assert insp.wait_idle(120)
    run = insp.runs[page.shown[page.scenario]]
    limits = {"risk": 1e-4, "cp": 1e-3}
    hit = next(
        (f.step, int(i))
        for f in run.frames
        if f.metrics is not None
        for i in np.flatnonzero(f.feasible & f.collision_free)
        if failed_limits(f.metrics, int(i), limits)
    )
    page.panel.h_step.value = hit[0]
    frame = page.view().frame
    i = hit[1]
    k = frame.candidates.steps - 1  # a path's end tells the fan's paths apart best
    x, y = float(frame.candidates.x[i, k]), float(frame.candidates.y[i, k])
    radius = max(0.5, 0.02 * 40.0)  # the page's click tolerance at 40 m
    click = SimpleNamespace(ray_origin=(x, y, 40.0), ray_direction=(0.0, 0.0, -1.0), client=None)
    page._on_click(click)  # what viser calls for a click in this page's scene
    page.refresh(wait=True)
    v = page.view()
    assert v.setting.pick_mode == "index" and page.panel.h_pick_mode.value == "index"
    picked = v.picked
    fr = v.frame
    assert np.hypot(fr.candidates.x[picked, k] - x, fr.candidates.y[picked, k] - y) <= radius
    text_ = page.panel.h_inspect.content
    failing = failed_limits(fr.metrics, picked, v.limits)
    assert failing and len(v.explanations) == len(failing)
    for e in v.explanations:
        assert f"**{e.metric}**" in text_ and f"horizon step **{e.step}**" in text_
        assert f"phantom {e.kind.label}" in text_
    (h,) = page.scene.sink._handles["trajectories/conflict"]
    assert np.asarray(h.points).shape == (2 * len(v.explanations), 3) and h.visible
    # a click on empty ground picks nothing
    far = SimpleNamespace(
        ray_origin=(x + 500, y + 500, 40.0), ray_direction=(0, 0, -1), client=None
    )
    page._on_click(far)
    assert page.view().picked == picked
    page.panel.reset_limits()
    assert insp.wait_idle(120)


def test_open_a_file_from_disk_in_the_page(insp, page, tmp_path):
    """A CommonRoad file opened in the page is checked like any other input, kept in a
    private temporary folder, offered to this page only, and loaded; a broken one is a
    one-line message and is not kept."""
    import asyncio
    from types import SimpleNamespace

    from inspectkit import Client

    from occluscope.core.commonroad import write_world
    from occluscope.scenarios.generate import build

    write_world(build("left-turn-cyclist-clear"), tmp_path / "mine.xml")
    good = (tmp_path / "mine.xml").read_bytes()
    ui = page.panel
    for name, content, says in (
        ("notes.txt", b"hello", "must end in .xml"),
        ("empty.xml", b"", "empty"),
        ("half.xml", good[:4000], "half.xml: truncated or malformed XML"),
    ):
        ui._on_upload(SimpleNamespace(name=name, content=content))
        assert says in page.view().error, page.view().error
        assert "Traceback" not in ui.h_status.content
    assert not page.uploads and not insp.catalog.uploads
    ui._on_upload(SimpleNamespace(name="../../mine.xml", content=good))
    (name,) = page.uploads
    assert name == "opened: mine" and page.scenario == name
    path = insp.catalog.path_of(name)
    assert path.read_bytes() == good and (path.stat().st_mode & 0o077) == 0
    assert (path.parent.stat().st_mode & 0o077) == 0  # a private folder
    assert insp.wait_idle(120) and page.shown[name] == page.wanted_key()
    assert name in ui.h_scenario.options
    assert "ego/body" in page.scene.sink.names

    async def other_page() -> tuple:
        c = await Client.connect(insp.port, insp)
        opts = c.page.panel.h_scenario.options
        await c.set("Scenario", name)  # it cannot pick what another page opened
        await c.pump(seconds=1.0)
        out = (opts, c.page.scenario)
        await c.close()
        return out

    opts, chosen = asyncio.run(other_page())
    assert name not in opts and chosen != name
    ui.h_scenario.value = "parked-cars-pedestrian"
    assert insp.wait_idle(120)


def test_a_tipped_camera_is_put_back_top_down_and_framing_stays_near_the_ego(insp, page):
    import asyncio

    import msgspec
    from inspectkit import CAMERA, Client

    from occluscope.app.inspector.scene import route_bounds

    async def tip() -> tuple:
        c = await Client.connect(insp.port, insp)
        cid = next(k for k, p in insp.pages.items() if p is c.page)
        cam = insp.server.get_clients()[cid].camera
        c.page.refresh(wait=True)  # its first framing is done before the mouse tips it
        await c.pump(seconds=0.5)
        framed = [float(x) for x in cam.look_at]  # a browser reports the framing back
        await c.ws.send(
            msgspec.msgpack.encode(dict(CAMERA, position=[*framed[:2], 80.0], look_at=framed))
        )
        await c.pump(seconds=0.5)
        tipped = dict(CAMERA, position=[30.0, -60.0, 25.0], look_at=[5.0, 2.0, 0.0])
        await c.ws.send(msgspec.msgpack.encode(tipped))
        await c.pump(
            lambda _: np.allclose(cam.look_at, [5.0, 2.0, 0.0]) and cam.position[2] > 50, 10
        )
        pos, look = np.asarray(cam.position), np.asarray(cam.look_at)
        c.page.panel.h_top.value = False  # and when asked, tilting is left alone
        await c.ws.send(msgspec.msgpack.encode(tipped))
        await c.pump(seconds=1.0)
        free = np.asarray(cam.position)
        await c.close()
        return pos, look, free

    pos, look, free = asyncio.run(tip())
    assert np.allclose(pos[:2], look[:2], atol=0.05) and pos[2] > look[2]
    dist = np.linalg.norm(np.array([30.0, -60.0, 25.0]) - np.array([5.0, 2.0, 0.0]))
    assert np.linalg.norm(pos - look) == pytest.approx(dist, rel=1e-3)  # zoom kept
    assert free[0] == pytest.approx(30.0)
    # before the route is known the view is the start and 60 m ahead, never the map
    world = insp.runs.worlds[page.scenario]
    x0, y0, x1, y1 = route_bounds(world, None)
    assert max(x1 - x0, y1 - y0) <= 60 + 2 * 10 + 1e-6
