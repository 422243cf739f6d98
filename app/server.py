"""`occluscope serve`: the browser inspector (viser).

The user watches the closed loop, sees what the car could and could not see and why each
trajectory was accepted or rejected, and tunes the thresholds live.

Threads and state. All mutable state lives on the `Inspector` behind one lock. viser runs
GUI callbacks on a thread pool; they only change the wanted setting (scenario,
thresholds, occlusion, timestep) and ask for a redraw. One worker thread produces runs:
it always computes what is *wanted now* (so rapid changes coalesce, latest wins, and a
run that became stale stops at its next step), streaming frames into the view as they
come. Redraws are coalesced as well: whoever finds the scene idle draws the latest state
until nothing is dirty. Runs are kept in a small LRU, so memory stays bounded.
"""

from __future__ import annotations

import contextlib
import io
import math
import socket
import sys
import threading
import time
import traceback
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from occluscope import scenarios as bundled
from occluscope.core.assess import MAXIMA, NAMES, cost_ranks, failed_limits, rejudge, usable
from occluscope.core.metrics import METRICS

from .common import UserError

# Threshold UI per metric, from what each metric declares: (slider min, max, step, initial
# value, unit).
METRIC_UI: dict[str, tuple[float, float, float, float, str]] = {
    n: (*METRICS[n].limit_range, METRICS[n].limit_step, METRICS[n].typical_limit, METRICS[n].unit)
    for n in NAMES
}
INITIAL_LIMITS = {"risk": 0.01}  # the paper's R_max for scenario 1
SPEEDS = {"1x (real time)": 1.0, "2x": 2.0, "4x": 4.0, "8x": 8.0}
LAYER_LABELS = {
    "road": "Road",
    "visibility": "Visible / occluded area",
    "spawn_points": "Spawn points",
    "phantoms": "Phantom agents",
    "trajectories": "Candidate trajectories",
    "obstacles": "Obstacles",
    "ego": "Ego",
}
HIDDEN_NODE = "obstacles/hidden"
SELECTED_COLOR = (1.0, 0.831, 0.0)  # FFD400, the candidate picked in the Inspect tab

# A camera hint for a page that closed a moment ago is simply dropped; viser warns about it
# on the console, which tells the user nothing.
warnings.filterwarnings(
    "ignore", message=r"Queued a \w+ on a closed connection", category=UserWarning
)


def _marker(label: str, color: str) -> dict:
    return {
        "label": label,
        "stroke": color,
        "width": 0,
        "points": {"show": True, "size": 9, "fill": color, "stroke": color},
    }


PLOT_SERIES: tuple[dict, ...] = (
    {"label": "current", "stroke": "#0065BD", "width": 2, "points": {"show": False}},
    {
        "label": "previous",
        "stroke": "#E37222",
        "width": 2,
        "dash": [6, 4],
        "points": {"show": False},
    },
    {
        "label": "baseline",
        "stroke": "#7F7F7F",
        "width": 2,
        "dash": [2, 3],
        "points": {"show": False},
    },
    _marker("hidden user detected", "#2E9E3E"),
    _marker("collision", "#C0392B"),
    _marker("now", "#000000"),
)
SELECTED_NODE = "trajectories/selected"

RunKey = tuple[str, tuple[tuple[str, float], ...], bool]


def run_key(scenario: str, limits: dict[str, float], occlusion: bool) -> RunKey:
    return (scenario, tuple(sorted((k, float(v)) for k, v in limits.items())), bool(occlusion))


def key_label(key: RunKey) -> str:
    _, lim, occ = key
    if not occ:
        return "occlusion module off"
    return ", ".join(f"{k} {'≤' if k in MAXIMA else '≥'} {v:g}" for k, v in lim) or "no limits"


# ---------------------------------------------------------------------------------------
# Port and host checks (viser silently moves to the next free port and hangs on a bad host)


def check_bind(host: str, port: int) -> None:
    """Raise a one-line UserError if (host, port) cannot be bound."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as e:
        raise UserError(f"host {host!r}: cannot resolve ({e})") from None
    fam, _, _, _, addr = infos[0]
    s = socket.socket(fam, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(addr)
    except OSError as e:
        if port and e.errno in (98, 48, 10048):  # EADDRINUSE on Linux, macOS, Windows
            raise UserError(
                f"port {port} on {host} is already in use "
                "(another server?); choose another with --port"
            ) from None
        raise UserError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None
    finally:
        s.close()


def open_server(host: str, port: int):
    """A ViserServer on exactly (host, port), or a one-line UserError."""
    import viser

    check_bind(host, port)
    quiet = io.StringIO()
    with contextlib.redirect_stdout(quiet):
        server = viser.ViserServer(host=host, port=port, label="occluscope", verbose=False)
    got = server.get_port()
    if port and got != port:
        server.stop()
        raise UserError(
            f"port {port} on {host} is already in use (viser would have moved "
            f"to {got}); choose another with --port"
        )
    return server


# ---------------------------------------------------------------------------------------
# Scenarios the page may load: the bundled set, the XML files of --scenario-dir and the
# one named on the command line. A client can only pick from this list.


class Catalog:
    def __init__(self, scenario_dir: Path | None = None, extra: Path | None = None) -> None:
        self.entries: dict[str, Path | None] = {n: None for n in bundled.names()}
        if scenario_dir is not None:
            for p in sorted(Path(scenario_dir).glob("*.xml")):
                name = p.stem if p.stem not in self.entries else p.name
                self.entries[name] = p
        self.extra_name: str | None = None
        if extra is not None:
            extra = Path(extra)
            name = next(
                (
                    n
                    for n, p in self.entries.items()
                    if p is not None and p.resolve() == extra.resolve()
                ),
                None,
            )
            if name is None:
                name = extra.name if extra.stem in self.entries else extra.stem
                self.entries[name] = extra
            self.extra_name = name

    def names(self) -> list[str]:
        return list(self.entries)

    def __contains__(self, name: object) -> bool:
        return name in self.entries

    def load(self, name: str):
        """The World of a catalogued name (UserError on bad files)."""
        if name not in self.entries:
            raise UserError(f"unknown scenario {name!r}")
        path = self.entries[name]
        if path is None:
            if bundled.path_of(name).is_file():
                from .common import load_scenario

                return load_scenario(name)
            from occluscope.scenarios.generate import build

            return build(name)
        from occluscope.core.commonroad import ScenarioError, load_world

        try:
            return load_world(path)
        except ScenarioError as e:
            raise UserError(str(e)) from e


# ---------------------------------------------------------------------------------------
# Helpers on frames (no drawing)


def legend_html() -> str:
    """Colour key of the scene (the paper's palette), as small HTML swatches."""
    from occluscope.core.spawn import SpawnKind
    from occluscope.layers import drawables as d
    from occluscope.layers.spawn_points import KIND_COLORS

    def hx(c) -> str:
        return "#" + "".join(f"{round(255 * v):02x}" for v in c)

    items = [
        (d.VISIBLE, "visible area"),
        (d.OCCLUDED_OBSTACLE, "occluded by obstacles"),
        (d.OCCLUDED_BOUNDARY, "occluded by road boundaries"),
        (d.EGO, "ego and its reference path"),
        (d.OBSTACLE, "detected obstacle"),
        (d.HIDDEN, "hidden ground truth (not detected)"),
        (d.PHANTOM, "phantom, its predictions and uncertainty"),
        (KIND_COLORS[SpawnKind.STATIC], "spawn point behind a static obstacle"),
        (KIND_COLORS[SpawnKind.TURN], "spawn point behind a turn"),
        (d.CHOSEN, "chosen trajectory"),
        (SELECTED_COLOR, "candidate picked in Inspect"),
        (d.VALID, "valid candidate"),
        (d.INVALID_OCCLUSION, "rejected by an occlusion limit"),
        (d.COLLIDING, "collides with a detected obstacle"),
        (d.INFEASIBLE, "infeasible candidate"),
        (d.GOAL, "goal"),
    ]
    rows = "".join(
        f'<div style="display:flex;align-items:center;gap:6px;font-size:12px;line-height:18px">'
        f'<span style="display:inline-block;width:14px;height:10px;background:{hx(c)};'
        f'border:1px solid #555"></span>{text}</div>'
        for c, text in items
    )
    return f'<div style="padding:2px 0 6px 0"><b style="font-size:12px">Colours</b>{rows}</div>'


def blind_spots(spawn, limit: int = 6) -> str:
    """The spawn points in words (agent, kind of blind spot, what casts it)."""
    from occluscope.layers.spawn_points import spawn_label

    if spawn.n == 0:
        return "none"
    texts = [spawn_label(spawn.kind[i], spawn.agent[i], spawn.cause[i]) for i in range(spawn.n)]
    more = f"; and {len(texts) - limit} more" if len(texts) > limit else ""
    return "; ".join(texts[:limit]) + more


def as_number(raw: Any) -> float:
    """A control's value as a float; NaN when it is not a number."""
    try:
        return float(raw)
    except (TypeError, ValueError):
        return math.nan


def correction(label: str, value: float, lo: float, hi: float, then: str) -> str:
    """One line on a typed value that had to be corrected (NaN: not a number)."""
    what = "not a number" if math.isnan(value) else f"{value:g} is outside {lo:g}..{hi:g}"
    return f"{label}: {what}, {then}"


def fmt(v: float | None, digits: int = 3) -> str:
    if v is None:
        return "-"
    v = float(v)
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    return f"{v:.{digits}g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


def route_bounds(
    world, reference, margin: float = 10.0, ahead: float = 60.0
) -> tuple[float, float, float, float]:
    """Bounds (xmin, ymin, xmax, ymax) of the start of the ego's route: the reference path
    from the ego's start towards the goal, at most `ahead` m of it (a long street would
    otherwise be framed as a thin strip), plus a margin."""
    p = world.problem
    start = np.array([p.x, p.y])
    pts = [start[None, :]]
    goal = None
    goal_box = None
    g = p.goal
    if g.area is not None and not g.area.is_empty:
        c = g.area.centroid
        goal = np.array([c.x, c.y])
        b = g.area.bounds
        goal_box = np.array([b[:2], b[2:]])
    elif g.lanelets and g.lanelets[0] in world.road.lanelets:
        c = world.road.lanelets[g.lanelets[0]].polygon.centroid
        goal = np.array([c.x, c.y])
    if reference is not None:
        xy = np.asarray(reference.xy)
        i0 = int(np.argmin(np.linalg.norm(xy - start, axis=1)))
        if goal is not None:
            i1 = int(np.argmin(np.linalg.norm(xy - goal, axis=1)))
        else:
            i1 = int(np.searchsorted(np.asarray(reference.s), reference.s[i0] + 50.0))
        s_ref = np.asarray(reference.s)
        if abs(s_ref[min(i1, len(xy) - 1)] - s_ref[i0]) > ahead:  # goal out of the window
            goal_box = None
            i1 = int(np.searchsorted(s_ref, s_ref[i0] + (ahead if i1 >= i0 else -ahead)))
        lo, hi = sorted((i0, min(i1, len(xy) - 1)))
        pts.append(xy[lo : hi + 1])
    elif goal is not None:
        pts.append(goal[None, :])
    if goal_box is not None:
        pts.append(goal_box)
    pts = np.vstack(pts)
    mn, mx = pts.min(0) - margin, pts.max(0) + margin
    return (float(mn[0]), float(mn[1]), float(mx[0]), float(mx[1]))


# ---------------------------------------------------------------------------------------
# The inspector


@dataclass
class Live:
    """A run being produced by the worker."""

    key: RunKey
    config: Any
    world: Any
    reference: Any = None
    frames: list = field(default_factory=list)
    t_limit: float = 1.0
    started: float = field(default_factory=time.perf_counter)


class Inspector:
    """The viser app. `Inspector(...)` starts serving at once; `close()` stops it.

    scenario: a catalogued name or an XML path (added to the catalog); scenario_dir: its
    XML files are offered too; out_dir: where "save recording" writes; max_runs: runs kept.
    """

    def __init__(
        self,
        scenario: str = "left-turn-cyclist",
        scenario_dir: Path | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        out_dir: Path | None = None,
        max_runs: int = 6,
        max_time: float | None = None,
        limits: dict[str, float] | None = None,
    ) -> None:
        from .common import scenario_folder, scenario_path

        sd = scenario_folder(scenario_dir)
        extra = None
        catalog = Catalog(sd)
        if scenario not in catalog:
            extra = scenario_path(scenario, sd)
        self.catalog = Catalog(sd, extra)
        name = self.catalog.extra_name if extra is not None else scenario
        self.out_dir = Path(out_dir) if out_dir else Path.cwd()
        self.max_runs = max(3, int(max_runs))
        self.max_time = max_time

        self._lock = threading.RLock()
        self._wake = threading.Condition(self._lock)
        self._render_lock = threading.Lock()
        self._dirty = False
        self._closing = False
        self._quiet = threading.local()
        # Wanted setting (what the user asked for last).
        self.scenario = name
        self.limits: dict[str, float] = dict(INITIAL_LIMITS if limits is None else limits)
        self.occlusion = True
        self.step = 0
        self.layers_visible: dict[str, bool] = {}
        self.show_hidden = True
        self.pick_mode = "rank"
        self.pick = 0
        self.playing = False
        self.speed = 1.0
        self.follow = False  # camera follows the ego
        self.notice: str | None = None  # the last input that had to be corrected
        # Produced state.
        self.runs: OrderedDict[RunKey, Any] = OrderedDict()
        self.worlds: OrderedDict[str, Any] = OrderedDict()
        self.refs: dict[str, Any] = {}
        self.failed: OrderedDict[RunKey, str] = OrderedDict()
        self.scenario_error: dict[str, str] = {}
        self.live: Live | None = None
        self.shown: dict[str, RunKey] = {}  # scenario -> key of the run on screen
        self.previous: dict[str, RunKey] = {}  # scenario -> key of the run before it
        self.last_error: str | None = None
        self.saved: str | None = None
        self.stats = {
            "runs_started": 0,
            "runs_done": 0,
            "runs_stopped": 0,
            "renders": 0,
            "frames_streamed": 0,
        }
        self.last_run_seconds: float | None = None
        # Scene bookkeeping (render thread only).
        self._static_for: tuple[str, bool] | None = None
        self._camera: tuple | None = None
        self._plot_sig: tuple | None = None

        self.server = open_server(host, port)
        self.host = host
        self.port = self.server.get_port()
        from occluscope.layers import LAYERS
        from occluscope.layers.viser_sink import ViserSink

        self.layer_names = tuple(LAYERS)
        self.layers_visible = {n: True for n in self.layer_names}
        self.sink = ViserSink(self.server.scene)
        self._build_gui()
        self.server.on_client_connect(self._on_connect)
        self._worker = threading.Thread(target=self._work, name="occluscope-runs", daemon=True)
        self._player = threading.Thread(target=self._play, name="occluscope-play", daemon=True)
        self._worker.start()
        self._player.start()
        self.refresh()

    @property
    def url(self) -> str:
        host = "localhost" if self.host in ("0.0.0.0", "::") else self.host
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    # ----------------------------------------------------------------- GUI

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(
            control_width="large", dark_mode=False, show_logo=False, show_share_button=False
        )
        gui.main_panel.dock_right()
        self.h_status = gui.add_markdown("**Status:** starting")
        self.h_progress = gui.add_progress_bar(0.0, animated=False)
        self.h_scenario = gui.add_dropdown(
            "Scenario", tuple(self.catalog.names()), initial_value=self.scenario
        )
        self.h_scenario.on_update(lambda _: self._on_scenario())
        self.h_step = gui.add_slider("Timestep", 0, 1, 1, 0)
        self.h_step.on_update(lambda e: self._on_step(e.client))
        self.h_play = gui.add_button("Play")
        self.h_play.on_click(lambda _: self.toggle_play())
        self.h_stepper = gui.add_button_group("Step", ("◀ back", "forward ▶"))
        self.h_stepper.on_click(lambda e: self.step_by(-1 if "back" in e.target.value else 1))
        self.h_speed = gui.add_dropdown("Speed", tuple(SPEEDS), initial_value=next(iter(SPEEDS)))
        self.h_speed.on_update(lambda _: self._on_speed())
        self.h_valid = gui.add_markdown("Valid trajectories: -")

        tabs = gui.add_tab_group()
        with tabs.add_tab("Limits"):
            self.h_occlusion = gui.add_checkbox("Occlusion module", True)
            self.h_occlusion.on_update(lambda _: self._on_thresholds())
            self.h_enable: dict[str, Any] = {}
            self.h_value: dict[str, Any] = {}
            for name, (lo, hi, st, init, unit) in METRIC_UI.items():
                kind = "max" if name in MAXIMA else "min"
                label = f"{name} {kind}" + (f" [{unit}]" if unit else "")
                val = float(self.limits.get(name, init))
                self.h_enable[name] = gui.add_checkbox(f"Limit {name}", name in self.limits)
                self.h_value[name] = gui.add_slider(label, lo, hi, st, val)
                self.h_enable[name].on_update(lambda _: self._on_thresholds())
                self.h_value[name].on_update(lambda e: self._on_thresholds(e.client))
        with tabs.add_tab("Step"):
            self.h_facts = gui.add_markdown("")
        with tabs.add_tab("Inspect"):
            self.h_pick_mode = gui.add_dropdown("Pick by", ("rank", "index"), initial_value="rank")
            self.h_pick = gui.add_number("Candidate", 0, min=0, step=1)
            self.h_pick_mode.on_update(lambda _: self._on_pick())
            self.h_pick.on_update(lambda e: self._on_pick(e.client))
            self.h_inspect = gui.add_markdown("")
        with tabs.add_tab("Run"):
            x = np.array([0.0, 1.0])
            nan = np.full(2, np.nan)
            self.h_plot = gui.add_uplot(
                (x,) + (nan,) * len(PLOT_SERIES),
                ({"label": "s [m]"},) + PLOT_SERIES,
                title="velocity over arc length",
                scales={"x": {"time": False}, "y": {"auto": True}},
                axes=({"label": "s [m]"}, {"label": "v [m/s]"}),
                aspect=1.3,
            )
            self.h_plot_note = gui.add_markdown(
                "solid: current · dashed: previous setting · dotted: baseline (no occlusion "
                "limits) · dots: hidden road user detected (green), collision (red), now"
            )
            self.h_summary = gui.add_markdown("")
            self.h_save = gui.add_button("Save recording")
            self.h_save.on_click(lambda _: self.save_recording())
            self.h_saved = gui.add_markdown("")
        with tabs.add_tab("Layers"):
            self.h_legend = gui.add_html(legend_html())
            self.h_layer: dict[str, Any] = {}
            for name in self.layer_names:
                h = gui.add_checkbox(LAYER_LABELS.get(name, name), True)
                h.on_update(lambda _, n=name: self._on_layer(n))
                self.h_layer[name] = h
            self.h_hidden = gui.add_checkbox("Hidden ground truth", True)
            self.h_hidden.on_update(lambda _: self._on_hidden())
            self.h_follow = gui.add_checkbox("Camera follows ego", False)
            self.h_follow.on_update(lambda _: self._on_follow())

    # ----------------------------------------------------------------- callbacks

    def _on_scenario(self) -> None:
        name = self.h_scenario.value
        with self._lock:
            if name not in self.catalog:  # never load anything outside the catalog
                name = self.scenario
            changed = name != self.scenario
            self.scenario = name
            if changed:
                self.step = 0
                self.playing = False
                self.notice = None  # a correction of the last scenario's inputs
                self.scenario_error.pop(name, None)
                self._adopt_cached()
            self._wake.notify_all()
        if self.h_scenario.value != name:
            self.h_scenario.value = name
        self.refresh()

    def _on_step(self, client=None) -> None:
        if getattr(self._quiet, "on", False):
            return
        step = as_number(self.h_step.value)
        if not math.isfinite(step):  # a hostile or broken client: ignore it
            return
        with self._lock:
            last = max(self._n_frames() - 1, 0)
            done = self.live is None or self.live.key[0] != self.scenario
            self.step = int(np.clip(round(step), 0, 10**9))
            # beyond the frames computed so far is fine while a run is still streaming
            bad = step < 0 or (done and step > last and self._n_frames() > 0)
            self.notice = (
                correction("Timestep", step, 0, last, f"showing {min(self.step, last)}")
                if bad
                else None
            )
            note = self.notice
        if note:
            self._notify(client, note)
        self.refresh()

    def step_by(self, d: int) -> None:
        with self._lock:
            n = self._n_frames()
            self.step = int(np.clip(self.step + d, 0, max(n - 1, 0)))
            self.playing = False
        self.refresh()

    def toggle_play(self) -> None:
        with self._lock:
            self.playing = not self.playing
            if self.playing and self.step >= self._n_frames() - 1:
                self.step = 0
            playing = self.playing
            self._wake.notify_all()
        self.h_play.label = "Pause" if playing else "Play"
        self.refresh()

    def _on_speed(self) -> None:
        with self._lock:
            self.speed = SPEEDS.get(self.h_speed.value, 1.0)

    def _on_thresholds(self, client=None) -> None:
        if getattr(self._quiet, "on", False):
            return
        limits, fixed, why = {}, {}, []
        # Read the controls and store the limits in one critical section: callbacks run
        # on viser's thread pool, and one that read the controls before a newer change
        # must not store its stale reading after the newer callback (latest wins).
        with self._lock:
            for name, (lo, hi, _, init, _) in METRIC_UI.items():
                v = as_number(self.h_value[name].value)
                # A client can send any number (the slider's range is only enforced in
                # the page): clamp to the range, keep the last good value for NaN.
                ok = (
                    min(max(v, lo), hi) if not math.isnan(v) else float(self.limits.get(name, init))
                )
                if ok != v:
                    fixed[name] = ok
                    label = f"{name} {'max' if name in MAXIMA else 'min'}"
                    why.append(correction(label, v, lo, hi, f"using {ok:g}"))
                if self.h_enable[name].value:
                    limits[name] = ok
            self.limits = limits
            self.occlusion = bool(self.h_occlusion.value)
            self.notice = "; ".join(why) or None
            self._adopt_cached()
            self._wake.notify_all()
        for name, v in fixed.items():  # show every client the value actually used
            self._set_quietly(self.h_value[name], v)
        if why:
            self._notify(client, "; ".join(why))
        self.refresh()

    def _set_quietly(self, handle: Any, value: Any) -> None:
        """Set a control from the server without running its callback."""
        self._quiet.on = True
        try:
            handle.value = value
        finally:
            self._quiet.on = False

    def _notify(self, client, text: str) -> None:
        """Tell the client that sent a value (all clients if unknown) how it was corrected;
        the status line shows it too."""
        targets = [client] if client is not None else list(self.server.get_clients().values())
        for c in targets:
            try:
                c.add_notification("Input corrected", text, auto_close_seconds=8.0, color="yellow")
            except Exception:  # noqa: BLE001 - a gone client must not break the server
                pass

    def set_limits(self, limits: dict[str, float], occlusion: bool | None = None) -> None:
        """Programmatic threshold change (as if typed into the page)."""
        for name in METRIC_UI:
            if name in limits:
                self.h_value[name].value = float(limits[name])
            self.h_enable[name].value = name in limits
        if occlusion is not None:
            self.h_occlusion.value = bool(occlusion)
        self._on_thresholds()

    def _on_layer(self, name: str) -> None:
        with self._lock:
            self.layers_visible[name] = bool(self.h_layer[name].value)
        self.sink.set_layer_visible(name, self.layers_visible[name])

    def _on_hidden(self) -> None:
        with self._lock:
            self.show_hidden = bool(self.h_hidden.value)
        self.refresh()

    def _on_pick(self, client=None) -> None:
        if getattr(self._quiet, "on", False):
            return
        with self._lock:
            self.pick_mode = self.h_pick_mode.value
            raw = as_number(self.h_pick.value)
            if not math.isfinite(raw):
                raw = math.nan
            frame = self._snapshot()["frame"]
            n = frame.candidates.n if frame is not None else 0
            last = max(n - 1, 0)
            ok = int(np.clip(round(raw), 0, last)) if math.isfinite(raw) else 0
            self.pick = ok
            self.notice = (
                correction("Candidate", raw, 0, last, f"showing {ok}") if ok != raw else None
            )
            note = self.notice
        if note:
            self._notify(client, note)
            self._set_quietly(self.h_pick, ok)  # the field shows the candidate actually shown
        self.refresh()

    def _on_follow(self) -> None:
        with self._lock:
            self.follow = bool(self.h_follow.value)
        self.refresh()

    def _on_connect(self, client) -> None:
        bounds = self._camera
        if bounds is not None:
            from occluscope.layers.viser_sink import frame_camera

            try:
                frame_camera(client, bounds)
            except Exception:  # noqa: BLE001 - a camera hint must never break a client
                pass

    # ----------------------------------------------------------------- state

    def wanted_key(self) -> RunKey:
        with self._lock:
            return run_key(self.scenario, self.limits if self.occlusion else {}, self.occlusion)

    def baseline_key(self, scenario: str | None = None) -> RunKey:
        return run_key(scenario or self.scenario, {}, False)

    def _pinned(self) -> set[RunKey]:
        sc = self.scenario
        pins = {self.wanted_key(), self.baseline_key()}
        for d in (self.shown, self.previous):
            if sc in d:
                pins.add(d[sc])
        return pins

    def _store(self, key: RunKey, run) -> None:
        self.runs[key] = run
        self.runs.move_to_end(key)
        pins = self._pinned()
        for k in list(self.runs):
            if len(self.runs) <= self.max_runs:
                break
            if k not in pins:
                del self.runs[k]
        for d in (self.shown, self.previous):  # forget keys whose runs were evicted
            for sc in [sc for sc, k in d.items() if k not in self.runs]:
                del d[sc]

    def _n_frames(self) -> int:
        run = self.runs.get(self.shown.get(self.scenario))
        n = len(run.frames) if run is not None else 0
        live = self.live
        if live is not None and live.key[0] == self.scenario:
            n = max(n, len(live.frames))
        return n

    def _world(self, name: str):
        with self._lock:
            w = self.worlds.get(name)
            if w is not None:
                self.worlds.move_to_end(name)
                return w
        w = self.catalog.load(name)
        with self._lock:
            self.worlds[name] = w
            while len(self.worlds) > 4:
                old = next(iter(self.worlds))
                if old == self.scenario:
                    self.worlds.move_to_end(old)
                    continue
                del self.worlds[old]
                self.refs.pop(old, None)
        return w

    def sim_config(self, key: RunKey):
        from occluscope.core.assess import Thresholds
        from occluscope.core.simulation import SimConfig

        _, lim, occ = key
        return SimConfig(
            thresholds=Thresholds.from_mapping(dict(lim)), occlusion=occ, max_time=self.max_time
        )

    # ----------------------------------------------------------------- worker

    def _next_job(self) -> RunKey | None:
        """What to compute now: the wanted run, then the scenario's baseline."""
        want = self.wanted_key()
        for key in (want, self.baseline_key()):
            if key not in self.runs and key not in self.failed:
                return key
        return None

    def _work(self) -> None:
        while True:
            with self._lock:
                while not self._closing and (
                    self._next_job() is None or self.scenario in self.scenario_error
                ):
                    self._wake.wait(timeout=1.0)
                if self._closing:
                    return
                key = self._next_job()
            try:
                self._produce(key)
            except Exception as e:  # noqa: BLE001 - shown in the page; the server lives on
                msg = f"{type(e).__name__}: {e}"
                with self._lock:
                    self.failed[key] = msg
                    while len(self.failed) > 16:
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
            self.refresh()

    def _produce(self, key: RunKey) -> None:
        from occluscope.core.simulation import prepare, simulate, time_limit

        scenario = key[0]
        try:
            world = self._world(scenario)
        except UserError as e:
            with self._lock:
                self.scenario_error[scenario] = str(e)
                self.last_error = str(e)
            return
        cfg = self.sim_config(key)
        if scenario not in self.refs:
            _, ref = prepare(world, cfg)
            with self._lock:
                self.refs[scenario] = ref
        live = Live(key, cfg, world, self.refs[scenario], t_limit=max(time_limit(world, cfg), 1e-6))
        is_baseline = key == self.baseline_key(scenario)
        with self._lock:
            self.live = live
            self.last_error = None
            self.stats["runs_started"] += 1
        last_push = [0.0]
        stopped = [False]

        def on_frame(fr) -> None:
            with self._lock:
                live.frames.append(fr)
                self.stats["frames_streamed"] += 1
                mine = self.scenario == scenario and not is_baseline
                at_user = mine and len(live.frames) - 1 == self.step
            now = time.perf_counter()
            if at_user or now - last_push[0] > 0.25:
                last_push[0] = now
                self.refresh()

        def stale() -> bool:
            with self._lock:
                if self._closing:
                    return True
                want = self.wanted_key()
                if is_baseline:  # yield to a newly wanted run
                    out = want not in self.runs and want not in self.failed and want != key
                else:
                    out = want != key
                stopped[0] = stopped[0] or out
                return out

        run = simulate(world, cfg, on_frame=on_frame, should_stop=stale)
        with self._lock:
            if self.live is live:
                self.live = None
            if stopped[0]:  # superseded: a partial run is never kept
                self.stats["runs_stopped"] += 1
                return
            self._store(key, run)
            self.stats["runs_done"] += 1
            if self.wanted_key() == key:
                self.last_run_seconds = time.perf_counter() - live.started
                self._adopt_cached()
            elif scenario not in self.shown:
                self.shown[scenario] = key

    def _adopt_cached(self) -> None:
        """Show the wanted run if it is already computed (remembering the one before)."""
        want = self.wanted_key()
        if want not in self.runs:
            return
        self.runs.move_to_end(want)
        sc = want[0]
        old = self.shown.get(sc)
        if old is not None and old != want:
            self.previous[sc] = old
        self.shown[sc] = want

    # ----------------------------------------------------------------- playback

    def _play(self) -> None:
        while True:
            with self._lock:
                while not self._closing and not self.playing:
                    self._wake.wait(timeout=1.0)
                if self._closing:
                    return
                run = self.runs.get(self.shown.get(self.scenario))
                dt = run.cycle if run is not None else 0.1
                delay = dt / max(self.speed, 1e-3)
            time.sleep(delay)
            with self._lock:
                if not self.playing:
                    continue
                n = self._n_frames()
                if self.step >= n - 1:
                    self.playing = False
                else:
                    self.step += 1
            self.refresh()

    # ----------------------------------------------------------------- drawing

    def refresh(self, wait: bool = False) -> None:
        """Redraw the latest state; coalesces: concurrent callers return at once and the
        drawing thread picks their change up (wait=True: block until it is drawn)."""
        while True:
            with self._lock:
                self._dirty = True
            if not self._render_lock.acquire(blocking=wait):
                return
            try:
                while True:
                    with self._lock:
                        if not self._dirty or self._closing:
                            break
                        self._dirty = False
                        snap = self._snapshot()
                    self._guard_scenario(snap["scenario"])
                    try:
                        self._render(snap)
                    except Exception as e:  # noqa: BLE001
                        traceback.print_exc()
                        with self._lock:
                            self.last_error = f"drawing failed: {type(e).__name__}: {e}"
            finally:
                self._render_lock.release()
            with self._lock:
                if not self._dirty or self._closing:
                    return

    def _guard_scenario(self, name: str) -> None:
        """A client message can set the dropdown's value without its callback running
        (viser applies the value, then fails on a bad companion field such as injected
        options): a value outside the catalog is put back to the loaded scenario."""
        if self.h_scenario.value not in self.catalog:
            self.h_scenario.value = name

    def _snapshot(self) -> dict:
        """Everything a redraw needs, read under the lock."""
        sc = self.scenario
        want = self.wanted_key()
        shown = self.runs.get(self.shown.get(sc))
        live = self.live if self.live is not None and self.live.key[0] == sc else None
        if live is not None and live.key == self.baseline_key(sc) and want != live.key:
            live_main = None
        else:
            live_main = live
        frame, source_cfg, source = None, None, None
        if live_main is not None and self.step < len(live_main.frames):
            frame, source_cfg, source = live_main.frames[self.step], live_main.config, "live"
        elif shown is not None and shown.frames:
            frame = shown.frames[min(self.step, len(shown.frames) - 1)]
            source_cfg, source = shown.config, "run"
        elif live_main is not None and live_main.frames:
            frame = live_main.frames[-1]
            source_cfg, source = live_main.config, "live"
        prev = self.runs.get(self.previous.get(sc))
        base = self.runs.get(self.baseline_key(sc))
        world = self.worlds.get(sc)
        return {
            "scenario": sc,
            "want": want,
            "limits": dict(self.limits),
            "occlusion": self.occlusion,
            "step": self.step,
            "frame": frame,
            "source": source,
            "source_cfg": source_cfg,
            "shown": shown,
            "shown_key": self.shown.get(sc),
            "previous": prev,
            "baseline": base,
            "live": live,
            "n_frames": self._n_frames(),
            "world": world,
            "reference": self.refs.get(sc),
            "error": self.last_error,
            "scenario_error": self.scenario_error.get(sc),
            "failed": self.failed.get(want),
            "pick_mode": self.pick_mode,
            "pick": self.pick,
            "follow": self.follow,
            "notice": self.notice,
            "show_hidden": self.show_hidden,
            "layers": dict(self.layers_visible),
            "playing": self.playing,
            "in_cache": want in self.runs,
            "saved": self.saved,
            "last_run_seconds": self.last_run_seconds,
        }

    def _render(self, s: dict) -> None:
        from occluscope.layers import frame_drawables, static_drawables

        self.stats["renders"] += 1
        server = self.server
        frame = s["frame"]
        world = s["world"]
        thresholds = None
        if frame is not None and s["occlusion"] and frame.metrics is not None:
            from occluscope.core.assess import Thresholds

            thresholds = Thresholds.from_mapping(s["limits"])
            frame = rejudge(frame, thresholds)
        with server.atomic():
            # The road, once per scenario (again when the reference path arrives).
            if world is not None:
                sig = (s["scenario"], s["reference"] is not None)
                if self._static_for != sig:
                    self.sink.draw(static_drawables(world, s["reference"]), group="static")
                    self._static_for = sig
                    self._camera = route_bounds(world, s["reference"])
                    self._apply_camera()
            if frame is not None and s["follow"]:
                self._follow(frame.ego.x, frame.ego.y)
            if frame is not None:
                # One batched scene call per drawable, one draw per layer and frame.
                for layer, ds in frame_drawables(frame, s["source_cfg"]).items():
                    if not s["show_hidden"]:
                        ds = [d for d in ds if d.name != HIDDEN_NODE]
                    self.sink.draw(ds, group=layer)
                self._draw_selected(frame, s)
            self._update_gui(frame, s)

    def _draw_selected(self, frame, s) -> None:
        from occluscope.layers.drawables import Lines

        idx = self._picked_index(frame, s)
        if idx is None:
            strips: tuple = ()
        else:
            strips = (np.column_stack([frame.candidates.x[idx], frame.candidates.y[idx]]),)
        self.sink.draw(
            [Lines(SELECTED_NODE, strips, SELECTED_COLOR, width=5.0, z=0.9)], group="selected"
        )

    def _picked_index(self, frame, s) -> int | None:
        n = frame.candidates.n
        if n == 0:
            return None
        k = int(np.clip(s["pick"], 0, n - 1))
        if s["pick_mode"] == "rank":
            return int(cost_ranks(np.asarray(frame.cost, dtype=float))[k])
        return k

    def _follow(self, x: float, y: float) -> None:
        """Centre every client's camera on (x, y), keeping its height (zoom) and angle."""
        for client in self.server.get_clients().values():
            try:
                cam = client.camera
                # viser moves look_at with the position: one shift pans the whole view
                shift = np.array([x - cam.look_at[0], y - cam.look_at[1], 0.0])
                with client.atomic():
                    cam.position = np.asarray(cam.position) + shift
            except Exception:  # noqa: BLE001 - a camera hint must never break a client
                pass

    def _apply_camera(self) -> None:
        from occluscope.layers.viser_sink import frame_camera

        frame_camera(self.server, self._camera)
        for client in self.server.get_clients().values():
            self._on_connect(client)

    # ----------------------------------------------------------------- GUI text

    def _update_gui(self, frame, s: dict) -> None:
        n = s["n_frames"]
        # Timestep slider: keep the user's step, grow the range as frames stream in.
        hi = max(n - 1, 1)
        if self.h_step.max != hi:
            self.h_step.max = hi
        shown_step = min(s["step"], max(n - 1, 0))
        if int(self.h_step.value) != shown_step:
            self._set_quietly(self.h_step, shown_step)  # not fed back into the user's step
        self.h_play.label = "Pause" if s["playing"] else "Play"
        self.h_status.content = self._status_text(s)
        live = s["live"]
        if live is not None:
            done = (
                live.frames[-1].time + live.config.planner.dt - live.world.problem.time
                if live.frames
                else 0.0
            )
            self.h_progress.value = float(np.clip(100 * done / live.t_limit, 0, 100))
            self.h_progress.animated = True
        else:
            self.h_progress.value = 100.0 if s["in_cache"] else 0.0
            self.h_progress.animated = False
        self.h_valid.content, self.h_facts.content = self._facts(frame, s)
        self.h_inspect.content = self._inspector_text(frame, s)
        self.h_summary.content = self._summary(s)
        self.h_saved.content = f"Saved: `{s['saved']}`" if s["saved"] else ""
        self._update_plot(frame, s)

    def _status_text(self, s: dict) -> str:
        want = s["want"]
        live = s["live"]
        if s["scenario_error"]:
            return f"**Error:** {s['scenario_error']}"
        lines = []
        if s["failed"]:
            lines.append(f"**Run failed:** {s['failed']}  \nchange a setting to try again")
        elif live is not None and live.key == want:
            lines.append(
                f"**Running** {want[0]} ({key_label(want)}): step "
                f"{len(live.frames)}, {time.perf_counter() - live.started:.1f} s"
            )
        elif live is not None:
            lines.append(f"**Running baseline** of {want[0]}: step {len(live.frames)}")
        elif s["in_cache"]:
            took = s["last_run_seconds"]
            lines.append(
                f"**Ready:** {want[0]} ({key_label(want)})"
                + (f", last run took {took:.1f} s" if took else "")
            )
        else:
            lines.append("**Waiting** for the run to start")
        if s["source"] == "run" and s["shown_key"] is not None and s["shown_key"] != want:
            lines.append(
                f"showing the previous setting ({key_label(s['shown_key'])}) "
                "until the new run reaches this step"
            )
        if s["error"] and not s["failed"]:
            lines.append(f"**Error:** {s['error']}")
        if s["notice"]:
            lines.append(f"**Input corrected:** {s['notice']}")
        return "  \n".join(lines)

    def _facts(self, frame, s: dict) -> tuple[str, str]:
        if frame is None:
            return "Valid trajectories: -", "no frame yet"
        ok = usable(frame)
        n = frame.candidates.n
        valid_line = f"Valid trajectories: **{int(ok.sum())}** of {n}"
        det = ", ".join(map(str, frame.detected)) or "none"
        fallback = (
            ("yes (emergency stop)" if frame.emergency else "yes") if frame.fallback else "no"
        )
        phantoms = len(set(frame.predictions.agent.tolist()))
        hid = ", ".join(map(str, frame.hidden)) or "none"
        rows = [
            f"step **{frame.step}** · t = {frame.time:.1f} s · v = {frame.ego.v:.2f} m/s · "
            f"s = {frame.ego_s:.1f} m",
            "",
            "| | |",
            "|---|---|",
            f"| candidates | {n} |",
            f"| feasible | {int(np.count_nonzero(frame.feasible))} |",
            f"| collision-free | {int(np.count_nonzero(frame.feasible & frame.collision_free))} |",
            f"| valid (all checks) | {int(ok.sum())} |",
            f"| fallback | {fallback} |",
            f"| detected | {det} |",
            f"| hidden (ground truth) | {hid} |",
            f"| spawn points / phantoms | {frame.spawn.n} / {phantoms} |",
            f"| blind spots | {blind_spots(frame.spawn)} |",
            f"| chosen | #{frame.chosen}, cost {fmt(frame.cost[frame.chosen])} |",
        ]
        cm = frame.chosen_metrics()
        if cm:
            rows.append(
                "| chosen metrics | " + ", ".join(f"{k} {fmt(v)}" for k, v in cm.items()) + " |"
            )
        if frame.timings:
            rows.append(
                "| timings [ms] | "
                + ", ".join(f"{k} {v:.1f}" for k, v in frame.timings.items())
                + " |"
            )
        if frame.events:
            rows.append("| events | " + "; ".join(e.text for e in frame.events) + " |")
        return valid_line, "\n".join(rows)

    def _inspector_text(self, frame, s: dict) -> str:
        if frame is None or frame.candidates.n == 0:
            return "no candidates"
        idx = self._picked_index(frame, s)
        order = cost_ranks(np.asarray(frame.cost, dtype=float))
        rank = int(np.flatnonzero(order == idx)[0])
        reason = frame.infeasible_reason[idx] if idx < len(frame.infeasible_reason) else ""
        feas = bool(frame.feasible[idx])
        feas_s = "yes" if feas else f"no ({reason or '?'})"
        valid = bool(frame.valid[idx])
        limits = s["limits"] if s["occlusion"] else {}
        failed = failed_limits(frame.metrics, idx, limits)
        n = frame.candidates.n
        lines = [
            f"candidate **#{idx}**, cost rank {rank} of 0..{n - 1} (0 = cheapest)"
            + (" · **chosen**" if idx == frame.chosen else f" · the planner chose #{frame.chosen}"),
            "",
            f"cost {fmt(frame.cost[idx])} · feasible: {feas_s}"
            f" · collision-free: {'yes' if frame.collision_free[idx] else 'no'}"
            f" · occlusion-safe: {'yes' if valid else 'no'}"
            f" · end speed {frame.candidates.v[idx, -1]:.2f} m/s",
        ]
        if frame.metrics is None:
            lines += ["", "occlusion module off: no metrics"]
        elif not bool(np.asarray(frame.metrics.defined)[idx].any()):
            why = "infeasible" if not feas else "it collides with a detected obstacle"
            lines += [
                "",
                f"metrics not evaluated: the candidate left the evaluation funnel earlier ({why})",
            ]
        else:
            lines += ["", "| metric | value | limit | |", "|---|---|---|---|"]
            for j, name in enumerate(frame.metrics.names):
                v = float(frame.metrics.values[idx, j])
                lim = limits.get(name)
                op = "≤" if name in MAXIMA else "≥"
                lim_s = f"{op} {lim:g}" if lim is not None else "off"
                mark = "**failed**" if name in failed else ""
                lines.append(f"| {name} | {fmt(v)} | {lim_s} | {mark} |")
            lines.append("")
            lines.append("failed limits: " + (", ".join(failed) if failed else "none"))
        return "\n".join(lines)

    def _summary(self, s: dict) -> str:
        rows = ["| run | outcome | min v [m/s] | time to goal [s] |", "|---|---|---|---|"]
        for label, run in (
            ("current", s["shown"]),
            ("previous", s["previous"]),
            ("baseline", s["baseline"]),
        ):
            if run is None:
                continue
            ttg = run.time_to_goal
            lim = key_label(
                run_key(s["scenario"], run.config.thresholds.enabled(), run.config.occlusion)
            )
            out = run.outcome.replace("_", " ")
            if run.collision:
                out += f" (step {run.collision_step}, obstacle {run.collision_with})"
            rows.append(
                f"| {label}: {lim} | {out} | {run.min_velocity:.2f} | "
                f"{fmt(ttg, 3) if ttg is not None else '-'} |"
            )
        return "\n".join(rows) if len(rows) > 2 else "no finished run yet"

    # ----------------------------------------------------------------- plot

    def _update_plot(self, frame, s: dict) -> None:
        from occluscope.layers.plots import event_markers, velocity_profile

        series_runs = []
        live = s["live"]
        cur = s["shown"]
        if live is not None and live.key == s["want"] and live.frames:
            cur_sv = (
                np.array([f.ego_s for f in live.frames]),
                np.array([f.ego.v for f in live.frames]),
            )
            cur_ev = [(e, f) for f in live.frames for e in f.events]
        elif cur is not None:
            vp = velocity_profile(cur)
            cur_sv = (vp.s, vp.v)
            cur_ev = None
        else:
            cur_sv, cur_ev = None, None
        series_runs.append(("current", cur_sv, None, None))
        for label in ("previous", "baseline"):
            run = s[label]
            if run is not None and run.frames:
                vp = velocity_profile(run)
                series_runs.append((label, (vp.s, vp.v), None, None))
            else:
                series_runs.append((label, None, None, None))
        # Markers: the hidden road user becomes visible, collisions (current run).
        det, coll = [], []
        if cur_ev is not None:
            for e, f in cur_ev:
                if e.kind == "detected":
                    det.append((f.ego_s, f.ego.v))
                elif e.kind == "collision":
                    coll.append((f.ego_s, f.ego.v))
        elif cur is not None:
            for m in event_markers(cur, ("detected", "collision")):
                (det if m.kind == "detected" else coll).append((m.s, m.v))
        now = [(frame.ego_s, frame.ego.v)] if frame is not None else []
        xs = [sv[0] for _, sv, _, _ in series_runs if sv is not None and len(sv[0])]
        xs += [np.array([p[0] for p in det + coll + now])]
        x = np.unique(np.round(np.concatenate(xs), 2)) if xs else np.zeros(0)
        if x.size < 2:
            x = np.array([0.0, 1.0])
        data = [x]
        for _, sv, _, _ in series_runs:
            y = np.full(x.shape, np.nan)
            if sv is not None and len(sv[0]) >= 1:
                ss, vv = np.asarray(sv[0], float), np.asarray(sv[1], float)
                order = np.argsort(ss, kind="stable")
                ss, vv = ss[order], vv[order]
                inside = (x >= ss[0] - 1e-9) & (x <= ss[-1] + 1e-9)
                y[inside] = np.interp(x[inside], ss, vv)
            data.append(y)
        for pts in (det, coll, now):
            y = np.full(x.shape, np.nan)
            for ps, pv in pts:
                y[int(np.argmin(np.abs(x - ps)))] = pv
            data.append(y)
        data_t = tuple(np.asarray(d, dtype=np.float64) for d in data)
        sig = tuple(d.tobytes() for d in data_t)
        if sig != self._plot_sig:
            self._plot_sig = sig
            # uPlot cannot auto-range data with NaN gaps: give it both ranges.
            ys = np.concatenate(data_t[1:])
            ymax = float(np.nanmax(ys)) if np.isfinite(ys).any() else 1.0
            self.h_plot.scales = {
                "x": {"time": False, "auto": False, "range": (float(x[0]), float(x[-1]))},
                "y": {"auto": False, "range": (0.0, max(1.0, math.ceil(ymax * 1.1)))},
            }
            self.h_plot.data = data_t

    # ----------------------------------------------------------------- recording

    def save_recording(self) -> Path | None:
        with self._lock:
            key = self.shown.get(self.scenario)
            run = self.runs.get(key)
        if run is None:
            with self._lock:
                self.saved = None
                self.last_error = "no finished run to save yet"
            self.refresh()
            return None
        slug = "_".join(f"{k}{v:g}" for k, v in key[1]) or (
            "baseline" if not key[2] else "nolimits"
        )
        stem = Path(key[0]).stem
        path = self.out_dir / f"{stem}__{slug}__{time.strftime('%Y%m%d-%H%M%S')}.rrd"
        try:
            from .common import check_writable
            from .record import write_recording

            check_writable(path, "recording")
            write_recording(run, path)
        except Exception as e:  # noqa: BLE001 - shown in the page
            with self._lock:
                self.last_error = f"saving the recording failed: {e}"
            self.refresh()
            return None
        with self._lock:
            self.saved = str(path.resolve())
        self.refresh()
        return path

    # ----------------------------------------------------------------- life cycle

    def wait_idle(self, timeout: float = 60.0) -> bool:
        """Block until the wanted run and the baseline are done (or failed)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                if self.live is None and (
                    self._next_job() is None or self.scenario in self.scenario_error
                ):
                    break
            time.sleep(0.05)
        else:
            return False
        self.refresh(wait=True)
        return True

    def close(self) -> None:
        with self._lock:
            if self._closing:
                return
            self._closing = True
            self.playing = False
            self._wake.notify_all()
        self._worker.join(timeout=10)
        self._player.join(timeout=2)
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()

    def __enter__(self) -> Inspector:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def cmd_serve(args) -> int:
    out = getattr(args, "out", None)
    if out is not None and not Path(out).is_dir():
        raise UserError(f"output folder {out}: no such folder")
    from .common import scenario_folder

    sd = scenario_folder(args.scenario_dir)
    if args.scenario not in bundled.BUNDLED:
        # A broken file named on the command line is a one-line error, not a page that
        # shows nothing but the error.
        from .common import load_scenario

        load_scenario(args.scenario, sd)
    import logging

    # A port scanner or a half-open connection is not an error of ours: websockets would
    # log each failed handshake with a traceback.
    logging.getLogger("websockets.server").setLevel(logging.CRITICAL)
    insp = Inspector(
        args.scenario,
        sd,
        host=args.host,
        port=args.port,
        out_dir=Path(out) if out else None,
    )
    print(f"occluscope inspector: {insp.url}  (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        insp.close()
    print("occluscope inspector stopped", flush=True)
    return 0
