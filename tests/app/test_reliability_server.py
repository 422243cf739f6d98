"""The inspector under load and faults, in-process on 127.0.0.1, port 0.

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

import numpy as np
import psutil
import pytest
import shapely
from inspectkit import Client, headless, replay_ready, serving, valid_count

from occluscope.app.inspector import Inspector
from occluscope.app.inspector.serving import INITIAL_LIMITS
from occluscope.app.inspector.text import parse_number
from occluscope.core.assess import Thresholds, rejudge, usable
from occluscope.core.commonroad import write_world
from occluscope.core.metrics import METRICS
from occluscope.scenarios.generate import BOX, LANE, build

MAX_TIME = 1.0
SCENARIO = "parked-cars-pedestrian"
INSPECTOR = {"scenario": SCENARIO, "scenario_dir": True, "max_time": MAX_TIME, "max_runs": 4}
INSPECTOR_PER_TEST = True


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return psutil.Process().memory_info().rss / 2**20


def expected_valid(insp: Inspector, page) -> int:
    """The valid count recomputed from the wanted run and the wanted limits."""
    with page.lock:
        run = insp.runs[page.wanted_key()]
        frame = run.frames[min(page.step, len(run.frames) - 1)]
        limits = dict(page.limits) if page.occlusion else {}
    if frame.metrics is not None:
        frame = rejudge(frame, Thresholds.from_mapping(limits))
    return int(usable(frame).sum())


def assert_converged(insp: Inspector, page, scenario: str, limits: dict, occlusion: bool = True):
    assert insp.wait_idle(60), page.panel.h_status.content
    assert page.scenario == scenario and page.panel.h_scenario.value == scenario
    assert page.limits == limits and page.occlusion == occlusion
    want = page.wanted_key()
    assert page.shown[scenario] == want  # the run on screen is the last setting's
    assert "Ready" in page.panel.h_status.content, page.panel.h_status.content
    assert valid_count(page) == expected_valid(insp, page)
    for name, h in page.panel.h_enable.items():
        assert h.value == (name in limits)
        if name in limits:
            assert parse_number(page.panel.h_value[name].value) == pytest.approx(limits[name])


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
    """Four websocket clients at once each get a page of their own, then send 100 slider
    and checkbox updates each in a burst (400 in all); every page converges to the last
    value its own client sent, and no client is told another's value."""
    n_clients, per_client = 4, 100
    errors: list[BaseException] = []
    hook = threading.excepthook
    threading.excepthook = lambda a: errors.append(a.exc_value)
    finals = [round(0.31 + 0.02 * k, 2) for k in range(n_clients)]
    fences: dict[int, int] = {}  # page index -> fence updates the server has applied

    async def session() -> list[Client]:
        clients = []
        for _ in range(n_clients):  # one at a time: each client learns which page is its
            clients.append(await Client.connect(insp.port, insp))
        for k, c in enumerate(clients):
            assert parse_number(c.value("cp max")) == pytest.approx(0.3)
            c.page.panel.h_pick.on_update(lambda _, k=k: fences.__setitem__(k, 1))
        assert len({id(c.page) for c in clients}) == n_clients

        async def burst(k: int, c: Client) -> None:
            rng = random.Random(k)
            for i in range(per_client):
                if i % 10 == 0:
                    await c.set("Limit cp", bool(i % 20 == 0))
                else:
                    await c.set("cp max", f"{rng.uniform(0.0, 1.0):.2f}")  # as typed
                if i % 25 == 0:
                    await c.pump(seconds=0.01)  # keep reading while writing

        t = time.perf_counter()
        await asyncio.gather(*(burst(k, c) for k, c in enumerate(clients)))
        took = time.perf_counter() - t
        assert took < 10, took
        # wait until the server has taken every client's burst (viser applies one
        # connection's updates in order), then each client's last word
        for k, c in enumerate(clients):
            await c.set("Candidate", 1000 + k)
        fenced = await clients[0].pump(lambda _: len(fences) >= n_clients)
        assert fenced, fences
        for k, c in enumerate(clients):
            await c.set("Limit cp", True)
            await c.set("cp max", str(finals[k]))
        told = await asyncio.gather(
            *(
                c.pump(
                    lambda c, k=k: c.value("cp max") == str(finals[k]) and c.value("Limit cp"), 15
                )
                for k, c in enumerate(clients)
            )
        )
        assert all(told), [(c.value("cp max"), c.value("Limit cp")) for c in clients]
        for k, c in enumerate(clients):
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline and c.page.limits.get("cp") != finals[k]:
                await asyncio.sleep(0.05)
        assert insp.wait_idle(120)
        for k, c in enumerate(clients):
            assert_converged(insp, c.page, SCENARIO, {**INITIAL_LIMITS, "cp": finals[k]})
        return clients

    try:
        clients = asyncio.run(session_with_close(session))
    finally:
        threading.excepthook = hook
    for k, c in enumerate(clients):
        assert c.value("cp max") == str(finals[k]) and c.value("Limit cp") is True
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


def test_hundreds_of_updates_from_threads_converge(insp, page):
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
                    lo, hi = METRICS[n].limit_range
                    page.panel.h_value[n].value = round(rng.uniform(lo, hi), 2)
                elif r < 0.8:
                    page.panel.h_enable[n].value = not page.panel.h_enable[n].value
                elif r < 0.9:
                    page.panel.h_step.value = rng.randint(0, 5)
                elif r < 0.95:
                    page.panel.h_occlusion.value = not page.panel.h_occlusion.value
                else:
                    page.panel.h_scenario.value = rng.choice([SCENARIO, "extra"])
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
    page.panel.h_scenario.value = "extra"
    page.panel.set_limits({"ttc": 2.5, "cp": 0.15}, occlusion=True)
    page.panel.h_step.value = 3
    assert_converged(insp, page, "extra", {"ttc": 2.5, "cp": 0.15})
    assert page.step == 3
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
    with (
        serving(
            SCENARIO, scenario_dir, max_time=MAX_TIME, out_dir=tmp_path, max_runs=max_runs
        ) as insp,
        headless(insp) as page,
    ):

        def cycle(n: int) -> None:
            for _ in range(n):
                page.panel.h_scenario.value = rng.choice(scenarios)
                name = rng.choice(["cp", "harm", "risk", "ttc", "dce"])
                lo, hi = METRICS[name].limit_range
                page.panel.set_limits({name: round(rng.uniform(lo, hi), 2)})
                if rng.random() < 0.7:
                    assert insp.wait_idle(60), page.panel.h_status.content
                page.panel.h_step.value = rng.randint(0, 9)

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


def test_run_that_raises_shows_the_error_and_server_stays_usable(insp, page, monkeypatch):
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
        uuid = c.page.panel.h_status._impl.uuid
        monkeypatch.setattr(sim, "simulate", broken)
        c.page.panel.set_limits({"harm": 0.2, "cp": 0.21})
        ok = await c.pump(lambda c: expect in c.markdown(uuid), 20)
        await c.close()
        assert ok, c.markdown(uuid)
        return c

    asyncio.run(watch("planted failure"))  # a client's page sees its run fail
    assert insp.wait_idle(30)
    # another page asking for the same setting is shown the failure (not run again)
    page.panel.set_limits({"harm": 0.2, "cp": 0.21})
    assert insp.wait_idle(30)
    status = page.panel.h_status.content
    assert "Run failed" in status and "planted failure inside the simulation" in status
    key = page.wanted_key()
    assert "planted failure" in insp.failed[key]
    # the server lives on: fix the fault, change a setting, get a run
    monkeypatch.setattr(sim, "simulate", real)
    page.panel.set_limits({"harm": 0.2, "cp": 0.22})
    assert_converged(insp, page, SCENARIO, {"harm": 0.2, "cp": 0.22})
    assert "Run failed" not in page.panel.h_status.content
    # and back to the failed setting: it is retried only when asked, the error is kept
    page.panel.set_limits({"harm": 0.2, "cp": 0.21})
    assert insp.wait_idle(30)
    assert "planted failure" in page.panel.h_status.content


def test_hostile_client_values_are_rejected(insp, page, scenario_dir, tmp_path, monkeypatch):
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
    victim = c.page
    assert insp.wait_idle(30), victim.panel.h_status.content
    assert not any("secret" in p or "passwd" in p for p in loaded), loaded
    assert victim.scenario == SCENARIO and victim.panel.h_scenario.value == SCENARIO
    assert all("secret" not in n for n in insp.catalog.names())
    assert list(victim.panel.h_scenario.options) == insp.catalog.names()
    assert c.value("Scenario") == SCENARIO  # the client was told the value it may have
    cp = victim.limits.get("cp")
    assert cp is None or 0.0 <= cp <= 1.0, victim.limits
    assert not insp.failed, insp.failed
    assert insp.last_error is None, insp.last_error
    # a legitimate choice still works
    page.panel.h_scenario.value = "extra"
    assert insp.wait_idle(60)
    assert page.scenario == "extra" and any(p.endswith("extra.xml") for p in loaded)
    assert valid_count(page) == expected_valid(insp, page)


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
    picking them shows the error (or the note) in the page, picking a good one afterwards
    works."""

    d = tmp_path / "dir"
    d.mkdir()
    good = build("left-turn-cyclist")
    write_world(good, d / "good.xml")
    (d / "truncated.xml").write_text((d / "good.xml").read_text()[:5000])
    goal = dc_replace(good.problem.goal, area=shapely.box(-LANE + 0.5, -BOX - 40, -0.5, -BOX - 30))
    write_world(dc_replace(good, problem=dc_replace(good.problem, goal=goal)), d / "noway.xml")
    with (
        serving("good", d, max_time=MAX_TIME, out_dir=tmp_path) as insp,
        headless(insp) as page,
    ):
        page.panel.h_scenario.value = "truncated"
        assert insp.wait_idle(30)
        assert "**Error:**" in page.panel.h_status.content
        assert "truncated.xml: truncated or malformed XML" in page.panel.h_status.content
        page.panel.h_scenario.value = "noway"
        assert insp.wait_idle(30)
        # an unreachable goal: the run drives straight ahead and the page says why
        assert "**Note:**" in page.panel.h_status.content
        assert "goal cannot be reached" in page.panel.h_status.content
        page.panel.h_scenario.value = "good"
        assert_converged(insp, page, "good", dict(INITIAL_LIMITS))
    err = capfd.readouterr().err
    assert "Traceback" not in err, err
