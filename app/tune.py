"""`occluscope tune`: the least conservative limit per metric that still avoids every
collision with a hidden road user, found by bisection.

A stricter limit never makes the ego less safe (monotone safety, which the project's
tests check on the bundled scenarios), so for each metric the values that avoid every
collision with a hidden road user form one interval from the strictest end of the
metric's range to a boundary; the search scans the range coarsely, then bisects the
bracket [loosest value tried that is safe and reaches the goal, next looser value tried]
until it is within the tolerance. Every value tried runs every scenario of the group, so
a looser value that is safe where a stricter one collided (monotonicity broken) shows,
and is reported.

Roles: the hidden variant of a family (`X` beside `X-clear`) is to be kept safe; a clear
variant (`X-clear`) must still reach the goal; any other file must reach the goal if its
baseline does. A collision with a hidden road user is one with a road user the ego could
not see at some step before it; in no run of any scenario is one allowed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from occluscope import scenarios as bundled
from occluscope.core.assess import NAMES, ThresholdError, Thresholds
from occluscope.core.metrics import METRICS

from .common import UserError, atomic_write_text, check_writable, scenario_folder
from .results import Results, check_results_path
from .runs import (
    Runner,
    RunOptions,
    Setting,
    _short,
    check_engine_args,
    columns,
    expand_scenarios,
)

LOG_FLOOR = 1e-4  # the strictest value of a log-scale limit (the inspector's slider too)
MAX_ROUNDS = 30


@dataclass
class Group:
    """Scenarios tuned together: name, and the role of each ("hidden": keep safe;
    "clear": must reach the goal; "file": must reach the goal if its baseline does; a
    clear variant whose baseline misses the goal too is not held to it, with a warning)."""

    name: str
    roles: dict[str, str] = field(default_factory=dict)
    baseline: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def scenarios(self) -> list[str]:
        return list(self.roles)

    @property
    def live(self) -> list[str]:
        """The scenarios that must reach the goal under a limit."""
        return [
            sc
            for sc, role in self.roles.items()
            if role != "hidden" and self.baseline[sc].get("goal_reached")
        ]


def groups_of(items: list[str], scenario_dir: str | None, per_family: bool) -> list[Group]:
    """Bundled family names stand for the scenario and its -clear variant; folders for
    their files, which pair by name (`X.xml` and `X-clear.xml`)."""
    names: list[str] = []
    for item in items:
        if item in bundled.BUNDLED and f"{item}-clear" in bundled.BUNDLED:
            names += [item, f"{item}-clear"]
        else:
            names += expand_scenarios([item], scenario_dir)
    names = list(dict.fromkeys(names))
    stems = {_stem(n): n for n in names}
    families: dict[str, Group] = {}
    for n in names:
        stem = _stem(n)
        if stem.endswith("-clear"):
            key, role = stem.removesuffix("-clear"), "clear"
        elif f"{stem}-clear" in stems:
            key, role = stem, "hidden"
        else:
            key, role = stem, "file"
        families.setdefault(key, Group(key)).roles[n] = role
    if per_family:
        return list(families.values())
    whole = Group("all" if len(families) > 1 else next(iter(families)))
    for g in families.values():
        whole.roles.update(g.roles)
    return [whole]


def _stem(name: str) -> str:
    return Path(name).stem if name.endswith(".xml") else name


@dataclass
class Probe:
    """One limit value tried on every scenario of a group."""

    limit: float
    rows: dict[str, dict[str, Any]]

    def collisions(self) -> list[str]:
        """Scenarios with a collision with a hidden road user (or a failed run)."""
        return [sc for sc, r in self.rows.items() if "error" in r or r.get("collision_hidden")]

    def no_goal(self, live: list[str]) -> list[str]:
        return [sc for sc in live if not self.rows[sc].get("goal_reached")]


@dataclass
class Search:
    """The bisection of one metric's limit over one group."""

    group: Group
    metric: str
    tolerance: float
    scan: int
    references: tuple[float, ...] = ()
    probes: dict[float, Probe] = field(default_factory=dict)

    @property
    def maximum(self) -> bool:
        return METRICS[self.metric].is_maximum

    @property
    def log(self) -> bool:
        return METRICS[self.metric].log_scale

    def ends(self) -> tuple[float, float]:
        """(strictest, loosest) value of the metric's sensible range."""
        lo, hi = METRICS[self.metric].limit_range
        if self.log:
            lo = max(lo, LOG_FLOOR)
        return (lo, hi) if self.maximum else (hi, lo)

    def _t(self, v: float) -> float:
        return math.log10(v) if self.log else v

    def _inv(self, u: float) -> float:
        return 10.0**u if self.log else u

    def looseness(self, v: float) -> float:
        return self._t(v) if self.maximum else -self._t(v)

    def between(self, a: float, b: float, x: float) -> float:
        """The value a fraction x of the way from a to b (on the metric's scale), to
        three significant digits."""
        v = self._inv(self._t(a) + x * (self._t(b) - self._t(a)))
        return float(f"{v:.3g}")

    def envelope(self) -> list[float]:
        """The values tried, strictest first, up to the first that collides: the values
        that, with every stricter value tried, avoid every collision."""
        out = []
        for v in sorted(self.probes, key=self.looseness):
            if self.probes[v].collisions():
                break
            out.append(v)
        return out

    def bracket(self) -> tuple[float | None, float | None]:
        """(tuned, margin): the loosest value of the envelope whose runs also reach the
        goal, and the next looser value tried (which collides or misses the goal; None:
        none, the search hit its bound)."""
        order = sorted(self.probes, key=self.looseness)
        live = self.group.live
        tuned = None
        for v in self.envelope():
            if not self.probes[v].no_goal(live):
                tuned = v
        if tuned is None:
            return None, None
        i = order.index(tuned)
        return tuned, (order[i + 1] if i + 1 < len(order) else None)

    def close(self, s: float, u: float) -> bool:
        if self.log:
            return max(s, u) <= min(s, u) * (1 + self.tolerance)
        step = METRICS[self.metric].limit_step
        return abs(u - s) <= max(self.tolerance * abs(s), step / 10)

    def wanted(self) -> list[float]:
        """The values to try next (none: the search is done)."""
        if not self.probes:  # first the scan
            strict, loose = self.ends()
            xs = np.linspace(0.0, 1.0, self.scan)
            vals = [self.between(strict, loose, float(x)) for x in xs] + list(self.references)
            return [v for v in dict.fromkeys(vals) if v not in self.probes]
        s, u = self.bracket()
        if s is None or u is None or self.close(s, u):
            return []
        m = self.between(s, u, 0.5)
        return [] if m in (s, u) or m in self.probes else [m]

    def broken(self) -> list[str]:
        """Where monotone safety did not hold: a scenario safe at a looser value that
        collided at a stricter one."""
        out = []
        order = sorted(self.probes, key=self.looseness)
        for sc in self.group.scenarios:
            hit = [v for v in order if sc in self.probes[v].collisions()]
            if not hit:
                continue
            safe_looser = [
                v
                for v in order
                if self.looseness(v) > self.looseness(hit[0])
                and sc not in self.probes[v].collisions()
            ]
            if safe_looser:
                out.append(
                    f"{_short(sc)}: safe at {self.metric}={safe_looser[-1]:g}, "
                    f"collided at {self.metric}={hit[0]:g}"
                )
        return out

    def goal_broken(self) -> list[str]:
        """Where a looser limit missed the goal that a stricter one reached (a looser
        limit leaves the planner more candidates, so it is expected to reach it too)."""
        out = []
        order = sorted(self.probes, key=self.looseness)
        for sc in self.group.live:
            reached = [v for v in order if sc not in self.probes[v].no_goal([sc])]
            missed = [
                v
                for v in order
                if reached
                and self.looseness(v) > self.looseness(reached[0])
                and sc in self.probes[v].no_goal([sc])
            ]
            if missed:
                stricter = [r for r in reached if self.looseness(r) < self.looseness(missed[0])]
                out.append(
                    f"{_short(sc)}: reaches it at {self.metric}={stricter[-1]:g}, "
                    f"misses it at {self.metric}={missed[0]:g}"
                )
        return out

    def price(self, v: float) -> dict[str, Any]:
        """Time to goal and minimum speed at `v` against the baseline, over the scenarios
        that must reach the goal."""
        live = self.group.live
        p = self.probes[v]
        lost = [
            p.rows[sc]["time_to_goal"] - self.group.baseline[sc]["time_to_goal"]
            for sc in live
            if p.rows[sc].get("goal_reached") and self.group.baseline[sc].get("goal_reached")
        ]
        vmin = [p.rows[sc]["min_velocity"] for sc in live if "min_velocity" in p.rows[sc]]
        bmin = [self.group.baseline[sc]["min_velocity"] for sc in live]
        return {
            "time_lost_s": round(float(np.mean(lost)), 3) if lost else None,
            "time_lost_max_s": round(float(np.max(lost)), 3) if lost else None,
            "min_velocity": round(float(min(vmin)), 3) if vmin else None,
            "baseline_min_velocity": round(float(min(bmin)), 3) if bmin else None,
        }

    def result(self) -> dict[str, Any]:
        s, u = self.bracket()
        live = self.group.live
        out: dict[str, Any] = {
            "family": self.group.name,
            "metric": self.metric,
            "kind": METRICS[self.metric].limit_kind,
            "limit": s,
        }
        env = self.envelope()
        if not env:
            first = min(self.probes, key=self.looseness)
            out["status"] = "none"
            out["note"] = f"even the strictest {self.metric}={first:g} collides in " + ", ".join(
                map(_short, self.probes[first].collisions())
            )
        elif s is None:
            out["status"] = "no_goal"
            out["note"] = (
                "no value tried both avoids every collision and reaches the goal: the "
                f"loosest safe {self.metric}={env[-1]:g} misses it in "
                + ", ".join(map(_short, self.probes[env[-1]].no_goal(live)))
            )
        elif u is None:
            out["status"] = "bound"
            way = "up" if self.maximum else "down"
            out["note"] = f"the search hit its bound: every {self.metric} {way} to {s:g} is safe"
        else:
            out["status"] = "tuned"
        if u is not None:
            out["margin"] = {
                "limit": u,
                "collides": self.probes[u].collisions(),
                "no_goal": self.probes[u].no_goal(live),
            }
        if s is not None:
            out.update(self.price(s))
        broken = self.broken()
        out["monotone"] = not broken
        if broken:
            out["broken"] = broken
        goal = self.goal_broken()
        if goal:
            out["goal_not_monotone"] = goal
        out["tried"] = [
            {
                "limit": v,
                "safe": not self.probes[v].collisions(),
                "reaches_goal": not self.probes[v].no_goal(live),
                "collides": self.probes[v].collisions(),
                "no_goal": self.probes[v].no_goal(live),
                **self.price(v),
            }
            for v in sorted(self.probes, key=self.looseness)
        ]
        out["scenarios"] = {
            "hidden": [sc for sc, role in self.group.roles.items() if role == "hidden"],
            "must_reach_goal": live,
        }
        return out


def search_all(runner: Runner, searches: list[Search], groups: list[Group]) -> None:
    """Run the baselines with the first scan, then a round of bisection after another
    (all searches of a round at once, so the engine has as much to do as there is)."""
    baseline = [Setting(sc, {}) for g in groups for sc in g.scenarios]
    for rnd in range(1, MAX_ROUNDS + 1):
        need = [(s, v) for s in searches for v in s.wanted()]
        if not need:
            return
        plan = [(s, v, sc) for s, v in need for sc in s.group.scenarios]
        settings = [Setting(sc, {s.metric: v}) for s, v, sc in plan]
        rows = runner.run(baseline + settings, label=f"tune round {rnd}")
        if baseline:
            pairs = [(g, sc) for g in groups for sc in g.scenarios]
            for (group, sc), row in zip(pairs, rows[: len(pairs)], strict=True):
                group.baseline[sc] = row
            rows = rows[len(baseline) :]
            _drop_failed(groups)
            baseline = []
        got = {(id(s), v, sc): row for (s, v, sc), row in zip(plan, rows, strict=True)}
        for s, v in need:
            s.probes[v] = Probe(v, {sc: got[id(s), v, sc] for sc in s.group.scenarios})


def _drop_failed(groups: list[Group]) -> None:
    """A scenario whose baseline fails (a bad file) cannot be judged: left out, said once;
    a clear variant whose baseline misses the goal is said once too."""
    import warnings

    for g in groups:
        for sc, row in list(g.baseline.items()):
            if "error" in row:
                warnings.warn(f"tune: {row['error']}; left out", stacklevel=1)
                del g.roles[sc]
            elif g.roles[sc] == "clear" and not row.get("goal_reached"):
                warnings.warn(
                    f"tune: {_short(sc)}: even the baseline misses the goal ({row['outcome']}; "
                    "--max-time too short?): not held to it",
                    stacklevel=1,
                )
    if not any(g.roles for g in groups):
        raise UserError("tune: no scenario could be run")


def format_results(results: list[dict[str, Any]]) -> str:
    head = (
        "family",
        "metric",
        "limit",
        "status",
        "margin (next looser tried)",
        "time lost [s]",
        "min v [m/s] (baseline)",
        "tried",
    )
    body = []
    notes = []
    for r in results:
        op = "<=" if r["kind"] == "max" else ">="
        lim = f"{op} {r['limit']:g}" if r["limit"] is not None else "-"
        m = r.get("margin")
        if m:
            why = "collides" if m["collides"] else "misses the goal"
            margin = f"{r['metric']}={m['limit']:g} {why}"
        else:
            margin = "-"
        lost = r.get("time_lost_s")
        vmin, bmin = r.get("min_velocity"), r.get("baseline_min_velocity")
        body.append(
            (
                r["family"],
                r["metric"],
                lim,
                r["status"],
                margin,
                f"{lost:.1f}" if lost is not None else "-",
                f"{vmin:.2f} ({bmin:.2f})" if vmin is not None and bmin is not None else "-",
                str(len(r["tried"])),
            )
        )
        if r.get("note") and r["status"] != "bound":  # the status says it
            notes.append(f"{r['family']} {r['metric']}: {r['note']}")
        for b in r.get("broken", []):
            notes.append(f"{r['family']} {r['metric']}: monotonicity broken: {b}")
        for b in r.get("goal_not_monotone", []):
            notes.append(f"{r['family']} {r['metric']}: reaching the goal not monotone: {b}")
    lines = columns(head, body)
    legend = [
        "status: tuned (the margin collides or misses the goal); bound: the loosest end of",
        "the range is safe; none: even the strictest collides; no_goal: no safe value tried",
        "reaches the goal. Time lost and min v: in the scenarios that must reach the goal.",
    ]
    return "\n".join(lines + legend + ([""] + notes if notes else []))


def format_references(refs: list[dict[str, Any]]) -> str:
    lines = []
    for r in refs:
        verdict = "safe" if r["safe"] else "collides in " + ", ".join(map(_short, r["collides"]))
        goal = "reaches the goal" if r["reaches_goal"] else "misses the goal"
        lost = f", {r['time_lost_s']:.1f} s lost" if r.get("time_lost_s") is not None else ""
        lines.append(f"{r['family']} {r['metric']}={r['limit']:g}: {verdict}, {goal}{lost}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the plot

_COLOURS = {"safe": "#1b9e3e", "collides": "#d62728", "no_goal": "#ff9900"}


def _esc(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def svg_plot(results: list[dict[str, Any]]) -> str:
    """Time lost in the scenarios that must reach the goal against the limit, one panel
    per family and metric: each value tried (green safe, red collides, orange safe but
    misses the goal, drawn at the top), the tuned limit ringed, the collision boundary
    dashed between it and the next looser value tried."""
    w, h, pad = 360, 240, 46
    cols = min(len(results), 3)
    rows_n = math.ceil(len(results) / cols)
    head = 46
    width, height = cols * w, rows_n * h + head
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        'font-family="sans-serif" font-size="11">',
        f'<rect width="{width}" height="{height}" fill="white"/>',
        '<text x="8" y="16" font-size="12">Time lost to the baseline (mean over the '
        "scenarios that must reach the goal)</text>",
        f'<text x="8" y="32"><tspan fill="{_COLOURS["safe"]}">● safe</tspan>  '
        f'<tspan fill="{_COLOURS["no_goal"]}">● misses the goal</tspan>  '
        f'<tspan fill="{_COLOURS["collides"]}">● collides (hidden road user)</tspan>  '
        "○ tuned  - - boundary</text>",
    ]
    for k, r in enumerate(results):
        ox, oy = (k % cols) * w, head + (k // cols) * h
        out.append(_panel(r, ox, oy, w, h, pad))
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _panel(r: dict[str, Any], ox: float, oy: float, w: float, h: float, pad: float) -> str:
    tried = r["tried"]
    log = METRICS[r["metric"]].log_scale
    xs = [t["limit"] for t in tried]

    def tx(v: float) -> float:
        return math.log10(max(v, LOG_FLOOR)) if log else v

    x0, x1 = min(map(tx, xs)), max(map(tx, xs))
    if x1 - x0 < 1e-12:
        x0, x1 = x0 - 1, x1 + 1
    lost = [t["time_lost_s"] for t in tried if t["time_lost_s"] is not None]
    ymax = max([1.0, *lost]) * 1.15
    ymin = min([0.0, *lost]) * 1.15  # a limit can also save time
    left, right, top, bottom = ox + pad, ox + w - 12, oy + 22, oy + h - 36

    def px(v: float) -> float:
        return left + (tx(v) - x0) / (x1 - x0) * (right - left)

    def py(y: float) -> float:
        return bottom - (y - ymin) / (ymax - ymin) * (bottom - top)

    op = "<=" if r["kind"] == "max" else ">="
    title = (
        f"{r['family']}: {r['metric']} {op} {r['limit']:g}"
        if r["limit"] is not None
        else (f"{r['family']}: {r['metric']} (no safe limit)")
    )
    s = [
        f'<g><text x="{ox + 8}" y="{oy + 14}" font-weight="bold">{_esc(title)} ({r["status"]})'
        "</text>",
        f'<line x1="{left}" y1="{bottom}" x2="{right}" y2="{bottom}" stroke="black"/>',
        f'<line x1="{left}" y1="{top}" x2="{left}" y2="{bottom}" stroke="black"/>',
        f'<text x="{left - 6}" y="{top + 4}" text-anchor="end">{ymax:.1f}</text>',
        f'<text x="{left - 6}" y="{bottom + 4}" text-anchor="end">{ymin:.1f}</text>',
        f'<line x1="{left}" y1="{py(0.0):.1f}" x2="{right}" y2="{py(0.0):.1f}" stroke="#bbb"/>',
        f'<text x="{ox + 12}" y="{(top + bottom) / 2}" transform="rotate(-90 {ox + 12} '
        f'{(top + bottom) / 2})" text-anchor="middle">time lost [s]</text>',
        f'<text x="{left}" y="{bottom + 14}">{min(xs):g}</text>',
        f'<text x="{right}" y="{bottom + 14}" text-anchor="end">{max(xs):g}</text>',
        f'<text x="{(left + right) / 2}" y="{bottom + 28}" text-anchor="middle">'
        f"{_esc(r['metric'])} limit{' (log scale)' if log else ''}; looser "
        f"{'→' if r['kind'] == 'max' else '←'}</text>",
    ]
    m = r.get("margin")
    if r["limit"] is not None and m:
        u = (tx(r["limit"]) + tx(m["limit"])) / 2
        bx = left + (u - x0) / (x1 - x0) * (right - left)
        s.append(
            f'<line x1="{bx:.1f}" y1="{top}" x2="{bx:.1f}" y2="{bottom}" stroke="#d62728" '
            'stroke-dasharray="5,4"/>'
        )
    for t in tried:
        kind = "collides" if not t["safe"] else "safe" if t["reaches_goal"] else "no_goal"
        colour = _COLOURS[kind]
        y = t["time_lost_s"]
        cy = py(y) if y is not None else top
        cx = px(t["limit"])
        s.append(f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="4" fill="{colour}"/>')
        if r["limit"] is not None and t["limit"] == r["limit"]:
            s.append(f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="8" fill="none" stroke="black"/>')
    s.append("</g>")
    return "\n".join(s)


# ----------------------------------------------------------------------------- the command


def parse_references(items: Iterable[str] | None, metrics: list[str]) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    for item in items or []:
        try:
            t = Thresholds.parse([item])
        except ThresholdError as e:
            raise UserError(f"--reference: {e}") from None
        for name, v in t.enabled().items():
            if name not in metrics:
                raise UserError(f"--reference {item}: {name} is not among the --metric tuned")
            out.setdefault(name, []).append(v)
    return out


def cmd_tune(args) -> int:
    scenario_folder(args.scenario_dir)
    check_engine_args(args)
    metrics = list(dict.fromkeys(args.metric or []))
    if not metrics:
        raise UserError(f"tune: name at least one --metric ({', '.join(NAMES)})")
    unknown = [m for m in metrics if m not in NAMES]
    if unknown:
        raise UserError(f"tune: unknown metric {unknown[0]!r}; known: {', '.join(NAMES)}")
    if not args.scenario:
        raise UserError("tune: name at least one scenario family, file or folder")
    if not 0 < args.tolerance < 1:
        raise UserError(f"--tolerance {args.tolerance:g}: must lie between 0 and 1")
    if args.scan < 2:
        raise UserError(f"--scan {args.scan}: the scan needs at least both ends (2)")
    refs = parse_references(args.reference, metrics)
    json_path = check_writable(Path(args.json), "JSON output") if args.json else None
    plot_path = None
    if args.plot:
        plot_path = Path(args.plot)
        if plot_path.suffix.lower() != ".svg":
            raise UserError(f"plot {plot_path}: the plot is SVG: the file name must end in .svg")
        check_writable(plot_path, "plot")
    results_path = check_results_path(args.results, args.resume) if args.results else None
    groups = groups_of(args.scenario, args.scenario_dir, args.per_family)
    searches = [
        Search(g, m, args.tolerance, args.scan, tuple(refs.get(m, ())))
        for g in groups
        for m in metrics
    ]
    options = RunOptions(args.scenario_dir, args.max_time, args.keep_overlapping)
    store = Results(results_path, args.resume) if results_path else None
    try:
        with Runner(args.engine, args.jobs, args.ray_address, options, store) as runner:
            search_all(runner, searches, groups)
    finally:
        if store is not None:
            store.close()
    results = [s.result() for s in searches]
    references = [
        {"family": s.group.name, "metric": s.metric, **t}
        for s in searches
        for t in s.result()["tried"]
        if t["limit"] in s.references
    ]
    print(format_results(results))
    if references:
        print()
        print(format_references(references))
    if json_path:
        doc = {"tuned": results, "references": references, "tolerance": args.tolerance}
        atomic_write_text(json_path, json.dumps(doc, indent=1))
        print(f"json: {json_path}")
    if plot_path:
        atomic_write_text(plot_path, svg_plot(results))
        print(f"plot: {plot_path}")
    if results_path:
        print(f"results: {results_path}")
    return 0
