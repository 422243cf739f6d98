"""Where the runs of a sweep execute: a local process pool, or Ray tasks.

Both engines run the same function, `run_task`, on the same input: the scenario file's
bytes (read once by the driver, so Ray workers need no access to the driver's paths) and
the run's full `SimConfig`. It returns the run's row and, when the run is to be recorded,
the recording's bytes: the driver writes every output (results file, recordings, JSON),
so no engine needs a folder shared with its workers.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

from occluscope import scenarios as bundled
from occluscope.core import report
from occluscope.core.simulation import SimConfig, SimulationError, simulate

from .common import UserError, interrupt_heard, raise_if_interrupted

ENGINES = ("local", "ray")
RAY_MISSING = "--engine ray needs Ray, an optional extra: pip install 'occluscope[ray]'"


@dataclass(frozen=True)
class Task:
    """One run as its worker needs it. scenario: the name as the user gave it (bundled
    name or path); display: the file's path as messages name it; record: "" (never),
    "failed" or "all"."""

    scenario: str
    display: str
    label: str
    config: SimConfig
    sha: str
    record: str = ""


def one_line(e: BaseException | str, limit: int = 300) -> str:
    return " ".join(str(e).split())[:limit]


def run_task(task: Task, data: bytes) -> tuple[dict[str, Any], bytes | None]:
    """One run as a row (and its recording's bytes when it is to be recorded); any
    failure (a bad file, a route that cannot be planned, a bug) becomes a row with its
    one-line error instead of ending the sweep."""
    from occluscope.core import allocator

    allocator.tune()  # a Ray worker is not started by the `occluscope` command
    t0 = time.perf_counter()
    base = {"scenario": task.scenario, "setting": task.label}
    rrd = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        with tempfile.TemporaryDirectory(prefix="occluscope-") as tmp:
            path = Path(tmp) / (Path(task.display).name or "scenario.xml")
            try:
                path.write_bytes(data)
                row, rrd = _simulate(task, path)
            except UserError as e:
                row = {**base, "error": _named(str(e), path, task.display)}
            except Exception as e:  # noqa: BLE001 - one bad file never ends a sweep
                msg = _named(one_line(e), path, task.display)
                row = {**base, "error": f"internal error: {type(e).__name__}: {msg}"}
    texts = (_named(" ".join(str(w.message).split()), path, task.display) for w in caught)
    notes = list(dict.fromkeys(texts))
    if notes:
        row["warnings"] = notes
    row["run_s"] = round(time.perf_counter() - t0, 3)
    return row, rrd


def _named(text: str, tmp: Path, display: str) -> str:
    """Messages name the file as the user knows it, not the worker's private copy."""
    return text.replace(str(tmp), display)


def _simulate(task: Task, path: Path) -> tuple[dict[str, Any], bytes | None]:
    from occluscope.core.commonroad import ScenarioError, load_world

    try:
        world = load_world(path)
    except ScenarioError as e:
        raise UserError(str(e)) from None
    world = replace(world, source=task.display)
    if task.scenario in bundled.BUNDLED:
        world = replace(world, scenario_id=task.scenario)
    try:
        run = simulate(world, task.config, on_frame=raise_if_interrupted)
    except SimulationError as e:
        msg = str(e)
        prefix = f"{world.scenario_id}: "
        raise UserError(f"{task.scenario}: {msg.removeprefix(prefix)}") from None
    row = report.brief(run)
    row["scenario"] = task.scenario
    row["setting"] = task.label
    # a collision with a road user the ego could not see at some step before it
    row["collision_hidden"] = bool(
        run.collision
        and any(run.collision_with in f.hidden for f in run.frames[: run.collision_step])
    )
    failed = (
        run.outcome != "goal_reached"
        or any(f.fallback for f in run.frames)
        or any(not (f.valid & f.feasible & f.collision_free).any() for f in run.frames)
    )
    rrd = None
    if task.record == "all" or (task.record == "failed" and failed):
        from .record import recording_bytes

        rrd = recording_bytes(run)
    return row, rrd


class Engine(Protocol):
    """Runs tasks: `slots` at a time, results in the order they finish."""

    slots: int

    def submit(self, key: int, task: Task, data: bytes) -> None: ...

    def next_done(self) -> tuple[int, dict[str, Any], bytes | None]: ...

    def busy(self) -> int: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


def _worker_init() -> None:
    """Pool workers leave Ctrl-C to the parent (which stops them) and end with it, even
    when it is killed (Linux: the parent-death signal)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class LocalEngine:
    """A process pool on this machine (in process when jobs is 1)."""

    def __init__(self, jobs: int) -> None:
        if jobs > 1:  # the workers are forked: never while the warm-up holds a lock
            from occluscope.core.metrics import _jit

            _jit.wait_for_warm_up()
        self.slots = max(1, jobs)
        self._ex = (
            ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init) if jobs > 1 else None
        )
        self._pending: dict[Any, int] = {}
        self._ready: deque[tuple[int, dict[str, Any], bytes | None]] = deque()

    def submit(self, key: int, task: Task, data: bytes) -> None:
        if self._ex is None:
            self._ready.append((key, *run_task(task, data)))
        else:
            self._pending[self._ex.submit(run_task, task, data)] = key

    def busy(self) -> int:
        return len(self._pending) + len(self._ready)

    def next_done(self) -> tuple[int, dict[str, Any], bytes | None]:
        if self._ready:
            return self._ready.popleft()
        done, _ = wait(self._pending, return_when=FIRST_COMPLETED)
        fut = next(iter(done))
        key = self._pending.pop(fut)
        return (key, *fut.result())

    def stop(self) -> None:
        """Ctrl-C: stop the other runs now instead of waiting for them."""
        if self._ex is None:
            return
        for proc in list((getattr(self._ex, "_processes", None) or {}).values()):
            proc.terminate()
        self._ex.shutdown(wait=True, cancel_futures=True)
        self._ex = None

    def close(self) -> None:
        if self._ex is not None:
            self._ex.shutdown()


def _ray_task(task: Task, data: bytes) -> tuple[dict[str, Any], bytes | None]:
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    return run_task(task, data)


class RayEngine:
    """Ray tasks (one CPU each) on a local Ray instance of `jobs` CPUs (default: this
    machine's), or on the existing cluster at `address`. A scenario file is put in
    Ray's object store once, for all its runs."""

    def __init__(self, jobs: int | None, address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise UserError(RAY_MISSING) from None
        self.ray = ray
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        kw: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "logging_level": logging.WARNING,
        }
        if address:
            _reachable(address)
        try:
            if address:
                ray.init(address=address, **kw)
            else:
                # always a new instance (never one `ray start` left on this machine),
                # talking over the loopback interface only
                ray.init(
                    address="local",
                    num_cpus=jobs or os.cpu_count() or 1,
                    _node_ip_address="127.0.0.1",
                    **kw,
                )
        except Exception as e:  # noqa: BLE001 - Ray raises many kinds here
            where = f"the Ray cluster at {address}" if address else "a local Ray instance"
            raise UserError(f"cannot start or reach {where}: {one_line(e)}") from None
        self.slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote = ray.remote(num_cpus=1)(_ray_task)
        self._pending: dict[Any, tuple[int, str]] = {}
        self._data: dict[str, list] = {}  # sha -> [object ref, runs pending]

    def submit(self, key: int, task: Task, data: bytes) -> None:
        slot = self._data.get(task.sha)
        if slot is None:
            slot = self._data[task.sha] = [self.ray.put(data), 0]
        slot[1] += 1
        self._pending[self._remote.remote(task, slot[0])] = (key, task.sha)

    def busy(self) -> int:
        return len(self._pending)

    def next_done(self) -> tuple[int, dict[str, Any], bytes | None]:
        ready, _ = self.ray.wait(list(self._pending), num_returns=1)
        ref = ready[0]
        key, sha = self._pending.pop(ref)
        slot = self._data[sha]
        slot[1] -= 1
        if slot[1] == 0:
            del self._data[sha]  # the file leaves the object store with its last run
        try:
            row, rrd = self.ray.get(ref)
        except self.ray.exceptions.RayError as e:
            row, rrd = {"error": f"internal error: the Ray task failed: {one_line(e)}"}, None
        return key, row, rrd

    def stop(self) -> None:
        for ref in list(self._pending):
            try:
                self.ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - finished meanwhile
                pass
        self._pending.clear()
        self.close()

    def close(self) -> None:
        if self.ray.is_initialized():
            self.ray.shutdown()


def _reachable(address: str, timeout: float = 5.0) -> None:
    """Fail in one line when nothing listens at a cluster's host:port (Ray itself would
    retry for minutes)."""
    import socket

    if address == "auto":
        return  # Ray finds the cluster started on this machine, or says there is none
    hostport = address.removeprefix("ray://").rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise UserError(f"--ray-address {address!r}: expected HOST:PORT, ray://HOST:PORT or auto")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise UserError(
            f"--ray-address {address}: no Ray cluster answers there ({e.strerror or e})"
        ) from None


def open_engine(name: str, jobs: int | None, address: str | None, n_runs: int) -> Engine:
    if name == "ray":
        return RayEngine(jobs, address)
    if address:
        raise UserError("--ray-address needs --engine ray")
    return LocalEngine(jobs or max(1, min(n_runs, os.cpu_count() or 1)))


def execute(
    engine: Engine,
    work: Iterable[tuple[int, Task]],
    read: Callable[[Task], bytes | dict[str, Any]],
    done: Callable[[int, dict[str, Any], bytes | None], None],
) -> None:
    """Run `work` on `engine`, at most twice its slots in flight (so a sweep of many
    files holds only a few of them in memory), calling `done` as each run finishes.
    `read` gives a task's file bytes, or an error row (a file that cannot be read)."""
    window = 2 * engine.slots
    try:
        for key, task in work:
            data = read(task)
            if isinstance(data, dict):
                done(key, data, None)
                continue
            engine.submit(key, task, data)
            while engine.busy() >= window:
                done(*engine.next_done())
        while engine.busy():
            done(*engine.next_done())
    except BaseException as e:
        if isinstance(e, KeyboardInterrupt):
            interrupt_heard()  # stopping the workers may take longer than the grace
        engine.stop()
        raise
