"""The inspector in a real browser: Debian's chromium driven by playwright.

The page loads, the canvas shows the scene (pixels of the visible-area colour), changing a
threshold changes the shown count of valid trajectories, and moving the timestep moves
the ego. Bounded: about a minute on two cores with SwiftShader.
"""

from __future__ import annotations

import io
import os
import re
import time

import numpy as np
import pytest
from inspectkit import critical_step

CHROMIUM = "/usr/bin/chromium"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not os.path.exists(CHROMIUM),
        reason=f"{CHROMIUM} not installed (apt-get install -y chromium)",
    ),
]

ARGS = [
    "--no-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VISIBLE_RGB = np.array([0x81, 0xAF, 0x82])


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def _near(img: np.ndarray, rgb: np.ndarray, tol: int = 18) -> np.ndarray:
    return np.all(np.abs(img - rgb) <= tol, axis=-1)


def _stable_canvas(page, timeout: float = 45.0) -> np.ndarray:
    """Canvas pixels once two screenshots in a row agree (the scene fades in)."""
    canvas = page.locator("canvas").first
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        shot = canvas.screenshot()
        if last is not None and shot == last:
            return _pixels(shot)
        last = shot
        time.sleep(0.5)
    return _pixels(last)


def _valid_count(page) -> int:
    text = page.get_by_text(re.compile(r"Valid trajectories:")).first.inner_text()
    m = re.search(r"Valid trajectories:\s*(\d+)", text)
    assert m, text
    return int(m.group(1))


def _type_into(page, label: str, value: str) -> None:
    """Type into the number input of the control labelled `label` and confirm."""
    handle = page.evaluate_handle(
        """(label) => {
            const l = [...document.querySelectorAll('label')]
                .find(e => e.textContent.trim() === label);
            const el = document.getElementById(l.htmlFor);
            const row = el.closest('div').parentElement;
            return row.querySelector('input[type=text]') || el;
        }""",
        label,
    )
    box = handle.as_element()
    box.click()
    box.fill(value)
    box.press("Enter")


INSPECTOR = {"scenario": "right-turn-pedestrian", "max_time": 6.0, "limits": {"harm": 1.0}}


def test_page_scene_threshold_and_timestep(insp):
    from playwright.sync_api import sync_playwright

    t_start = time.monotonic()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(insp.url, timeout=30_000)
            page.wait_for_selector("canvas", timeout=30_000)
            page.get_by_text(re.compile("Valid trajectories")).first.wait_for(timeout=30_000)
            page.add_style_tag(content=".mantine-Notifications-root{display:none!important}")

            # The scene is drawn: the visible area's green is on the canvas.
            img = _stable_canvas(page)
            green = _near(img, VISIBLE_RGB).mean()
            assert green > 0.002, f"visible-area colour covers only {green:.4%} of the canvas"

            # A stricter threshold changes the shown count of valid trajectories.
            k = critical_step(insp)
            _type_into(page, "Timestep", str(k))
            deadline = time.monotonic() + 15
            while insp.page.step != k and time.monotonic() < deadline:
                time.sleep(0.1)
            assert insp.page.step == k
            before = _valid_count(page)
            _type_into(page, "cp max", "0")
            page.get_by_label("Limit cp").check()
            deadline = time.monotonic() + 20
            after = before
            while after == before and time.monotonic() < deadline:
                time.sleep(0.2)
                after = _valid_count(page)
            assert after != before, f"valid count stayed {before}"

            # Moving the timestep moves the ego (server-side pose and pixels on screen).
            assert insp.wait_idle(120)
            a = _stable_canvas(page, 20)
            xy0 = np.asarray(insp.page.scene.sink._handles["ego/body"][0].batched_positions)[0, :2]
            _type_into(page, "Timestep", str(max(insp.page.n_frames() - 1, 1)))
            deadline = time.monotonic() + 15
            while insp.page.step == k and time.monotonic() < deadline:
                time.sleep(0.1)
            insp.page.refresh(wait=True)  # the drawing thread may still be on it
            xy1 = np.asarray(insp.page.scene.sink._handles["ego/body"][0].batched_positions)[0, :2]
            assert np.linalg.norm(xy1 - xy0) > 1.0
            b = _stable_canvas(page, 20)
            changed = np.any(np.abs(a - b) > 30, axis=-1).mean()
            assert changed > 0.001, "the canvas did not change when the timestep moved"

            # A value out of range typed into the page is corrected, and the page says so.
            _type_into(page, "cp max", "-5")
            page.get_by_text(re.compile(r"cp max: -5 is outside 0\.\.1")).first.wait_for(
                timeout=15_000
            )
            assert insp.page.panel.h_value["cp"].value == 0.0

            # With "Camera follows ego" the browser's camera is centred on the ego.
            page.get_by_role("tab", name="Layers").click()
            page.get_by_label("Camera follows ego").check()
            deadline = time.monotonic() + 15
            while not insp.page.follow and time.monotonic() < deadline:
                time.sleep(0.1)
            _type_into(page, "Timestep", "0")
            deadline = time.monotonic() + 15
            while insp.page.step != 0 and time.monotonic() < deadline:
                time.sleep(0.1)
            insp.page.refresh(wait=True)
            ego = np.asarray(insp.page.scene.sink._handles["ego/body"][0].batched_positions)[0, :2]
            (client,) = insp.server.get_clients().values()
            deadline = time.monotonic() + 15  # the page reports its camera back
            while time.monotonic() < deadline:
                look = np.asarray(client.camera.look_at)[:2]
                if np.allclose(look, ego, atol=1e-3):
                    break
                time.sleep(0.2)
            assert np.allclose(look, ego, atol=1e-3), (look, ego)
        finally:
            browser.close()
    assert time.monotonic() - t_start < 150
