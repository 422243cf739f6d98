"""The control panel of a page: its viser GUI handles, the callbacks that turn what the
user typed into the page's wanted setting, and `show(view)`, which writes one `View`
into the handles.

Callbacks run on viser's thread pool. They read the controls and change the page's
setting in one critical section (a callback that read the controls before a newer change
must not store its stale reading after the newer one), then ask the page to redraw.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from occluscope.core.assess import NAMES
from occluscope.core.metrics import METRICS

from . import plot, text
from .snapshot import View

if TYPE_CHECKING:
    from .page import Page

# Threshold UI per metric, from what each metric declares: (min, max, step, initial, unit).
METRIC_UI: dict[str, tuple[float, float, float, float, str]] = {
    n: (*METRICS[n].limit_range, METRICS[n].limit_step, METRICS[n].typical_limit, METRICS[n].unit)
    for n in NAMES
}
SPEEDS = {"1x (real time)": 1.0, "2x": 2.0, "4x": 4.0, "8x": 8.0}
TYPING_PAUSE = 0.6  # s without a keystroke before a typed limit applies
LOG_DECADES = 4  # a log-scale limit slider spans 10^-4 .. its top


def scale_range(name: str) -> tuple[float, float]:
    """The slider range of a limit: log10 of the value for log-scale metrics."""
    lo, hi = METRICS[name].limit_range
    if METRICS[name].log_scale:
        top = math.log10(hi)
        return (top - LOG_DECADES, top)
    return (lo, hi)


def scale_step(name: str) -> float:
    return 0.05 if METRICS[name].log_scale else METRICS[name].limit_step


def to_scale(name: str, value: float) -> float:
    lo, hi = scale_range(name)
    x = math.log10(value) if METRICS[name].log_scale and value > 0 else value
    if METRICS[name].log_scale and value <= 0:
        x = lo
    return float(round(min(max(x, lo), hi), 6))


def from_scale(name: str, pos: float) -> float:
    return 10.0**pos if METRICS[name].log_scale else pos


LAYER_LABELS = {
    "road": "Road",
    "visibility": "Visible / occluded area",
    "conflict_zones": "Conflict zones (do not stop here)",
    "spawn_points": "Spawn points",
    "phantoms": "Phantom agents",
    "trajectories": "Candidate trajectories",
    "obstacles": "Obstacles",
    "ego": "Ego",
}


def _chart(gui: Any, series: tuple[dict, ...], title: str, x: str, y: str) -> Any:
    """An empty uPlot chart for `series` (its data comes with the first view)."""
    nan = np.full(2, np.nan)
    return gui.add_uplot(
        (np.array([0.0, 1.0]),) + (nan,) * len(series),
        ({"label": x},) + series,
        title=title,
        scales={"x": {"time": False}, "y": {"auto": True}},
        axes=({"label": x}, {"label": y}),
        legend=plot.CHART_LEGEND,
        cursor=plot.CHART_CURSOR,
        aspect=1.3,
    )


class Panel:
    """The GUI of one page, built on `gui` (a viser GuiApi)."""

    def __init__(self, page: Page, gui: Any, scenarios: list[str], layers: tuple[str, ...]):
        self.page = page
        self._quiet = threading.local()
        self._chart_sig: dict[int, tuple] = {}
        gui.configure_theme(
            control_width="large", dark_mode=False, show_logo=False, show_share_button=False
        )
        gui.main_panel.dock_right()
        self.h_status = gui.add_markdown("**Status:** starting")
        self.h_progress = gui.add_progress_bar(0.0, animated=False)
        self.h_scenario = gui.add_dropdown(
            "Scenario", tuple(scenarios), initial_value=page.scenario
        )
        self.h_scenario.on_update(lambda _: self._on_scenario())
        self.h_upload = gui.add_upload_button(
            "Open a CommonRoad file",
            mime_type=".xml",
            hint="opened for this page only, kept in a private temporary folder",
        )
        self.h_upload.on_upload(lambda e: self._on_upload(e.target.value, e.client))
        self.h_step = gui.add_slider("Timestep", 0, 1, 1, 0)
        self.h_step.on_update(lambda e: self._on_step(e.client))
        self.h_events = gui.add_html(text.event_strip_html((), 1, 0))
        self.h_jump = gui.add_button_group("Events", ("◀ previous", "next ▶"))
        self.h_jump.on_click(lambda e: self.jump(-1 if "previous" in e.target.value else 1))
        self.h_play = gui.add_button("Play")
        self.h_play.on_click(lambda _: self.toggle_play())
        self.h_stepper = gui.add_button_group("Step", ("◀ back", "forward ▶"))
        self.h_stepper.on_click(lambda e: self.step_by(-1 if "back" in e.target.value else 1))
        self.h_speed = gui.add_dropdown("Speed", tuple(SPEEDS), initial_value=next(iter(SPEEDS)))
        self.h_speed.on_update(lambda _: self._on_speed())
        self.h_fit = gui.add_button("Fit to ego", hint="frame the ego and 60 m ahead")
        self.h_fit.on_click(lambda _: page.scene.fit_to_ego(page.view()))
        self.h_keys = gui.add_markdown("keys: space play / pause · ← → step")
        self.h_valid = gui.add_markdown("Valid trajectories: -")

        tabs = gui.add_tab_group()
        with tabs.add_tab("Limits"):
            self.h_occlusion = gui.add_checkbox("Occlusion module", True)
            self.h_occlusion.on_update(lambda _: self._on_thresholds())
            self.h_memory = gui.add_checkbox(
                "Occlusion memory",
                page.memory,
                hint="blind spots seen empty stay empty until a hidden road user could have "
                "reached them (off: the paper's memoryless method)",
            )
            self.h_memory.on_update(lambda _: self._on_thresholds())
            self.h_reset = gui.add_button("Reset to the paper's defaults")
            self.h_reset.on_click(lambda _: self.reset_limits())
            self.h_enable: dict[str, Any] = {}
            self.h_value: dict[str, Any] = {}
            self.h_scale: dict[str, Any] = {}
            self.committed: dict[str, float] = {}  # per limit: the value last applied
            self._typing: dict[str, threading.Timer] = {}
            for name, (_, _, _, init, unit) in METRIC_UI.items():
                m = METRICS[name]
                label = f"{name} {m.limit_kind}" + (f" [{unit}]" if unit else "")
                val = float(page.limits.get(name, init))
                self.committed[name] = val
                self.h_enable[name] = gui.add_checkbox(f"Limit {name}", name in page.limits)
                self.h_value[name] = gui.add_text(
                    label,
                    f"{val:g}",
                    hint=f"{m.summary}. Type a number (1e-3 and 0,005 work); it applies "
                    "once you pause.",
                )
                self.h_scale[name] = gui.add_slider(
                    f"{name} 10^x" if m.log_scale else f"{name} drag",
                    *scale_range(name),
                    scale_step(name),
                    to_scale(name, val),
                    hint="log10 of the limit" if m.log_scale else "drag to set the limit",
                )
                self.h_enable[name].on_update(lambda _: self._on_thresholds())
                self.h_value[name].on_update(lambda e, n=name: self._on_typed(n, e.client))
                self.h_scale[name].on_update(lambda e, n=name: self._on_scale(n, e.client))
        with tabs.add_tab("Step"):
            self.h_facts = gui.add_markdown("")
        with tabs.add_tab("Inspect"):
            self.h_pick_mode = gui.add_dropdown("Pick by", ("rank", "index"), initial_value="rank")
            self.h_pick = gui.add_number("Candidate", 0, min=0, step=1)
            self.h_pick_mode.on_update(lambda _: self._on_pick())
            self.h_pick.on_update(lambda e: self._on_pick(e.client))
            self.h_inspect = gui.add_markdown("")
        with tabs.add_tab("Run"):
            self.h_plot = _chart(
                gui, plot.VELOCITY_SERIES, "velocity over arc length", "s [m]", "v [m/s]"
            )
            self.h_plot_note = gui.add_markdown(
                "solid: current · dashed: previous setting · dotted: baseline (occlusion "
                "module off) · dots: hidden road user detected (green), collision "
                "(magenta), ringed in the colour of their run; black: now"
            )
            self.h_metric = gui.add_dropdown("Metric", NAMES, initial_value="risk")
            self.h_metric.on_update(lambda _: page.refresh())
            self.h_metric_plot = _chart(
                gui, plot.METRIC_SERIES, "chosen trajectory's metric per step", "step", "value"
            )
            self.h_metric_note = gui.add_markdown(
                "red dashes: the limit (when enabled); gaps: no conflict (∞) or not "
                "evaluated; the baseline has no metrics (occlusion module off)"
            )
            self.h_summary = gui.add_markdown("")
            self.h_record = gui.add_dropdown(
                "Recording of", ("current run", "baseline"), initial_value="current run"
            )
            self.h_save = gui.add_button("Save recording")
            self.h_save.on_click(
                lambda e: page.save_recording(
                    "baseline" if self.h_record.value == "baseline" else "current", e.client
                )
            )
            self.h_saved = gui.add_markdown("")
        with tabs.add_tab("Layers"):
            self.h_legend = gui.add_html(text.legend_html())
            self.h_layer: dict[str, Any] = {}
            for name in layers:
                h = gui.add_checkbox(LAYER_LABELS.get(name, name), True)
                h.on_update(lambda _, n=name: self._on_layer(n))
                self.h_layer[name] = h
            self.h_hidden = gui.add_checkbox("Hidden ground truth", True)
            self.h_hidden.on_update(lambda _: self._on_hidden())
            self.h_follow = gui.add_checkbox("Camera follows ego", False)
            self.h_follow.on_update(lambda _: self._on_follow())
            self.h_top = gui.add_checkbox(
                "Keep the view top-down",
                True,
                hint="the mouse's left drag tips viser's camera into 3D; this puts it back",
            )
            self.h_top.on_update(lambda _: self._on_top_down())
        # Keyboard (viser's command hotkeys; ignored while typing into a field).
        self.k_play = gui.add_command("Play / pause", hotkey="space")
        self.k_play.on_trigger(lambda _: self.toggle_play())
        self.k_back = gui.add_command("Step back", hotkey="arrowleft")
        self.k_back.on_trigger(lambda _: self.step_by(-1))
        self.k_fwd = gui.add_command("Step forward", hotkey="arrowright")
        self.k_fwd.on_trigger(lambda _: self.step_by(1))

    # ----------------------------------------------------------------- helpers
    def quiet(self) -> bool:
        return getattr(self._quiet, "on", False)

    def set_quietly(self, handle: Any, value: Any) -> None:
        """Set a control from the server without running its callback."""
        self._quiet.on = True
        try:
            handle.value = value
        finally:
            self._quiet.on = False

    # ----------------------------------------------------------------- callbacks
    def _on_scenario(self) -> None:
        page = self.page
        name = self.h_scenario.value
        with page.lock:
            if name not in page.choices():  # never load anything outside the catalog
                name = page.scenario
            page.choose_scenario(name)
        if self.h_scenario.value != name:
            self.h_scenario.value = name
        page.refresh()

    def _on_upload(self, upload: Any, client=None) -> None:
        from ..common import UserError

        name = getattr(upload, "name", "upload")
        try:
            added = self.page.catalog.add_upload(name, bytes(getattr(upload, "content", b"")))
        except UserError as e:
            with self.page.lock:
                self.page.error = f"could not open {Path(str(name)).name}: {e}"
            self.page.notify(client, str(e), "Could not open the file")
            self.page.refresh()
            return
        with self.page.lock:
            self.page.uploads.append(added)
        self.h_scenario.options = tuple(self.page.choices())
        self.h_scenario.value = added  # its callback loads it

    def _on_step(self, client=None) -> None:
        if self.quiet():
            return
        page = self.page
        step = text.as_number(self.h_step.value)
        if not math.isfinite(step):  # a hostile or broken client: ignore it
            return
        with page.lock:
            n = page.n_frames()
            last = max(n - 1, 0)
            done = not page.streaming()
            page.step = int(np.clip(round(step), 0, 10**9))
            # beyond the frames computed so far is fine while a run is still streaming
            bad = step < 0 or (done and step > last and n > 0)
            page.notice = (
                text.correction("Timestep", step, 0, last, f"showing {min(page.step, last)}")
                if bad
                else None
            )
            note = page.notice
        if note:
            page.notify(client, note)
        page.refresh()

    def step_by(self, d: int) -> None:
        page = self.page
        with page.lock:
            n = page.n_frames()
            page.step = int(np.clip(page.step + d, 0, max(n - 1, 0)))
            page.playing = False
        page.refresh()

    def jump(self, d: int) -> None:
        """To the previous (d < 0) or next event of the current run."""
        page = self.page
        steps = sorted({k for k, _, _ in plot.run_events(page.view())})
        with page.lock:
            here = page.step
            later = [k for k in steps if k > here]
            earlier = [k for k in steps if k < here]
            if d > 0 and later:
                page.step = later[0]
            elif d < 0 and earlier:
                page.step = earlier[-1]
            page.playing = False
        page.refresh()

    def toggle_play(self) -> None:
        page = self.page
        with page.lock:
            page.playing = not page.playing
            if page.playing and page.step >= page.n_frames() - 1:
                page.step = 0
            playing = page.playing
            page.wake()
        self.h_play.label = "Pause" if playing else "Play"
        page.refresh()

    def _on_speed(self) -> None:
        with self.page.lock:
            self.page.speed = SPEEDS.get(self.h_speed.value, 1.0)

    def _on_typed(self, name: str, client=None) -> None:
        """A keystroke in a limit field: applied once the typing pauses (a value set
        from Python at once), never on a half-typed value."""
        if self.quiet():
            return
        if client is None:
            self._on_thresholds(client, typed=name)
            return
        with self.page.lock:
            old = self._typing.pop(name, None)
            if old is not None:
                old.cancel()
            t = threading.Timer(TYPING_PAUSE, self._on_thresholds, (client, name))
            t.daemon = True
            self._typing[name] = t
        t.start()

    def stop_typing(self) -> None:
        with self.page.lock:
            timers = list(self._typing.values())
            self._typing.clear()
        for t in timers:
            t.cancel()

    def _on_scale(self, name: str, client=None) -> None:
        if self.quiet():
            return
        pos = text.as_number(self.h_scale[name].value)
        if not math.isfinite(pos):
            return
        lo, hi = METRIC_UI[name][:2]
        v = float(min(max(from_scale(name, pos), lo), hi))
        self.set_quietly(self.h_value[name], f"{v:.3g}")
        self._on_thresholds(client, typed=name)

    def _on_thresholds(self, client=None, typed: str | None = None) -> None:
        """Apply the limits: the field `typed` is read (clamped to its range, kept when it
        is not a number); every other limit keeps the value it last applied."""
        if self.quiet():
            return
        page = self.page
        fixed, why = {}, []
        with page.lock:
            if page.closing:
                return
            if typed is not None:
                self._typing.pop(typed, None)
                lo, hi, _, _, _ = METRIC_UI[typed]
                raw = self.h_value[typed].value
                v = text.parse_number(raw)
                label = f"{typed} {METRICS[typed].limit_kind}"
                if v is None:
                    keep = self.committed[typed]
                    why.append(f"{label}: {str(raw).strip()!r} is not a number, using {keep:g}")
                else:
                    ok = min(max(v, lo), hi)
                    if ok != v:
                        fixed[typed] = ok
                        why.append(text.correction(label, v, lo, hi, f"using {ok:g}"))
                    self.committed[typed] = ok
            # the controls show the values used before the run for them is asked for
            for name, v in fixed.items():
                self.set_quietly(self.h_value[name], f"{v:g}")
            if typed is not None:
                self.set_quietly(self.h_scale[typed], to_scale(typed, self.committed[typed]))
            limits = {n: self.committed[n] for n in METRIC_UI if self.h_enable[n].value}
            occlusion = bool(self.h_occlusion.value)
            page.choose_limits(limits, occlusion, bool(self.h_memory.value))
            page.notice = "; ".join(why) or None
        self._enable_limits(occlusion)
        if why:
            page.notify(client, "; ".join(why))
        page.refresh()

    def _enable_limits(self, occlusion: bool) -> None:
        """Limit controls and the memory are greyed out while the occlusion module is off."""
        handles = [self.h_memory]
        for name in METRIC_UI:
            handles += [self.h_enable[name], self.h_value[name], self.h_scale[name]]
        for h in handles:
            if h.disabled == occlusion:
                h.disabled = not occlusion

    def set_limits(
        self,
        limits: dict[str, float],
        occlusion: bool | None = None,
        memory: bool | None = None,
    ) -> None:
        """Programmatic threshold change (as if typed into the page)."""
        for name in METRIC_UI:
            if name in limits:
                self.h_value[name].value = f"{float(limits[name]):g}"
            self.h_enable[name].value = name in limits
        if occlusion is not None:
            self.h_occlusion.value = bool(occlusion)
        if memory is not None:
            self.h_memory.value = bool(memory)
        self._on_thresholds()

    def reset_limits(self) -> None:
        """The paper's starting point: risk <= 0.01, the occlusion module on, no memory."""
        from .serving import INITIAL_LIMITS

        for name, (_, _, _, init, _) in METRIC_UI.items():
            v = float(INITIAL_LIMITS.get(name, init))
            self.committed[name] = v
            self.set_quietly(self.h_value[name], f"{v:g}")
            self.set_quietly(self.h_scale[name], to_scale(name, v))
            self.set_quietly(self.h_enable[name], name in INITIAL_LIMITS)
        self.set_quietly(self.h_occlusion, True)
        self.set_quietly(self.h_memory, False)
        self._on_thresholds()

    def _on_layer(self, name: str) -> None:
        page = self.page
        visible = bool(self.h_layer[name].value)
        with page.lock:
            page.layers_visible[name] = visible
        page.scene.set_layer_visible(name, visible)

    def _on_hidden(self) -> None:
        with self.page.lock:
            self.page.show_hidden = bool(self.h_hidden.value)
        self.page.refresh()

    def _on_pick(self, client=None) -> None:
        if self.quiet():
            return
        page = self.page
        with page.lock:
            page.pick_mode = self.h_pick_mode.value
            raw = text.as_number(self.h_pick.value)
            if not math.isfinite(raw):
                raw = math.nan
            frame = page.view().frame
            n = frame.candidates.n if frame is not None else 0
            last = max(n - 1, 0)
            ok = int(np.clip(round(raw), 0, last)) if math.isfinite(raw) else 0
            page.pick = ok
            page.notice = (
                text.correction("Candidate", raw, 0, last, f"showing {ok}") if ok != raw else None
            )
            note = page.notice
        if note:
            page.notify(client, note)
            self.set_quietly(self.h_pick, ok)  # the field shows the candidate actually shown
        page.refresh()

    def pick_candidate(self, idx: int) -> None:
        """Show candidate `idx` (by index) in the Inspect tab."""
        page = self.page
        with page.lock:
            page.pick_mode = "index"
            page.pick = int(idx)
            page.notice = None
        self.set_quietly(self.h_pick_mode, "index")
        self.set_quietly(self.h_pick, int(idx))
        page.refresh()

    def _on_top_down(self) -> None:
        with self.page.lock:
            self.page.top_down = bool(self.h_top.value)

    def _on_follow(self) -> None:
        with self.page.lock:
            self.page.follow = bool(self.h_follow.value)
        self.page.refresh()

    def guard_scenario(self, name: str) -> None:
        """A client message can set the dropdown's value without its callback running
        (viser applies the value, then fails on a bad companion field such as injected
        options): a value outside the catalog is put back to the loaded scenario."""
        if self.h_scenario.value not in self.page.choices():
            self.h_scenario.value = name

    # ----------------------------------------------------------------- show a view
    def show(self, v: View) -> None:
        n = v.n_frames
        # Timestep slider: keep the user's step, grow the range as frames stream in.
        hi = max(n - 1, 1)
        if self.h_step.max != hi:
            self.h_step.max = hi
        shown_step = min(v.step, max(n - 1, 0))
        if int(self.h_step.value) != shown_step:
            self.set_quietly(self.h_step, shown_step)  # not fed back into the user's step
        self.h_play.label = "Pause" if v.setting.playing else "Play"
        hint = text.scenario_hint(v.scenario, self.page.catalog.path_of(v.scenario))
        if self.h_scenario.hint != hint:
            self.h_scenario.hint = hint
        self.h_status.content = text.status_text(v)
        if v.live is not None:
            self.h_progress.value = v.live.progress
            self.h_progress.animated = True
        else:
            self.h_progress.value = 100.0 if v.in_cache else 0.0
            self.h_progress.animated = False
        self.h_valid.content, self.h_facts.content = text.facts(v)
        self.h_inspect.content = text.inspect_text(v)
        self.h_summary.content = text.summary(v)
        self.h_saved.content = (
            f"Saved: `{v.setting.saved}` (and sent to this browser as a download)"
            if v.setting.saved
            else ""
        )
        self._chart(self.h_plot, plot.velocity_chart(v))
        self._chart(self.h_metric_plot, plot.metric_chart(v, self.h_metric.value))
        strip = text.event_strip_html(plot.run_events(v), n, shown_step)
        if self.h_events.content != strip:
            self.h_events.content = strip

    def _chart(self, h: Any, chart: plot.Chart) -> None:
        sig = chart.signature
        if self._chart_sig.get(id(h)) != sig:
            self._chart_sig[id(h)] = sig
            h.scales = chart.scales
            h.data = chart.data
