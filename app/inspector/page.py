"""One viewer's page: its wanted setting (scenario, timestep, limits, layers, playback),
the runs it shows, and its redraws.

A page tells the run cache what it wants and keeps what it shows; it redraws from one
`View` at a time. Redraws are coalesced: whoever finds the page idle draws the latest
setting until nothing is dirty, so a burst of callbacks costs one or two draws.
"""

from __future__ import annotations

import contextlib
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .catalog import Catalog
from .panel import Panel
from .runs import RunKey, Runs, baseline_key, failure_text, key_slug, run_key
from .scene import Scene
from .snapshot import Setting, View, n_frames, take_view

PUSH_EVERY = 0.25  # s between redraws while a run streams in (the user's step: at once)


class Page:
    """The state and the drawing of one page. `gui` and `scene` are viser APIs;
    `cameras()` and `clients()` list what the scene may frame or move, `notify(client,
    title, text)` tells a client something, `atomic()` groups a redraw's messages."""

    def __init__(
        self,
        runs: Runs,
        catalog: Catalog,
        *,
        gui: Any,
        scene: Any,
        layers: tuple[str, ...],
        cameras: Callable[[], Iterable[Any]],
        clients: Callable[[], Iterable[Any]],
        atomic: Callable[[], Any],
        scenario: str,
        limits: dict[str, float],
        out_dir: Path,
    ) -> None:
        self.runs = runs
        self.catalog = catalog
        self.out_dir = out_dir
        self.clients = clients
        self.atomic = atomic
        self.lock = threading.RLock()
        self._wake = threading.Condition(self.lock)
        self._render_lock = threading.Lock()
        self._dirty = False
        self._closing = False
        self._last_push = 0.0
        # The wanted setting (what the user asked for last).
        self.scenario = scenario
        self.limits: dict[str, float] = dict(limits)
        self.occlusion = True
        self.memory = False  # the occlusion memory (off: the paper's memoryless method)
        self.step = 0
        self.layers_visible: dict[str, bool] = {n: True for n in layers}
        self.show_hidden = True
        self.pick_mode = "rank"
        self.pick = 0
        self.playing = False
        self.speed = 1.0
        self.follow = False  # camera follows the ego
        self.top_down = True  # a camera tipped into 3D is put back
        self.notice: str | None = None  # the last input that had to be corrected
        self.saved: str | None = None
        self.error: str | None = None  # this page's own failures (drawing, saving)
        # What the page shows: scenario -> run key on screen, and the one before it.
        self.shown: dict[str, RunKey] = {}
        self.previous: dict[str, RunKey] = {}
        self.uploads: list[str] = []  # files opened in this page

        self.scene = Scene(scene, cameras, clients)
        self.panel = Panel(self, gui, catalog.names(), layers)
        scene.on_click()(self._on_click)
        self._publish()
        runs.listen(self._on_runs)
        self._player = threading.Thread(target=self._play, name="occluscope-play", daemon=True)
        self._player.start()

    # ----------------------------------------------------------------- setting
    def choices(self) -> list[str]:
        """The scenarios this page offers: the catalog's and the files it opened."""
        with self.lock:
            return self.catalog.names() + list(self.uploads)

    def wanted_key(self) -> RunKey:
        with self.lock:
            lim = self.limits if self.occlusion else {}
            return run_key(self.scenario, lim, self.occlusion, self.memory)

    def baseline_key(self) -> RunKey:
        return baseline_key(self.scenario)

    def _publish(self) -> None:
        """Tell the run cache what this page wants and keeps."""
        with self.lock:
            sc = self.scenario
            pins = {d[sc] for d in (self.shown, self.previous) if sc in d}
            self.runs.set_interest(self, self.wanted_key(), pins)

    def choose_scenario(self, name: str) -> None:
        with self.lock:
            if name == self.scenario:
                return
            self.scenario = name
            self.step = 0
            self.playing = False
            self.notice = None  # a correction of the last scenario's inputs
            self.error = None
            self.runs.retry_scenario(name)
            self._publish()

    def choose_limits(
        self, limits: dict[str, float], occlusion: bool, memory: bool | None = None
    ) -> None:
        with self.lock:
            memory = self.memory if memory is None else bool(memory)
            if (limits, occlusion, memory) != (self.limits, self.occlusion, self.memory):
                self.error = None
            self.limits = dict(limits)
            self.occlusion = bool(occlusion)
            self.memory = memory
            self._publish()

    def n_frames(self) -> int:
        with self.lock:
            return n_frames(self.runs, self.scenario, self.shown.get(self.scenario))

    def streaming(self) -> bool:
        """A run of this page's scenario is being produced."""
        with self.runs.lock:
            live = self.runs.live
            return live is not None and live.key[0] == self.scenario

    def _adopt(self) -> None:
        """Show the wanted run once it is computed (remembering the one before); forget
        shown runs the cache evicted. Under the page's lock."""
        want = self.wanted_key()
        sc = want[0]
        with self.runs.lock:
            cached = set(self.runs.cache)
        changed = False
        for d in (self.shown, self.previous):
            for s in [s for s, k in d.items() if k not in cached]:
                del d[s]
                changed = True
        if want in cached and self.shown.get(sc) != want:
            old = self.shown.get(sc)
            if old is not None:
                self.previous[sc] = old
            self.shown[sc] = want
            changed = True
        elif sc not in self.shown and baseline_key(sc) in cached:
            self.shown[sc] = baseline_key(sc)  # the wanted run failed or is not there yet
            changed = True
        if changed:
            self._publish()

    def setting(self) -> Setting:
        with self.lock:
            self._adopt()
            sc = self.scenario
            return Setting(
                scenario=sc,
                limits=tuple(sorted(self.limits.items())),
                occlusion=self.occlusion,
                step=self.step,
                memory=self.memory,
                pick_mode=self.pick_mode,
                pick=self.pick,
                follow=self.follow,
                notice=self.notice,
                show_hidden=self.show_hidden,
                playing=self.playing,
                saved=self.saved,
                error=self.error,
                shown_key=self.shown.get(sc),
                previous_key=self.previous.get(sc),
            )

    def view(self) -> View:
        """One frozen view of what this page shows now."""
        return take_view(self.setting(), self.runs)

    def notify(self, client: Any, body: str, title: str = "Input corrected") -> None:
        """Tell the client that sent a value (every client of the page if unknown); the
        status line says it too."""
        targets = [client] if client is not None else list(self.clients())
        for c in targets:
            with contextlib.suppress(Exception):  # a gone client must not break the page
                c.add_notification(title, body, auto_close_seconds=8.0, color="yellow")

    @property
    def closing(self) -> bool:
        return self._closing

    def wake(self) -> None:
        with self.lock:
            self._wake.notify_all()

    def on_camera(self, camera: Any) -> None:
        """The page's camera moved (viser calls this on every camera message)."""
        with self.lock:
            if self._closing or not self.top_down:
                return
        self.scene.keep_top_down(camera)

    def _on_click(self, event: Any) -> None:
        """A click in the scene picks the candidate under it for the Inspect tab."""
        o, d = np.asarray(event.ray_origin, float), np.asarray(event.ray_direction, float)
        if abs(d[2]) < 1e-9:
            return
        t = -o[2] / d[2]
        if t <= 0:
            return
        x, y = o[:2] + t * d[:2]
        # a few pixels' worth of tolerance at the camera's height
        radius = max(0.5, 0.02 * abs(o[2]))
        v = self.view()
        idx = self.scene.pick_at(v, float(x), float(y), radius)
        if idx is None:
            return
        self.panel.pick_candidate(idx)
        self.notify(event.client, f"candidate #{idx}: see the Inspect tab", "Candidate picked")

    # ----------------------------------------------------------------- runs
    def _on_runs(self, key: RunKey | None, n: int) -> None:
        """The run cache streamed a frame (n >= 1) or finished a run (n == -1)."""
        with self.lock:
            if self._closing:
                return
            want = self.wanted_key()
            at_user = key == want and n - 1 == self.step
        now = time.perf_counter()
        if n < 0 or at_user or now - self._last_push > PUSH_EVERY:
            self._last_push = now
            self.refresh()

    # ----------------------------------------------------------------- playback
    def _play(self) -> None:
        while True:
            with self.lock:
                while not self._closing and not self.playing:
                    self._wake.wait(timeout=1.0)
                if self._closing:
                    return
                run = self.runs.get(self.shown.get(self.scenario))
                dt = run.cycle if run is not None else 0.1
                delay = dt / max(self.speed, 1e-3)
            time.sleep(delay)
            with self.lock:
                if not self.playing:
                    continue
                if self.step >= self.n_frames() - 1:
                    self.playing = False
                else:
                    self.step += 1
            self.refresh()

    # ----------------------------------------------------------------- drawing
    def refresh(self, wait: bool = False) -> None:
        """Redraw the latest setting; coalesces: concurrent callers return at once and the
        drawing thread picks their change up (wait=True: block until it is drawn)."""
        while True:
            with self.lock:
                self._dirty = True
            if not self._render_lock.acquire(blocking=wait):
                return
            try:
                while True:
                    with self.lock:
                        if not self._dirty or self._closing:
                            break
                        self._dirty = False
                    v = self.view()
                    self.panel.guard_scenario(v.scenario)
                    try:
                        self.render(v)
                    except Exception as e:  # noqa: BLE001
                        traceback.print_exc()
                        with self.lock:
                            self.error = f"drawing failed: {failure_text(e)}"
            finally:
                self._render_lock.release()
            with self.lock:
                if not self._dirty or self._closing:
                    return

    def render(self, v: View) -> None:
        self.runs.count_render()
        with self.atomic():
            self.scene.draw(v)
            self.panel.show(v)

    # ----------------------------------------------------------------- recording
    def save_recording(self, which: str = "current", client: Any = None) -> Path | None:
        """Write the shown run ("current") or the scenario's baseline as a .rrd into the
        output folder and send it to `client` (this page's browser) as a download."""
        with self.lock:
            key = self.shown.get(self.scenario) if which == "current" else self.baseline_key()
        run = self.runs.get(key)
        if run is None:
            with self.lock:
                self.saved = None
                self.error = f"no finished {which} run to save yet"
            self.refresh()
            return None
        stem = Path(key[0]).stem
        path = self.out_dir / f"{stem}__{key_slug(key)}__{time.strftime('%Y%m%d-%H%M%S')}.rrd"
        try:
            from ..common import check_writable
            from ..record import write_recording

            check_writable(path, "recording")
            write_recording(run, path)
            data = path.read_bytes()
        except Exception as e:  # noqa: BLE001 - shown in the page
            with self.lock:
                self.error = f"saving the recording failed: {failure_text(e)}"
            self.refresh()
            return None
        for c in [client] if client is not None else list(self.clients()):
            with contextlib.suppress(Exception):  # a gone client must not break the page
                c.send_file_download(path.name, data, save_immediately=True)
        with self.lock:
            self.saved = str(path.resolve())
            self.error = None
        self.refresh()
        return path

    # ----------------------------------------------------------------- life cycle
    def wait_idle(self, timeout: float = 60.0) -> bool:
        """Block until every wanted run and baseline is done (or failed), then draw."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.runs.idle():
                break
            time.sleep(0.05)
        else:
            return False
        self.refresh(wait=True)
        return True

    def close(self) -> None:
        with self.lock:
            if self._closing:
                return
            self._closing = True
            self.playing = False
            self._wake.notify_all()
        self.panel.stop_typing()
        self.runs.unlisten(self._on_runs)
        self.runs.drop_interest(self)
        if self._player is not threading.current_thread():
            self._player.join(timeout=2)
