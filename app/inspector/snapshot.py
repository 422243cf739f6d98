"""What one page shows at one moment, frozen: the page's setting and the runs it reads.

A page takes one `View` per refresh (`take_view`) and draws the scene, the panel and the
plots from it alone, so nothing it draws can change underneath it: the live run's frames
are copied into a tuple under the run cache's lock, once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from occluscope.core.assess import Thresholds, cost_ranks, rejudge

from .runs import LiveView, RunKey, Runs, baseline_key, run_key


@dataclass(frozen=True)
class Setting:
    """A page's wanted setting, copied out of its state under the page's lock."""

    scenario: str
    limits: tuple[tuple[str, float], ...]
    occlusion: bool
    step: int
    memory: bool = False
    pick_mode: str = "rank"
    pick: int = 0
    follow: bool = False
    notice: str | None = None
    show_hidden: bool = True
    playing: bool = False
    saved: str | None = None
    error: str | None = None
    shown_key: RunKey | None = None
    previous_key: RunKey | None = None

    @property
    def limit_map(self) -> dict[str, float]:
        return dict(self.limits)

    @property
    def want(self) -> RunKey:
        lim = self.limit_map if self.occlusion else {}
        return run_key(self.scenario, lim, self.occlusion, self.memory)


@dataclass(frozen=True)
class View:
    """Everything a redraw needs. frame: the frame at the page's step, re-judged against
    the page's limits; source: "live" or "run" (where the frame came from); n_frames: how
    many frames the scenario has so far; picked: the candidate index the Inspect tab
    shows (None without candidates)."""

    setting: Setting
    want: RunKey
    frame: Any = None
    source: str | None = None
    source_cfg: Any = None
    shown: Any = None
    shown_key: RunKey | None = None
    previous: Any = None
    baseline: Any = None
    live: LiveView | None = None
    n_frames: int = 0
    world: Any = None
    reference: Any = None
    error: str | None = None
    scenario_error: str | None = None
    failed: str | None = None
    in_cache: bool = False
    last_run_seconds: float | None = None
    picked: int | None = None
    explanations: tuple = ()  # core.explain.Explanation per limit the picked one fails

    @property
    def scenario(self) -> str:
        return self.setting.scenario

    @property
    def step(self) -> int:
        return self.setting.step

    @property
    def limits(self) -> dict[str, float]:
        return self.setting.limit_map

    @property
    def occlusion(self) -> bool:
        return self.setting.occlusion

    @property
    def live_main(self) -> LiveView | None:
        """The live run when it is the page's wanted run (not a baseline in between)."""
        live = self.live
        if live is not None and live.key == baseline_key(self.scenario) and live.key != self.want:
            return None
        return live


def picked_index(frame: Any, mode: str, pick: int) -> int | None:
    """The candidate index for a pick by cost rank or by index (clamped)."""
    if frame is None or frame.candidates.n == 0:
        return None
    n = frame.candidates.n
    k = int(np.clip(pick, 0, n - 1))
    if mode == "rank":
        return int(cost_ranks(np.asarray(frame.cost, dtype=float))[k])
    return k


def n_frames(runs: Runs, scenario: str, shown_key: RunKey | None) -> int:
    """Frames of the scenario so far: its shown run, or the live run if longer."""
    with runs.lock:
        run = runs.cache.get(shown_key) if shown_key is not None else None
        n = len(run.frames) if run is not None else 0
        live = runs.live
        if live is not None and live.key[0] == scenario:
            n = max(n, len(live.frames))
        return n


def take_view(setting: Setting, runs: Runs) -> View:
    """One immutable view of `setting` over the run cache (read under its lock once)."""
    sc = setting.scenario
    want = setting.want
    with runs.lock:
        shown = runs.cache.get(setting.shown_key) if setting.shown_key is not None else None
        prev = runs.cache.get(setting.previous_key) if setting.previous_key is not None else None
        base = runs.cache.get(baseline_key(sc))
        live = runs.live_view(sc)
        world = runs.worlds.get(sc)
        ref = runs.refs.get(sc)
        scenario_error = runs.scenario_error.get(sc)
        failed = runs.failed.get(want)
        last_error = runs.last_error
        in_cache = want in runs.cache
        took = runs.last_seconds.get(want)
    n = len(shown.frames) if shown is not None else 0
    if live is not None:
        n = max(n, len(live.frames))
    view = View(setting, want, live=live)
    live_main = view.live_main
    frame, source_cfg, source = None, None, None
    if live_main is not None and setting.step < len(live_main.frames):
        frame, source_cfg, source = live_main.frames[setting.step], live_main.config, "live"
    elif shown is not None and shown.frames:
        frame = shown.frames[min(setting.step, len(shown.frames) - 1)]
        source_cfg, source = shown.config, "run"
    elif live_main is not None and live_main.frames:
        frame, source_cfg, source = live_main.frames[-1], live_main.config, "live"
    if frame is not None and setting.occlusion and frame.metrics is not None:
        frame = rejudge(frame, Thresholds.from_mapping(setting.limit_map))
    picked = picked_index(frame, setting.pick_mode, setting.pick)
    return View(
        setting,
        want,
        frame=frame,
        source=source,
        source_cfg=source_cfg,
        shown=shown,
        shown_key=setting.shown_key,
        previous=prev,
        baseline=base,
        live=live,
        n_frames=n,
        world=world,
        reference=ref,
        error=setting.error or last_error,
        scenario_error=scenario_error,
        failed=failed,
        in_cache=in_cache,
        last_run_seconds=took,
        picked=picked,
        explanations=explain_failures(frame, picked, setting, source_cfg),
    )


def explain_failures(frame: Any, picked: int | None, setting: Setting, cfg: Any) -> tuple:
    """Which phantom and which step make each limit the picked candidate fails fail."""
    if frame is None or picked is None or frame.metrics is None or not setting.occlusion:
        return ()
    from occluscope.core.assess import failed_limits
    from occluscope.core.explain import explain

    limits = setting.limit_map
    ego = getattr(cfg, "ego", None)
    out = []
    for name in failed_limits(frame.metrics, picked, limits):
        e = explain(frame, picked, name, limits[name], ego)
        if e is not None:
            out.append(e)
    return tuple(out)
