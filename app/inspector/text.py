"""The inspector's words: pure functions from a `View` (or plain values) to the status
line, the Step, Inspect and Run tabs' text and the colour key. No viser, no state."""

from __future__ import annotations

import html
import math
import time
from typing import Any

import numpy as np

from occluscope.core.assess import MAXIMA, cost_ranks, failed_limits, usable

from .runs import key_label, run_key
from .snapshot import View


def hex_of(c) -> str:
    return "#" + "".join(f"{round(255 * v):02x}" for v in c)


def legend_items() -> list[tuple[tuple[float, float, float], str]]:
    """The colour key of the scene: (colour, what it marks), in the paper's palette."""
    from occluscope.core.spawn import SpawnKind
    from occluscope.layers import drawables as d
    from occluscope.layers.spawn_points import KIND_COLORS

    return [
        (d.VISIBLE, "visible area"),
        (d.OCCLUDED_OBSTACLE, "occluded by obstacles"),
        (d.OCCLUDED_BOUNDARY, "occluded by road boundaries"),
        (d.CONFLICT, "conflict zone: a road user's predicted path, the ego must not stop there"),
        (d.SEEN_EMPTY, "occluded, but seen empty (occlusion memory): no road user there yet"),
        (d.COULD_HOLD, "occluded, could hold a hidden road user (occlusion memory)"),
        (d.EGO, "ego and its reference path"),
        (d.COLLISION, "collision (disc where the ego hits a road user)"),
        (d.OBSTACLE, "detected obstacle"),
        (d.HIDDEN, "hidden ground truth (not detected; labelled 'hidden ...')"),
        (d.PHANTOM, "phantom, its predictions and uncertainty"),
        (KIND_COLORS[SpawnKind.STATIC], "spawn point behind a static obstacle"),
        (KIND_COLORS[SpawnKind.DYNAMIC], "spawn point behind a moving obstacle"),
        (KIND_COLORS[SpawnKind.TURN], "spawn point behind a turn"),
        (d.CHOSEN, "chosen trajectory"),
        (d.PICKED, "candidate picked in Inspect"),
        (d.VALID, "valid candidate"),
        (d.INVALID_OCCLUSION, "rejected by an occlusion limit"),
        (d.COLLIDING, "collides with a detected obstacle"),
        (d.INFEASIBLE, "infeasible candidate"),
        (d.GOAL, "goal"),
    ]


def legend_html() -> str:
    """The colour key as small HTML swatches."""
    rows = "".join(
        f'<div style="display:flex;align-items:center;gap:6px;font-size:12px;line-height:18px">'
        f'<span style="display:inline-block;width:14px;height:10px;background:{hex_of(c)};'
        f'border:1px solid #555"></span>{text}</div>'
        for c, text in legend_items()
    )
    return f'<div style="padding:2px 0 6px 0"><b style="font-size:12px">Colours</b>{rows}</div>'


def event_strip_html(events, n_frames: int, step: int) -> str:
    """The timeline of the current run as a strip under the timestep slider: a tick per
    event at its step (coloured by kind, the text on hover) and the current step."""
    from .plot import EVENT_COLORS

    span = max(n_frames - 1, 1)

    def left(k: int) -> str:
        return f"{100 * min(max(k, 0), span) / span:.2f}%"

    ticks = "".join(
        f'<span title="step {k}: {html.escape(t)}" style="position:absolute;left:{left(k)};'
        f"top:0;width:4px;height:14px;margin-left:-2px;background:{EVENT_COLORS[kind]};"
        f'border-radius:1px"></span>'
        for k, kind, t in events
    )
    now = (
        f'<span style="position:absolute;left:{left(step)};top:-2px;width:2px;height:18px;'
        'margin-left:-1px;background:#000"></span>'
    )
    key = " ".join(
        f'<span style="color:{c}">&#9632;</span>&nbsp;{str(k).replace("_", " ")}'
        for k, c in EVENT_COLORS.items()
    )
    return (
        # under the slider's track: after its label (7.25em) and before its number box
        '<div style="padding:2px calc(3rem + 22px) 0 calc(7.25em + 12px)">'
        '<div style="position:relative;height:14px;background:#d9d9d9;border-radius:2px">'
        f"{ticks}{now}</div>"
        f'<div style="font-size:11px;color:#555;line-height:16px">events: {key}</div></div>'
    )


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


def parse_number(raw: Any) -> float | None:
    """A typed number: "1e-3", "0,005" (a decimal comma), " 2 "; None when the text is
    not (yet) a number ("1e-", "", "0,0,1") or is NaN."""
    if isinstance(raw, bool):
        return None
    if isinstance(raw, int | float):
        v = float(raw)
    else:
        t = str(raw).strip().replace(" ", "")
        if t.count(",") == 1 and "." not in t:
            t = t.replace(",", ".")
        try:
            v = float(t)
        except ValueError:
            return None
    return None if math.isnan(v) else v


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


def scenario_hint(name: str, path) -> str:
    """The scenario's full name and where it comes from (shown on hover)."""
    if path is None:
        return f"{name}: bundled with occluscope"
    return f"{name}: {path}"


def status_text(v: View) -> str:
    want = v.want
    live = v.live
    if v.scenario_error:
        return f"**Error:** {v.scenario_error}"
    lines = []
    if v.failed:
        lines.append(f"**Run failed:** {v.failed}  \nchange a setting to try again")
    elif live is not None and live.key == want:
        lines.append(
            f"**Running** {want[0]} ({key_label(want)}): step "
            f"{len(live.frames)}, {time.perf_counter() - live.started:.1f} s"
        )
    elif live is not None:
        lines.append(f"**Running baseline** of {want[0]}: step {len(live.frames)}")
    elif v.in_cache:
        took = v.last_run_seconds
        lines.append(
            f"**Ready:** {want[0]} ({key_label(want)})"
            + (f", last run took {took:.1f} s" if took else "")
        )
    else:
        lines.append("**Waiting** for the run to start")
    if v.source == "run" and v.shown_key is not None and v.shown_key != want:
        lines.append(
            f"showing the previous setting ({key_label(v.shown_key)}) "
            "until the new run reaches this step"
        )
    if v.error and not v.failed:
        lines.append(f"**Error:** {v.error}")
    for note in getattr(v.shown, "notes", ()) or ():
        lines.append(f"**Note:** {note}")
    if v.setting.notice:
        lines.append(f"**Input corrected:** {v.setting.notice}")
    return "  \n".join(lines)


def facts(v: View) -> tuple[str, str]:
    """The valid-count line and the Step tab's table."""
    frame = v.frame
    if frame is None:
        return "Valid trajectories: -", "no frame yet"
    ok = usable(frame)
    n = frame.candidates.n
    valid_line = f"Valid trajectories: **{int(ok.sum())}** of {n}"
    det = ", ".join(map(str, frame.detected)) or "none"
    fallback = "no"
    if frame.fallback:
        kind = (frame.fallback_kind or "braking").replace("_", " ")
        fallback = f"yes, {kind}" + (f": {frame.fallback_reason}" if frame.fallback_reason else "")
    phantoms = len(set(frame.predictions.agent.tolist()))
    placed = "; ".join(
        f"{p['kind']} ({p['source']}) at ({p['x']:.1f}, {p['y']:.1f})"
        for p in report_phantoms(frame)
    )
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
        f"| intention | {frame.intention.text} |",
        f"| spawn points / phantoms | {frame.spawn.n} / {phantoms} |",
        f"| phantoms placed | {placed or 'none'} |",
        f"| blind spots | {blind_spots(frame.spawn)} |",
        *_memory_rows(frame),
        f"| chosen | #{frame.chosen}, cost {fmt(frame.cost[frame.chosen])} |",
    ]
    cm = frame.chosen_metrics()
    if cm:
        rows.append(
            "| chosen metrics | " + ", ".join(f"{k} {fmt(x)}" for k, x in cm.items()) + " |"
        )
    if frame.timings:
        rows.append(
            "| timings [ms] | " + ", ".join(f"{k} {t:.1f}" for k, t in frame.timings.items()) + " |"
        )
    if frame.events:
        rows.append("| events | " + "; ".join(e.text for e in frame.events) + " |")
    return valid_line, "\n".join(rows)


def report_phantoms(frame) -> list[dict]:
    """The phantoms of a step as the JSON lists them (kind, source, spawn point)."""
    from occluscope.core.report import phantoms

    return phantoms(frame)


def _memory_rows(frame) -> list[str]:
    """The occlusion memory's row of the Step tab (none without the memory)."""
    if getattr(frame, "recall", None) is None:
        return []
    vis = frame.visibility
    occluded = vis.occluded
    empty = frame.recall.seen_empty(occluded, vis.visible).area
    return [
        f"| occlusion memory | {empty:.0f} of {occluded.area:.0f} m² occluded seen empty "
        "(no road user there yet) |"
    ]


def inspect_text(v: View) -> str:
    """The Inspect tab: the picked candidate, its verdict and its metrics."""
    frame = v.frame
    if frame is None or frame.candidates.n == 0 or v.picked is None:
        return "no candidates"
    idx = v.picked
    order = cost_ranks(np.asarray(frame.cost, dtype=float))
    rank = int(np.flatnonzero(order == idx)[0])
    reason = frame.infeasible_reason[idx] if idx < len(frame.infeasible_reason) else ""
    feas = bool(frame.feasible[idx])
    feas_s = "yes" if feas else f"no ({reason or '?'})"
    valid = bool(frame.valid[idx])
    limits = v.limits if v.occlusion else {}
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
            x = float(frame.metrics.values[idx, j])
            lim = limits.get(name)
            op = "≤" if name in MAXIMA else "≥"
            lim_s = f"{op} {lim:g}" if lim is not None else "off"
            mark = "**failed**" if name in failed else ""
            lines.append(f"| {name} | {fmt(x)} | {lim_s} | {mark} |")
        lines.append("")
        lines.append("failed limits: " + (", ".join(failed) if failed else "none"))
        lines += [why_it_fails(frame, e) for e in v.explanations]
    return "\n".join(lines)


def why_it_fails(frame, e) -> str:
    """One line: the metric, the phantom behind it (agent, blind spot) and the step."""
    from occluscope.layers.spawn_points import spawn_label

    op = ">" if e.metric in MAXIMA else "<"
    where = ""
    if 0 <= e.spawn < frame.spawn.n:
        sp = frame.spawn
        where = f", {spawn_label(sp.kind[e.spawn], sp.agent[e.spawn], sp.cause[e.spawn])}"
    return (
        f"- **{e.metric}** {fmt(e.value)} {op} {e.limit:g}: phantom {e.kind.label} "
        f"(agent {e.agent}{where}) at horizon step **{e.step}**, {e.time:.1f} s ahead "
        f"({e.how}); marked in the scene"
    )


def summary(v: View) -> str:
    """The Run tab's outcome table: current, previous setting, baseline."""
    rows = ["| run | outcome | min v [m/s] | time to goal [s] |", "|---|---|---|---|"]
    for label, run in (("current", v.shown), ("previous", v.previous), ("baseline", v.baseline)):
        if run is None:
            continue
        ttg = run.time_to_goal
        cfg = run.config
        lim = key_label(run_key(v.scenario, cfg.thresholds.enabled(), cfg.occlusion, cfg.memory))
        out = run.outcome.replace("_", " ")
        if run.collision:
            out += f" (step {run.collision_step}, obstacle {run.collision_with})"
        rows.append(
            f"| {label}: {lim} | {out} | {run.min_velocity:.2f} | "
            f"{fmt(ttg, 3) if ttg is not None else '-'} |"
        )
    return "\n".join(rows) if len(rows) > 2 else "no finished run yet"
