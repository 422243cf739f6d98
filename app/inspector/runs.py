"""The inspector's runs: a small cache of finished runs, the one run being produced, and
the worker thread that produces what the pages want. No viser in here.

Every page says what it wants (a run key) and which runs it must keep (`interest`). The
worker computes the most recently wanted run that is missing, then the baselines of the
wanted scenarios; a run nobody wants any more stops at its next step (latest wins) and a
partial run is never kept. Frames stream into `live` as they come; listeners hear of each
frame and of each finished run, outside the lock. Finished runs are kept in an LRU of
`max_runs`, wanted and pinned runs first.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from occluscope.core.assess import MAXIMA

from ..common import UserError

RunKey = tuple[str, tuple[tuple[str, float], ...], bool, bool]
Listener = Callable[["RunKey | None", int], None]
MAX_WORLDS = 4
MAX_FAILED = 16


def run_key(
    scenario: str, limits: dict[str, float], occlusion: bool, memory: bool = False
) -> RunKey:
    """The cache key of a run: scenario, the enabled limits (sorted), occlusion on/off, the
    occlusion memory on/off (only with the occlusion module)."""
    lim = tuple(sorted((k, float(v)) for k, v in limits.items()))
    return (scenario, lim, bool(occlusion), bool(memory and occlusion))


def baseline_key(scenario: str) -> RunKey:
    """The scenario's baseline: the occlusion module off, no limits."""
    return run_key(scenario, {}, False)


def key_label(key: RunKey) -> str:
    _, lim, occ, mem = key
    if not occ:
        return "occlusion module off"
    text = ", ".join(f"{k} {'≤' if k in MAXIMA else '≥'} {v:g}" for k, v in lim) or "no limits"
    return text + (" · memory" if mem else "")


def key_slug(key: RunKey) -> str:
    """The run's setting as a file-name part."""
    lim = "_".join(f"{k}{v:g}" for k, v in key[1]) or ("baseline" if not key[2] else "nolimits")
    return lim + ("_memory" if key[3] else "")


def failure_text(e: BaseException) -> str:
    """One line for the page: the message of an error we expect (a bad scenario, a route
    that cannot be planned), or that the simulation hit an internal error, with its first
    line; never the exception's class or a traceback (those go to the server log)."""
    from occluscope.core.assess import ThresholdError
    from occluscope.core.simulation import SimulationError

    first = (str(e).strip().splitlines() or [""])[0].strip()
    if isinstance(e, SimulationError | ThresholdError | UserError):
        return first or "the simulation cannot continue"
    return "the simulation stopped at an internal error" + (f" ({first})" if first else "")


@dataclass
class Live:
    """A run being produced by the worker; `frames` grows under the cache's lock."""

    key: RunKey
    config: Any
    world: Any
    reference: Any = None
    frames: list = field(default_factory=list)
    t_limit: float = 1.0
    started: float = field(default_factory=time.perf_counter)


@dataclass(frozen=True)
class LiveView:
    """An immutable copy of a live run at one moment (the frames so far)."""

    key: RunKey
    config: Any
    world: Any
    frames: tuple
    t_limit: float
    started: float

    @property
    def progress(self) -> float:
        """Percent of the run's time limit simulated so far."""
        if not self.frames:
            return 0.0
        done = self.frames[-1].time + self.config.planner.dt - self.world.problem.time
        return float(min(max(100 * done / self.t_limit, 0.0), 100.0))


@dataclass(frozen=True)
class Interest:
    """What one page wants computed now and which runs it must keep."""

    want: RunKey
    pins: frozenset = frozenset()
    since: int = 0  # order of the last change: the latest wanted run goes first


class Runs:
    """The run cache and its worker thread. `load(name)` returns a World (UserError on a
    bad file); `max_time` caps every run's simulated time."""

    def __init__(
        self,
        load: Callable[[str], Any],
        *,
        max_runs: int = 6,
        max_time: float | None = None,
        start: bool = True,
    ) -> None:
        self.load = load
        self.max_runs = max(3, int(max_runs))
        self.max_time = max_time
        self.lock = threading.RLock()
        self._wake = threading.Condition(self.lock)
        self._closing = False
        self._order = 0
        self._interest: dict[Any, Interest] = {}
        self._listeners: list[Listener] = []
        self.cache: OrderedDict[RunKey, Any] = OrderedDict()
        self.worlds: OrderedDict[str, Any] = OrderedDict()
        self.refs: dict[str, Any] = {}
        self.failed: OrderedDict[RunKey, str] = OrderedDict()
        self.scenario_error: dict[str, str] = {}
        self.live: Live | None = None
        self.last_error: str | None = None
        self.last_seconds: dict[RunKey, float] = {}
        self.stats = {
            "runs_started": 0,
            "runs_done": 0,
            "runs_stopped": 0,
            "frames_streamed": 0,
            "renders": 0,
        }
        self._worker = threading.Thread(target=self._work, name="occluscope-runs", daemon=True)
        if start:
            self._worker.start()

    # ------------------------------------------------------------------ mapping view
    def __contains__(self, key: object) -> bool:
        with self.lock:
            return key in self.cache

    def __getitem__(self, key: RunKey) -> Any:
        with self.lock:
            return self.cache[key]

    def __len__(self) -> int:
        with self.lock:
            return len(self.cache)

    def get(self, key: RunKey | None) -> Any:
        with self.lock:
            return self.cache.get(key) if key is not None else None

    # ------------------------------------------------------------------ pages
    def listen(self, fn: Listener) -> None:
        """Call fn(key, n_frames) after each streamed frame (key of the live run) and after
        each finished, stopped or failed run (n_frames -1); never under the lock."""
        with self.lock:
            self._listeners.append(fn)

    def unlisten(self, fn: Listener) -> None:
        with self.lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    def set_interest(self, owner: Any, want: RunKey, pins: set[RunKey] | frozenset = frozenset()):
        """What `owner` (a page) wants now; a changed want wakes the worker."""
        with self.lock:
            old = self._interest.get(owner)
            if old is None or old.want != want:
                self._order += 1
                since = self._order
            else:
                since = old.since
            self._interest[owner] = Interest(want, frozenset(pins), since)
            self._wake.notify_all()

    def drop_interest(self, owner: Any) -> None:
        with self.lock:
            self._interest.pop(owner, None)
            self._wake.notify_all()

    def retry_scenario(self, name: str) -> None:
        """Forget a scenario's load error (it is tried again when wanted)."""
        with self.lock:
            self.scenario_error.pop(name, None)
            self._wake.notify_all()

    def count_render(self) -> None:
        """Pages count their redraws here, under the same lock as the other counters."""
        with self.lock:
            self.stats["renders"] += 1

    def live_view(self, scenario: str) -> LiveView | None:
        """The live run of `scenario`, frozen at this moment (None if none)."""
        with self.lock:
            live = self.live
            if live is None or live.key[0] != scenario:
                return None
            return LiveView(
                live.key, live.config, live.world, tuple(live.frames), live.t_limit, live.started
            )

    # ------------------------------------------------------------------ state
    def _wanted(self) -> list[RunKey]:
        """Wanted runs, the most recently changed first, then their baselines."""
        order = sorted(self._interest.values(), key=lambda i: -i.since)
        keys = [i.want for i in order]
        keys += [baseline_key(k[0]) for k in keys]
        return list(dict.fromkeys(keys))

    def _pinned(self) -> set[RunKey]:
        pins: set[RunKey] = set()
        for i in self._interest.values():
            pins |= {i.want, baseline_key(i.want[0])} | set(i.pins)
        return pins

    def _store(self, key: RunKey, run: Any) -> None:
        self.cache[key] = run
        self.cache.move_to_end(key)
        pins = self._pinned()
        for k in list(self.cache):
            if len(self.cache) <= self.max_runs:
                break
            if k not in pins:
                del self.cache[k]
                self.last_seconds.pop(k, None)

    def _next_job(self) -> RunKey | None:
        for key in self._wanted():
            if key in self.cache or key in self.failed or key[0] in self.scenario_error:
                continue
            return key
        return None

    def idle(self) -> bool:
        """Nothing running and nothing wanted left to compute."""
        with self.lock:
            return self.live is None and self._next_job() is None

    def world(self, name: str) -> Any:
        with self.lock:
            w = self.worlds.get(name)
            if w is not None:
                self.worlds.move_to_end(name)
                return w
        w = self.load(name)
        with self.lock:
            self.worlds[name] = w
            keep = {i.want[0] for i in self._interest.values()}
            for old in list(self.worlds):
                if len(self.worlds) <= MAX_WORLDS:
                    break
                if old not in keep:
                    del self.worlds[old]
                    self.refs.pop(old, None)
        return w

    def sim_config(self, key: RunKey) -> Any:
        from occluscope.core.assess import Thresholds
        from occluscope.core.simulation import SimConfig

        _, lim, occ, mem = key
        return SimConfig(
            thresholds=Thresholds.from_mapping(dict(lim)),
            occlusion=occ,
            max_time=self.max_time,
            memory=mem,
        )

    # ------------------------------------------------------------------ worker
    def _tell(self, key: RunKey | None, n: int) -> None:
        with self.lock:
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(key, n)
            except Exception:  # noqa: BLE001 - a broken page must not stop the worker
                traceback.print_exc()

    def _work(self) -> None:
        while True:
            with self.lock:
                while not self._closing and self._next_job() is None:
                    self._wake.wait(timeout=1.0)
                if self._closing:
                    return
                key = self._next_job()
            try:
                self._produce(key)
            except Exception as e:  # noqa: BLE001 - shown in the page; the server lives on
                msg = failure_text(e)
                with self.lock:
                    self.failed[key] = msg
                    while len(self.failed) > MAX_FAILED:
                        self.failed.popitem(last=False)
                    self.last_error = f"run {key[0]} ({key_label(key)}) failed: {msg}"
                    if self.live is not None and self.live.key == key:
                        self.live = None
                from occluscope.core.assess import ThresholdError
                from occluscope.core.simulation import SimulationError

                if isinstance(e, SimulationError | ThresholdError | UserError):
                    print(f"occluscope: {self.last_error}", file=sys.stderr, flush=True)
                else:  # a bug: the server log gets the traceback, the page the message
                    traceback.print_exc()
            self._tell(key, -1)

    def _produce(self, key: RunKey) -> None:
        from occluscope.core.simulation import prepare, simulate, time_limit

        scenario = key[0]
        try:
            world = self.world(scenario)
        except UserError as e:
            with self.lock:
                self.scenario_error[scenario] = str(e)
                self.last_error = str(e)
            return
        cfg = self.sim_config(key)
        if scenario not in self.refs:
            _, ref = prepare(world, cfg)
            with self.lock:
                self.refs[scenario] = ref
        live = Live(key, cfg, world, self.refs[scenario], t_limit=max(time_limit(world, cfg), 1e-6))
        is_baseline = key == baseline_key(scenario)
        with self.lock:
            self.live = live
            self.last_error = None
            self.stats["runs_started"] += 1
        stopped = [False]

        def on_frame(fr) -> None:
            with self.lock:
                live.frames.append(fr)
                self.stats["frames_streamed"] += 1
                n = len(live.frames)
            self._tell(key, n)

        def stale() -> bool:
            with self.lock:
                if self._closing:
                    return True
                wanted = {i.want for i in self._interest.values()}
                if is_baseline:  # yield to a newly wanted run
                    out = any(w not in self.cache and w not in self.failed for w in wanted) or (
                        scenario not in {w[0] for w in wanted}
                    )
                else:
                    out = key not in wanted
                stopped[0] = stopped[0] or out
                return out

        run = simulate(world, cfg, on_frame=on_frame, should_stop=stale)
        with self.lock:
            if self.live is live:
                self.live = None
            if stopped[0]:  # superseded: a partial run is never kept
                self.stats["runs_stopped"] += 1
                return
            self._store(key, run)
            self.stats["runs_done"] += 1
            self.last_seconds[key] = time.perf_counter() - live.started

    # ------------------------------------------------------------------ life cycle
    def close(self) -> None:
        with self.lock:
            self._closing = True
            self._wake.notify_all()
        if self._worker.is_alive():
            self._worker.join(timeout=10)

    @property
    def worker(self) -> threading.Thread:
        return self._worker
