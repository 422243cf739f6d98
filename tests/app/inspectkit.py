"""Helpers for the inspector tests: starting an inspector, a headless viser client (the
websocket protocol of viser 1.1: subprotocol `viser-v<version>`; server frames are
[8 B inner size][8 B compressed size][zstd msgpack][binary buffers]; client frames are
plain msgpack; a client must send a camera message before it counts), a page of its
own, and readers of what a page shows. conftest.py turns these into the `insp` and
`page` fixtures; tests import the rest from here (a module name of its own, so it never
clashes with another directory's)."""

from __future__ import annotations

import asyncio
import re
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import msgspec
import numpy as np
import pytest
import viser
import websockets
import zstandard

from occluscope.app.inspector import Inspector
from occluscope.app.inspector.page import Page


@contextmanager
def serving(*args, **kw) -> Iterator[Inspector]:
    """An inspector on 127.0.0.1, port 0 (closed after)."""
    insp = Inspector(*args, port=0, **kw)
    try:
        yield insp
    finally:
        insp.close()


@contextmanager
def headless(insp: Inspector, timeout: float = 180.0) -> Iterator[Page]:
    """A page of its own for a headless client that keeps reading what the server sends
    (in a thread), once the page's first runs are done."""
    ready = threading.Event()
    stop = threading.Event()
    box: dict = {}

    async def session() -> None:
        c = await Client.connect(insp.port, insp)
        box["page"] = c.page
        ready.set()
        while not stop.is_set():
            await c.pump(seconds=0.2)
        await c.close()

    def main() -> None:
        try:
            asyncio.run(session())
        except BaseException as e:  # noqa: BLE001 - reported by the waiting test
            box["error"] = e
            ready.set()

    t = threading.Thread(target=main, name="headless-client", daemon=True)
    t.start()
    try:
        assert ready.wait(60), "the headless client got no page"
        assert "error" not in box, box.get("error")
        page = box["page"]
        assert page.wait_idle(timeout), page.panel.h_status.content
        yield page
    finally:
        stop.set()
        t.join(10)


CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": [1.0, 0.0, 0.0, 0.0],
    "position": [0.0, 0.0, 80.0],
    "fov": 1.0,
    "near": 0.01,
    "far": 1000.0,
    "image_height": 600,
    "image_width": 800,
    "look_at": [0.0, 0.0, 0.0],
    "up_direction": [0.0, 1.0, 0.0],
}


def decode(raw: bytes) -> list[dict]:
    n_inner = int.from_bytes(raw[:8], "little")
    n_comp = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + n_comp], max_output_size=n_inner)
    return msgspec.msgpack.decode(inner)["messages"]


class Client:
    """A headless viser client: keeps the GUI state it is told about."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.messages = 0
        self.types: dict[str, int] = {}
        self.by_label: dict[str, str] = {}  # GUI label -> uuid
        self.props: dict[str, dict] = {}  # uuid -> latest props (value under "value")
        self.replay_done = False
        self.replay_messages = 0
        self.page: Page | None = None

    @classmethod
    async def connect(cls, port: int, insp: Inspector | None = None) -> Client:
        """Connect; with `insp`, wait until the client has its page (`c.page`)."""
        before = set(insp.pages) if insp is not None else set()
        ws = await websockets.connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            open_timeout=10,
        )
        c = cls(ws)
        await ws.send(msgspec.msgpack.encode(CAMERA))
        if insp is not None:  # wait until its page is built (else its GUI updates are lost)
            assert await c.pump(replay_ready, 20), c.types
            assert await c.pump(lambda _: set(insp.pages) - before, 10)
            (cid,) = set(insp.pages) - before
            c.page = insp.pages[cid]
        return c

    def _take(self, m: dict) -> None:
        self.messages += 1
        t = m["type"]
        self.types[t] = self.types.get(t, 0) + 1
        if not self.replay_done:
            self.replay_messages += 1
        if t == "ReplayDoneMessage":
            self.replay_done = True
        elif t.startswith("Gui") and isinstance(m.get("props"), dict) and "uuid" in m:
            p = dict(m["props"])
            if "value" in m:
                p["value"] = m["value"]
            self.props[m["uuid"]] = p
            if p.get("label"):
                self.by_label[p["label"]] = m["uuid"]
        elif t == "GuiUpdateMessage":
            self.props.setdefault(m["uuid"], {}).update(m["updates"])

    async def pump(self, until=lambda c: False, seconds: float = 10.0) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if until(self):
                return True
            try:
                raw = await asyncio.wait_for(self.ws.recv(), timeout=0.2)
            except TimeoutError:
                continue
            for m in decode(raw):
                self._take(m)
        return until(self)

    async def set(self, label: str, value, **extra) -> None:
        msg = {"type": "GuiUpdateMessage", "uuid": self.by_label[label]}
        msg["updates"] = {"value": value, **extra}
        await self.ws.send(msgspec.msgpack.encode(msg))
        # a browser shows what it sent; viser echoes an update to the other clients only
        self.props[msg["uuid"]]["value"] = value

    def value(self, label: str):
        return self.props[self.by_label[label]].get("value")

    def markdown(self, uuid: str) -> str:
        return self.props.get(uuid, {}).get("_markdown", "")

    async def close(self) -> None:
        await self.ws.close()


def replay_ready(c: Client) -> bool:
    return c.replay_done and "cp max" in c.by_label and c.types.get("MeshMessage", 0) > 0


def valid_count(page: Page) -> int:
    page.refresh(wait=True)  # another thread may have been drawing: see the latest
    m = re.search(r"Valid trajectories: \*\*(\d+)\*\*", page.panel.h_valid.content)
    assert m, page.panel.h_valid.content
    return int(m.group(1))


def critical_step(insp: Inspector, page: Page) -> int:
    """A step of the shown run where the phantoms give some usable trajectory a collision
    probability (so a strict limit rejects it)."""
    run = insp.runs[page.shown[page.scenario]]
    for f in run.frames:
        if f.metrics is not None:
            ok = f.feasible & f.collision_free
            cp = f.metrics.values[ok, list(f.metrics.names).index("cp")]
            if cp.size and np.nanmax(np.nan_to_num(cp, nan=0.0)) > 0.01:
                return f.step
    pytest.fail("no step with a risky usable candidate in the shown run")


def ego_xy(page: Page) -> np.ndarray:
    """The ego's position as drawn in the scene."""
    page.refresh(wait=True)
    (h,) = page.scene.sink._handles["ego/body"]
    return np.asarray(h.batched_positions)[0, :2].copy()


def until(cond, seconds: float = 15.0) -> bool:
    """Poll cond() until it holds or `seconds` pass; its last answer."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return bool(cond())
