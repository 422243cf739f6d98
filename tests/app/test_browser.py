"""The inspector in a real browser: Debian's chromium driven by playwright.

The page loads, the canvas shows the scene (pixels of the visible-area colour), changing a
threshold changes the shown count of valid trajectories, and moving the timestep moves
the ego. Bounded: about a minute on two cores with SwiftShader.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
from browserkit import (
    check,
    chromium,
    greenish,
    needs_chromium,
    open_tab,
    shown_valid_count,
    stable_canvas,
    type_into,
)
from inspectkit import critical_step, until

from occluscope.app.inspector.text import parse_number

pytestmark = needs_chromium
INSPECTOR = {"scenario": "right-turn-pedestrian", "max_time": 6.0, "limits": {"harm": 1.0}}


def ego_of(pg) -> np.ndarray:
    pg.refresh(wait=True)  # the drawing thread may still be on it
    return np.asarray(pg.scene.sink._handles["ego/body"][0].batched_positions)[0, :2].copy()


def test_page_scene_threshold_and_timestep(insp):
    t_start = time.monotonic()
    with chromium() as browser:
        tab, pg = open_tab(browser, insp)
        assert pg.wait_idle(120)

        # The scene is drawn: the visible area's green is on the canvas.
        img = stable_canvas(tab, drawn=lambda px: greenish(px).mean() > 0.01)
        green = greenish(img).mean()
        assert green > 0.01, f"the visible area's green covers only {green:.4%} of the canvas"

        # A stricter threshold changes the shown count of valid trajectories.
        k = critical_step(insp, pg)
        type_into(tab, "Timestep", str(k))
        assert until(lambda: pg.step == k)
        before = shown_valid_count(tab)
        type_into(tab, "cp max", "0")
        check(tab, "Limit cp")
        deadline = time.monotonic() + 20
        after = before
        while after == before and time.monotonic() < deadline:
            time.sleep(0.2)
            after = shown_valid_count(tab)
        assert after != before, f"valid count stayed {before}"

        # Moving the timestep moves the ego (server-side pose and pixels on screen).
        assert insp.wait_idle(120)
        a = stable_canvas(tab, 20)
        xy0 = ego_of(pg)
        type_into(tab, "Timestep", str(max(pg.n_frames() - 1, 1)))
        assert until(lambda: pg.step != k)
        xy1 = ego_of(pg)
        assert np.linalg.norm(xy1 - xy0) > 1.0
        b = stable_canvas(tab, 20)
        changed = np.any(np.abs(a - b) > 30, axis=-1).mean()
        assert changed > 0.001, "the canvas did not change when the timestep moved"

        # A value out of range typed into the page is corrected, and the page says so.
        type_into(tab, "cp max", "-5")
        tab.get_by_text(re.compile(r"cp max: -5 is outside 0\.\.1")).first.wait_for(timeout=15_000)
        assert parse_number(pg.panel.h_value["cp"].value) == 0.0 and pg.panel.committed["cp"] == 0.0

        # With "Camera follows ego" the browser's camera is centred on the ego.
        tab.get_by_role("tab", name="Layers").click()
        check(tab, "Camera follows ego")
        assert until(lambda: pg.follow)
        type_into(tab, "Timestep", "0")
        assert until(lambda: pg.step == 0)
        ego = ego_of(pg)
        client = insp.server.get_clients()[next(c for c, p in insp.pages.items() if p is pg)]
        look = None
        deadline = time.monotonic() + 15  # the page reports its camera back
        while time.monotonic() < deadline:
            look = np.asarray(client.camera.look_at)[:2]
            if np.allclose(look, ego, atol=1e-3):
                break
            time.sleep(0.2)
        assert np.allclose(look, ego, atol=1e-3), (look, ego)
    assert time.monotonic() - t_start < 150


def test_two_pages_step_and_set_limits_on_their_own(insp):
    """Two tabs on one server: stepping and a limit in one leave the other as it was;
    the run both want is computed once."""
    with chromium() as browser:
        tab_a, a = open_tab(browser, insp)
        tab_b, b = open_tab(browser, insp)
        assert a is not b and insp.wait_idle(120)
        started = insp.stats["runs_started"]
        type_into(tab_a, "Timestep", "7")
        assert until(lambda: a.step == 7)
        time.sleep(1.0)  # give a shared state time to leak
        assert b.step == 0 and int(b.panel.h_step.value) == 0
        xa, xb = ego_of(a), ego_of(b)
        assert np.linalg.norm(xa - xb) > 1.0  # the two scenes show different steps
        check(tab_b, "Limit cp")
        assert until(lambda: "cp" in b.limits)
        assert "cp" not in a.limits and a.panel.h_enable["cp"].value is False
        # both pages on the same setting again: one run serves both
        check(tab_a, "Limit cp")
        assert until(lambda: a.wanted_key() == b.wanted_key()) and insp.wait_idle(120)
        assert insp.stats["runs_started"] - started == 1
        assert a.shown[a.scenario] == b.shown[b.scenario] == a.wanted_key()


def test_typed_limits_are_read_as_typed_and_apply_once(insp):
    """`1e-3` typed key by key, `1e9` pasted and `0,005` with a decimal comma mean what
    they say; a half-typed value never applies, and one typed value starts one run."""
    with chromium() as browser:
        tab, pg = open_tab(browser, insp)
        assert pg.wait_idle(120)
        applied: list[dict] = []  # every setting the page asked the run cache for
        choose = pg.choose_limits
        pg.choose_limits = lambda lim, *more: (applied.append(dict(lim)), choose(lim, *more))
        check(tab, "Limit risk")
        assert until(lambda: "risk" in pg.limits)
        type_into(tab, "risk max", "", confirm="")
        tab.keyboard.type("1e-3", delay=120)  # "1", "1e", "1e-", "1e-3"
        assert until(lambda: pg.limits.get("risk") == pytest.approx(1e-3))
        time.sleep(1.0)
        assert pg.limits["risk"] == pytest.approx(1e-3) and pg.notice is None
        # never a misread value (-1 clamped to 0, 13, ...): only what was typed, and "1"
        # only if the machine was slow enough for typing to pause after it
        risks = {round(a["risk"], 9) for a in applied if "risk" in a}
        assert risks <= {0.01, 1.0, 0.001}, risks
        assert len(applied) <= 5, applied  # not one setting per keystroke
        type_into(tab, "cp max", "1e9", confirm="")  # pasted: one input event
        check(tab, "Limit cp")
        tab.get_by_text(re.compile(r"cp max: 1e\+09 is outside 0\.\.1, using 1")).first.wait_for(
            timeout=15_000
        )
        assert until(lambda: pg.limits.get("cp") == 1.0)
        check(tab, "Limit harm")
        type_into(tab, "harm max", "0,005", confirm="")
        assert until(lambda: pg.limits.get("harm") == pytest.approx(0.005))
        assert pg.panel.h_scale["harm"].value == pytest.approx(np.log10(0.005), abs=1e-3)


def test_save_recording_downloads_a_readable_rrd(insp, tmp_path):
    import rerun as rr

    with chromium() as browser:
        tab, pg = open_tab(browser, insp, accept_downloads=True)
        assert pg.wait_idle(120)
        tab.get_by_role("tab", name="Run").click()
        with tab.expect_download(timeout=60_000) as dl:
            tab.get_by_role("button", name="Save recording").click()
        got = tmp_path / dl.value.suggested_filename
        dl.value.save_as(got)
    assert got.suffix == ".rrd" and got.stat().st_size > 1000
    reader = rr.chunk.RrdReader(got)
    assert len(reader.recordings()) == 1
    paths = {c.entity_path for c in reader.stream()}
    assert "/ego/body" in paths and "/plots/motion/velocity" in paths
    assert pg.saved is not None and got.read_bytes() == open(pg.saved, "rb").read()


def test_keys_play_and_step_and_fit_to_ego(insp):
    """Space plays and pauses, the arrow keys step (not while typing into a field);
    'Fit to ego' frames the ego top-down."""
    with chromium() as browser:
        tab, pg = open_tab(browser, insp)
        assert pg.wait_idle(120)
        tab.mouse.click(200, 200)  # focus the page (a click on the scene)
        tab.keyboard.press("ArrowRight")
        tab.keyboard.press("ArrowRight")
        assert until(lambda: pg.step == 2)
        tab.keyboard.press("ArrowLeft")
        assert until(lambda: pg.step == 1)
        tab.keyboard.press("Space")
        assert until(lambda: pg.playing)
        tab.keyboard.press("Space")
        assert until(lambda: not pg.playing)
        here = pg.step
        type_into(tab, "cp max", "", confirm="")
        tab.keyboard.press("ArrowRight")  # in a text field the key moves the caret only
        time.sleep(0.5)
        assert pg.step == here
        type_into(tab, "Timestep", "20")
        assert until(lambda: pg.step == 20)
        tab.get_by_role("button", name="Fit to ego").click()
        ego = ego_of(pg)
        client = insp.server.get_clients()[next(c for c, p in insp.pages.items() if p is pg)]
        assert until(lambda: np.linalg.norm(np.asarray(client.camera.look_at)[:2] - ego) < 31)
        pos, look = np.asarray(client.camera.position), np.asarray(client.camera.look_at)
        assert np.linalg.norm(pos[:2] - look[:2]) < 0.05  # straight down
