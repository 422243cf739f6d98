"""Helpers for the inspector's browser tests: Debian's chromium driven by playwright (no
browser download), a page of the inspector opened in it, and readers of its pixels."""

from __future__ import annotations

import io
import os
import re
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from occluscope.app.inspector import Inspector
from occluscope.app.inspector.page import Page

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
needs_chromium = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not os.path.exists(CHROMIUM),
        reason=f"{CHROMIUM} not installed (apt-get install -y chromium)",
    ),
]


@contextmanager
def chromium() -> Iterator:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield browser
        finally:
            browser.close()


SCENE_CANVAS = "canvas[data-engine]"  # three.js marks the scene's WebGL canvas


def open_tab(browser, insp: Inspector, size=(1280, 800), **kw) -> tuple:
    """A browser tab on the inspector and the server's page for it, once it shows."""
    before = set(insp.pages)
    tab = browser.new_page(viewport={"width": size[0], "height": size[1]}, **kw)
    tab.goto(insp.url, timeout=60_000)
    # the scene's canvas: the Run tab's charts are canvases too (of no size while hidden)
    tab.wait_for_selector(SCENE_CANVAS, timeout=90_000)
    tab.get_by_text(re.compile("Valid trajectories")).first.wait_for(timeout=60_000)
    tab.add_style_tag(content=".mantine-Notifications-root{display:none!important}")
    end = time.monotonic() + 20
    while not set(insp.pages) - before and time.monotonic() < end:
        time.sleep(0.05)
    (cid,) = set(insp.pages) - before
    page: Page = insp.pages[cid]
    return tab, page


def pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def greenish(img: np.ndarray, by: int = 6) -> np.ndarray:
    """Pixels whose green exceeds red and blue by `by`: the visible area as drawn (its
    colour blended at its opacity and lit, so not its RGB), the one large green region."""
    img = img[..., :3].astype(int)
    return img[..., 1] - np.maximum(img[..., 0], img[..., 2]) >= by


def stable_canvas(tab, timeout: float = 45.0, drawn=None) -> np.ndarray:
    """Canvas pixels once two screenshots in a row agree (the scene fades in) and, with
    `drawn` (a test on the pixels), pass it: on a loaded machine the page can rest a
    moment with only part of the scene's nodes made."""
    canvas = tab.locator(SCENE_CANVAS).first
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        shot = canvas.screenshot()
        if last is not None and shot == last and (drawn is None or drawn(pixels(shot))):
            return pixels(shot)
        last = shot
        time.sleep(0.5)
    return pixels(last)


def shown_valid_count(tab) -> int:
    text = tab.get_by_text(re.compile(r"Valid trajectories:")).first.inner_text()
    m = re.search(r"Valid trajectories:\s*(\d+)", text)
    assert m, text
    return int(m.group(1))


def type_into(tab, label: str, value: str, confirm: str = "Enter") -> None:
    """Type into the text or number input of the control labelled `label`, then confirm
    (a key, or "" for none)."""
    handle = tab.evaluate_handle(
        """(label) => {
            const l = [...document.querySelectorAll('label')]
                .find(e => e.textContent.trim() === label);
            const el = document.getElementById(l.htmlFor);
            if (el && el.tagName === 'INPUT') return el;
            let row = l.parentElement;
            while (row && !row.querySelector('input')) row = row.parentElement;
            return row.querySelector('input[type=text]') || row.querySelector('input');
        }""",
        label,
    )
    box = handle.as_element()
    # focus, not click: the panel re-lays itself out while runs stream in, and a click
    # waits for the element to stand still
    box.focus()
    box.fill(value)
    if confirm:
        box.press(confirm)


def check(tab, label: str) -> None:
    """Tick the checkbox labelled `label` (a click event sent to it: the panel re-lays
    itself out while runs stream in, and a pointer click waits for it to stand still)."""
    box = tab.get_by_label(label)
    if not box.is_checked():
        box.dispatch_event("click")
