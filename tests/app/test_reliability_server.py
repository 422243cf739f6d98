"""The inspector under load and faults (issue 8), in-process on 127.0.0.1, port 0.

Real websocket clients speak viser's protocol (notes: subprotocol `viser-v<version>`;
server frames are [8 B inner size][8 B compressed size][zstd msgpack][binary buffers];
client frames are plain msgpack; a client must send a camera message before its GUI
updates count). Besides them, Python threads drive the GUI handles directly, as viser's
own callback pool does."""

from __future__ import annotations

import asyncio
import gc
import inspect
import random
import threading
import time
from dataclasses import replace as dc_replace
from pathlib import Path

import msgspec
import numpy as np
import psutil
import pytest
import shapely
import viser
import websockets
import zstandard
from inspectkit import valid_count

from occluscope.app.inspector import Inspector
from occluscope.app.inspector.serving import INITIAL_LIMITS
from occluscope.core.assess import Thresholds, rejudge, usable
from occluscope.core.commonroad import write_world
from occluscope.scenarios.generate import BOX, LANE, build

MAX_TIME = 1.0
SCENARIO = "parked-cars-pedestrian"
INSPECTOR = {"scenario": SCENARIO, "scenario_dir": True, "max_time": MAX_TIME, "max_runs": 4}
INSPECTOR_PER_TEST = True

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

    @classmethod
    async def connect(cls, port: int, insp: Inspector | None = None) -> Client:
        n = len(insp.server.get_clients()) if insp is not None else 0
        ws = await websockets.connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            open_timeout=10,
        )
        c = cls(ws)
        await ws.send(msgspec.msgpack.encode(CAMERA))
        if insp is not None:  # wait until viser counts it (else its GUI updates are lost)
            assert await c.pump(replay_ready, 20), c.types
            assert await c.pump(lambda _: len(insp.server.get_clients()) > n, 10)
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


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return psutil.Process().memory_info().rss / 2**20


def expected_valid(insp: Inspector) -> int:
    """The valid count recomputed from the wanted run and the wanted limits."""
    with insp.page.lock:
        run = insp.runs[insp.page.wanted_key()]
        frame = run.frames[min(insp.page.step, len(run.frames) - 1)]
        limits = dict(insp.page.limits) if insp.page.occlusion else {}
    if frame.metrics is not None:
        frame = rejudge(frame, Thresholds.from_mapping(limits))
    return int(usable(frame).sum())


def assert_converged(insp: Inspector, scenario: str, limits: dict, occlusion: bool = True):
    assert insp.wait_idle(60), insp.page.panel.h_status.content
    assert insp.page.scenario == scenario and insp.page.panel.h_scenario.value == scenario
    assert insp.page.limits == limits and insp.page.occlusion == occlusion
    want = insp.page.wanted_key()
    assert insp.page.shown[scenario] == want  # the run on screen is the last setting's
    assert "Ready" in insp.page.panel.h_status.content, insp.page.panel.h_status.content
    assert valid_count(insp) == expected_valid(insp)
    for name, h in insp.page.panel.h_enable.items():
        assert h.value == (name in limits)
        if name in limits:
            assert insp.page.panel.h_value[name].value == pytest.approx(limits[name])


@pytest.fixture
def scenario_dir(tmp_path) -> Path:
    d = tmp_path / "scenarios"
    d.mkdir()
    write_world(build("left-turn-cyclist-clear"), d / "extra.xml")
    return d


# --------------------------------------------------------------------------- binding


def test_binds_127_0_0_1_by_default(insp):
    from occluscope.app.cli import parser

    assert inspect.signature(Inspector).parameters["host"].default == "127.0.0.1"
    assert parser().parse_args(["serve"]).host == "127.0.0.1"
    listening = [
        c
        for c in psutil.Process().net_connections(kind="inet")
        if c.status == psutil.CONN_LISTEN and c.laddr.port == insp.port
    ]
    assert listening and {c.laddr.ip for c in listening} == {"127.0.0.1"}


# --------------------------------------------------------------------------- clients


def test_websocket_clients_and_rapid_threshold_updates(insp):
    """Four websocket clients at once each get the whole scene, then send 100 slider
    and checkbox updates each in a burst (400 in all); the server converges to the last
    one and every client is told the final value."""
    n_clients, per_client = 4, 100
    errors: list[BaseException] = []
    hook = threading.excepthook
    threading.excepthook = lambda a: errors.append(a.exc_value)
    final = 0.37
    fences: list[int] = []  # one entry per fence update the server has applied
    insp.page.panel.h_pick.on_update(lambda _: fences.append(1))

    async def session() -> list[Client]:
        clients = await asyncio.gather(*(Client.connect(insp.port) for _ in range(n_clients)))
        ok = await asyncio.gather(*(c.pump(replay_ready, 20) for c in clients))
        assert all(ok), [c.types for c in clients]
        for c in clients:
            assert c.value("cp max") == pytest.approx(0.3)
        # viser counts a client once its camera message is handled (after the replay)
        await asyncio.gather(
            *(c.pump(lambda _: len(insp.server.get_clients()) >= n_clients, 10) for c in clients)
        )
        assert len(insp.server.get_clients()) == n_clients

        async def burst(k: int, c: Client) -> None:
            rng = random.Random(k)
            for i in range(per_client):
                if i % 10 == 0:
                    await c.set("Limit cp", bool(i % 20 == 0))
                else:
                    await c.set("cp max", round(rng.uniform(0.0, 1.0), 2))
                if i % 25 == 0:
                    await c.pump(seconds=0.01)  # keep reading while writing

        t = time.perf_counter()
        await asyncio.gather(*(burst(k, c) for k, c in enumerate(clients)))
        took = time.perf_counter() - t
        assert took < 10, took
        # Clients have no common order: wait until the server has taken every client's
        # burst (a fence per client; viser applies one connection's updates in order)...
        for k, c in enumerate(clients):
            await c.set("Candidate", 1000 + k)
        fenced = await clients[0].pump(lambda _: len(fences) >= n_clients)
        assert fenced, fences
        # ... then the last word: client 0 turns the cp limit on at `final`
        await clients[0].set("Limit cp", True)
        await clients[0].set("cp max", final)
        told = await asyncio.gather(
            *(
                c.pump(lambda c: c.value("cp max") == final and c.value("Limit cp"), 15)
                for c in clients
            )
        )
        assert all(told), [(c.value("cp max"), c.value("Limit cp")) for c in clients]
        return clients

    try:
        clients = asyncio.run(session_with_close(session))
    finally:
        threading.excepthook = hook
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and insp.page.limits.get("cp") != final:
        time.sleep(0.05)
    assert_converged(insp, SCENARIO, {**INITIAL_LIMITS, "cp": final})
    for c in clients:
        assert c.value("cp max") == final and c.value("Limit cp") is True
    assert not errors, errors
    assert not insp.failed and insp.last_error is None
    print(
        f"\n{n_clients} websocket clients, {n_clients * per_client + 2} updates; "
        f"stats {insp.stats}; messages received {[c.messages for c in clients]}"
    )


async def session_with_close(fn):
    clients = await fn()
    await asyncio.gather(*(c.close() for c in clients))
    return clients


def test_hundreds_of_updates_from_threads_converge(insp):
    """Eight threads change thresholds, the occlusion toggle, the timestep and the
    scenario 600 times in all, as viser's callback pool would; no exception, no
    deadlock, and the view shows the last setting."""
    names = ["cp", "harm", "risk", "ttc"]
    errors: list[BaseException] = []
    barrier = threading.Barrier(8)

    def hammer(k: int) -> None:
        rng = random.Random(k)
        try:
            barrier.wait(5)
            for _ in range(75):
                r = rng.random()
                n = rng.choice(names)
                if r < 0.6:
                    lo, hi = insp.page.panel.h_value[n].min, insp.page.panel.h_value[n].max
                    insp.page.panel.h_value[n].value = round(rng.uniform(lo, hi), 2)
                elif r < 0.8:
                    insp.page.panel.h_enable[n].value = not insp.page.panel.h_enable[n].value
                elif r < 0.9:
                    insp.page.panel.h_step.value = rng.randint(0, 5)
                elif r < 0.95:
                    insp.page.panel.h_occlusion.value = not insp.page.panel.h_occlusion.value
                else:
                    insp.page.panel.h_scenario.value = rng.choice([SCENARIO, "extra"])
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=hammer, args=(k,)) for k in range(8)]
    t = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join(30)
    took = time.perf_counter() - t
    assert not any(th.is_alive() for th in threads), "deadlock: a GUI callback never returned"
    assert not errors, errors
    assert took < 20, took
    insp.page.panel.h_scenario.value = "extra"
    insp.page.panel.set_limits({"ttc": 2.5, "cp": 0.15}, occlusion=True)
    insp.page.panel.h_step.value = 3
    assert_converged(insp, "extra", {"ttc": 2.5, "cp": 0.15})
    assert insp.page.step == 3
    assert not insp.failed, insp.failed
    print(f"\n600 threaded updates in {took:.1f} s; stats {insp.stats}")


# --------------------------------------------------------------------------- memory


def test_long_session_memory_stays_flat(scenario_dir, tmp_path):
    """Switch scenarios and thresholds for ~20 s (runs of 1 s of simulated time each,
    so a few minutes of a user's switching): the inspector keeps at most `max_runs`
    runs, the scene a new client replays does not grow, and RSS stays flat."""
    max_runs = 4
    scenarios = [SCENARIO, "extra", "parked-cars-pedestrian-clear", "left-turn-cyclist"]
    rng = random.Random(8)
    with Inspector(
        SCENARIO, scenario_dir, port=0, max_time=MAX_TIME, out_dir=tmp_path, max_runs=max_runs
    ) as insp:

        def cycle(n: int) -> None:
            for _ in range(n):
                insp.page.panel.h_scenario.value = rng.choice(scenarios)
                name = rng.choice(["cp", "harm", "risk", "ttc", "dce"])
                lo, hi = insp.page.panel.h_value[name].min, insp.page.panel.h_value[name].max
                insp.page.panel.set_limits({name: round(rng.uniform(lo, hi), 2)})
                if rng.random() < 0.7:
                    assert insp.wait_idle(60), insp.page.panel.h_status.content
                insp.page.panel.h_step.value = rng.randint(0, 9)

        async def replay_size() -> int:
            c = await Client.connect(insp.port)
            assert await c.pump(replay_ready, 20)
            await c.close()
            return c.replay_messages

        cycle(12)  # warm up: every scenario loaded, caches full, imports done
        assert insp.wait_idle(60)
        gc.collect()
        before, replay_before = rss_mb(), asyncio.run(replay_size())
        t, switches = time.perf_counter(), 0
        while time.perf_counter() - t < 18:
            cycle(5)
            switches += 5
            assert len(insp.runs) <= max_runs
            assert len(insp.runs.worlds) <= 4 and len(insp.failed) <= 16
        assert insp.wait_idle(60)
        gc.collect()
        after, replay_after = rss_mb(), asyncio.run(replay_size())
        runs_alive = sum(1 for o in gc.get_objects() if type(o).__name__ == "Run")
        print(
            f"\n{switches} switches in {time.perf_counter() - t:.0f} s, "
            f"{insp.stats['runs_started']} runs started; RSS {before:.0f} -> {after:.0f} MB; "
            f"replay {replay_before} -> {replay_after} messages; Run objects alive {runs_alive}"
        )
        assert len(insp.runs) <= max_runs
        assert runs_alive <= max_runs + 2  # the cache plus at most a live/shown one
        assert insp.stats["runs_done"] > max_runs * 3  # the cache really was churned
        assert after - before < 150, (before, after)
        assert replay_after <= replay_before * 1.5 + 50


# --------------------------------------------------------------------------- faults


def test_run_that_raises_shows_the_error_and_server_stays_usable(insp, monkeypatch):
    import occluscope.core.simulation as sim

    real = sim.simulate

    def broken(world, cfg=None, on_frame=None, should_stop=None):
        def explode_after_three(fr):
            if on_frame is not None:
                on_frame(fr)
            if fr.step >= 3:
                raise RuntimeError("planted failure inside the simulation")

        return real(world, cfg, on_frame=explode_after_three, should_stop=should_stop)

    async def watch(expect: str) -> Client:
        c = await Client.connect(insp.port, insp)
        uuid = insp.page.panel.h_status._impl.uuid
        monkeypatch.setattr(sim, "simulate", broken)
        insp.page.panel.set_limits({"harm": 0.2, "cp": 0.21})
        ok = await c.pump(lambda c: expect in c.markdown(uuid), 20)
        await c.close()
        assert ok, c.markdown(uuid)
        return c

    asyncio.run(watch("planted failure"))
    assert insp.wait_idle(30)
    status = insp.page.panel.h_status.content
    assert "Run failed" in status and "planted failure inside the simulation" in status
    key = insp.page.wanted_key()
    assert "planted failure" in insp.failed[key]
    # the server lives on: fix the fault, change a setting, get a run
    monkeypatch.setattr(sim, "simulate", real)
    insp.page.panel.set_limits({"harm": 0.2, "cp": 0.22})
    assert_converged(insp, SCENARIO, {"harm": 0.2, "cp": 0.22})
    assert "Run failed" not in insp.page.panel.h_status.content
    # and back to the failed setting: it is retried only when asked, the error is kept
    insp.page.panel.set_limits({"harm": 0.2, "cp": 0.21})
    assert insp.wait_idle(30)
    assert "planted failure" in insp.page.panel.h_status.content


def test_hostile_client_values_are_rejected(insp, scenario_dir, tmp_path, monkeypatch):
    """A client sends a dropdown value that is a path (inside and outside the scenario
    folder, relative, absolute), injects its own dropdown options, and out-of-range or
    non-finite slider values. No path is ever loaded, the server keeps working."""
    import occluscope.core.commonroad as sc

    outside = tmp_path / "outside"
    outside.mkdir()
    write_world(build("left-turn-truck"), outside / "secret.xml")
    loaded: list[str] = []
    real = sc.load_world

    def spy(path, *a, **k):
        loaded.append(str(path))
        return real(path, *a, **k)

    monkeypatch.setattr(sc, "load_world", spy)
    hostile = [
        str(outside / "secret.xml"),
        "../outside/secret.xml",
        str(scenario_dir / "extra.xml"),
        "/etc/passwd",
        "extra.xml",
        "",
    ]

    async def attack() -> Client:
        c = await Client.connect(insp.port, insp)
        for v in hostile:
            await c.set("Scenario", v)
        await c.set("Scenario", str(outside / "secret.xml"), options=[str(outside / "secret.xml")])
        for v in (5.0, -3.0, float("nan"), float("inf"), 1e300):
            await c.set("cp max", v)
        await c.set("Limit cp", True)
        await c.pump(seconds=3.0)  # generous: the full suite loads both cores
        return c

    c = asyncio.run(session_one(attack))
    assert insp.wait_idle(30), insp.page.panel.h_status.content
    assert not any("secret" in p or "passwd" in p for p in loaded), loaded
    assert insp.page.scenario == SCENARIO and insp.page.panel.h_scenario.value == SCENARIO
    assert all("secret" not in n for n in insp.catalog.names())
    assert list(insp.page.panel.h_scenario.options) == insp.catalog.names()
    assert c.value("Scenario") == SCENARIO  # the client was told the value it may have
    cp = insp.page.limits.get("cp")
    assert cp is None or 0.0 <= cp <= 1.0, insp.page.limits
    assert not insp.failed, insp.failed
    assert insp.last_error is None, insp.last_error
    # a legitimate choice still works
    insp.page.panel.h_scenario.value = "extra"
    assert insp.wait_idle(60)
    assert insp.page.scenario == "extra" and any(p.endswith("extra.xml") for p in loaded)
    assert valid_count(insp) == expected_valid(insp)


async def session_one(fn):
    c = await fn()
    await c.close()
    return c


def test_scene_names_come_from_the_catalog_only(insp, scenario_dir):
    names = insp.catalog.names()
    assert "extra" in names and all("/" not in n for n in names)
    assert np.all(
        [
            insp.catalog.entries[n] is None or insp.catalog.entries[n].parent == scenario_dir
            for n in names
        ]
    )


def test_broken_files_in_the_scenario_folder_show_errors(tmp_path, capfd):
    """A truncated file and one whose goal cannot be reached, offered from the folder:
    picking them shows the error in the page, picking a good one afterwards works."""

    d = tmp_path / "dir"
    d.mkdir()
    good = build("left-turn-cyclist")
    write_world(good, d / "good.xml")
    (d / "truncated.xml").write_text((d / "good.xml").read_text()[:5000])
    goal = dc_replace(good.problem.goal, area=shapely.box(-LANE + 0.5, -BOX - 40, -0.5, -BOX - 30))
    write_world(dc_replace(good, problem=dc_replace(good.problem, goal=goal)), d / "noway.xml")
    with Inspector("good", d, port=0, max_time=MAX_TIME, out_dir=tmp_path) as insp:
        assert insp.wait_idle(60)
        insp.page.panel.h_scenario.value = "truncated"
        assert insp.wait_idle(30)
        assert "**Error:**" in insp.page.panel.h_status.content
        assert "truncated.xml: truncated or malformed XML" in insp.page.panel.h_status.content
        insp.page.panel.h_scenario.value = "noway"
        assert insp.wait_idle(30)
        assert "Run failed" in insp.page.panel.h_status.content
        assert "goal cannot be reached" in insp.page.panel.h_status.content
        insp.page.panel.h_scenario.value = "good"
        assert_converged(insp, "good", dict(INITIAL_LIMITS))
    err = capfd.readouterr().err
    assert "Traceback" not in err, err
