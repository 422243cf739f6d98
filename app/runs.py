"""`occluscope run` and `occluscope sweep`: closed-loop runs from the command line."""

from __future__ import annotations

import json
import os
import warnings
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occluscope.core import report
from occluscope.core.assess import ThresholdError, Thresholds
from occluscope.core.conflict import AT_FAULT
from occluscope.core.simulation import Run, SimConfig, SimulationError, simulate

from .common import (
    Progress,
    UserError,
    atomic_write_text,
    check_writable,
    load_scenario,
    scenario_folder,
    scenario_path,
)


def parse_thresholds(items: list[str] | None) -> Thresholds:
    try:
        return Thresholds.parse(items or [])
    except ThresholdError as e:
        raise UserError(str(e)) from e


def sim_config(
    thresholds: Thresholds,
    occlusion: bool = True,
    max_time: float | None = None,
    keep_overlapping: bool = False,
    memory: bool = False,
) -> SimConfig:
    if memory and not occlusion:
        raise UserError("--memory needs the occlusion module (leave out --no-occlusion)")
    try:
        return SimConfig(
            thresholds=thresholds,
            occlusion=occlusion,
            max_time=max_time,
            keep_overlapping=keep_overlapping,
            memory=memory,
        )
    except ValueError as e:
        raise UserError(str(e)) from e


def format_run(run: Run, name: str) -> str:
    lim = ", ".join(f"{k}={v:g}" for k, v in run.config.thresholds.enabled().items()) or "none"
    mode = " (occlusion memory on)" if run.config.memory else ""
    lines = [
        f"scenario     {name}",
        f"limits       {lim}{mode if run.config.occlusion else ' (occlusion module off)'}",
        f"outcome      {run.outcome}"
        + (
            f" at step {run.collision_step} with obstacle {run.collision_with}"
            f" ({run.collision_kind})"
            if run.collision
            else ""
        ),
        f"steps        {len(run.frames)} ({run.duration:.1f} s)",
        f"min velocity {run.min_velocity:.3f} m/s",
        f"time to goal {run.time_to_goal:.1f} s"
        if run.time_to_goal is not None
        else "time to goal -",
        f"fallbacks    {sum(f.fallback for f in run.frames)} steps",
    ]
    t = report.timing_summary(run)
    if "step" in t:
        lines.append(
            f"step time    median {t['step']['median']:.2f} ms, max {t['step']['max']:.2f} ms"
        )
    return "\n".join(lines)


def cmd_run(args) -> int:
    thresholds = parse_thresholds(args.threshold)
    cfg = sim_config(
        thresholds, not args.no_occlusion, args.max_time, args.keep_overlapping, args.memory
    )
    json_path = check_writable(Path(args.json), "JSON output") if args.json else None
    rec_path = None
    if args.record:
        from .record import check_recording_path

        rec_path = check_recording_path(args.record)
    world = load_scenario(args.scenario, args.scenario_dir)
    try:
        run = simulate(world, cfg)
    except SimulationError as e:
        raise UserError(simulation_error(args.scenario, world, e)) from e
    print(format_run(run, world.scenario_id))
    if json_path:
        atomic_write_text(json_path, json.dumps(report.summary(run), indent=1))
        print(f"json         {json_path}")
    if rec_path:
        from .record import write_recording

        write_recording(run, rec_path)
        print(f"recording    {rec_path}")
    return 1 if run.collision else 0


def simulation_error(name: str, world, e: Exception) -> str:
    """One line naming the input as the user gave it (not only the scenario id)."""
    msg = str(e)
    prefix = f"{world.scenario_id}: "
    if msg.startswith(prefix):
        msg = msg[len(prefix) :]
    return f"{name}: {msg}"


@dataclass(frozen=True)
class Setting:
    """One run of a sweep: a scenario, its limits and whether the occlusion memory is on;
    the baseline runs with the occlusion module off (the paper's baseline planner)."""

    scenario: str
    thresholds: dict[str, float]
    memory: bool = False

    @property
    def occlusion(self) -> bool:
        return bool(self.thresholds)

    @property
    def label(self) -> str:
        lim = ", ".join(f"{k}={v:g}" for k, v in self.thresholds.items()) or "baseline"
        return lim + (", memory" if self.memory else "")

    @property
    def slug(self) -> str:
        lim = "_".join(f"{k}{v:g}" for k, v in self.thresholds.items()) or "baseline"
        return lim + ("_memory" if self.memory else "")


def expand_scenarios(items: list[str], scenario_dir: str | None = None) -> list[str]:
    """Scenario arguments with folders expanded to the CommonRoad files in them (`*.xml`,
    sorted); bundled names and files stay as given. A folder without XML files, or an
    argument that is neither, is a UserError."""
    out: list[str] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            files = sorted(str(f) for f in p.glob("*.xml") if f.is_file())
            if not files:
                raise UserError(f"{item}: folder holds no CommonRoad *.xml files")
            out.extend(files)
        else:
            scenario_path(item, scenario_dir)  # a clear error for a name that is nothing
            out.append(item)
    return list(dict.fromkeys(out))


# The paper's table "Evaluation of scenarios 1 and 4": (scenario, limits, min velocity in
# m/s, collision). Scenario 1 is left-turn-cyclist, scenario 4 parked-cars-pedestrian.
PAPER_ROWS: tuple[tuple[str, dict[str, float], float, bool], ...] = (
    ("left-turn-cyclist", {}, 4.396, True),
    ("left-turn-cyclist", {"btn": 0.1}, 3.053, False),
    ("left-turn-cyclist", {"btn": 0.2}, 2.225, True),
    ("left-turn-cyclist", {"dce": 1.0}, 4.133, True),
    ("left-turn-cyclist", {"dce": 2.0}, 3.588, False),
    ("parked-cars-pedestrian", {}, 4.874, True),
    ("parked-cars-pedestrian", {"btn": 0.3}, 3.019, True),
    ("parked-cars-pedestrian", {"btn": 0.2}, 1.576, False),
    ("parked-cars-pedestrian", {"harm": 0.2}, 3.757, True),
    ("parked-cars-pedestrian", {"harm": 0.1}, 0.743, False),
)


def paper_settings(scenarios: list[str], items: list[str] | None) -> list[Setting]:
    """The runs of the paper's table (of the named scenarios, default both)."""
    if items:
        raise UserError("--paper runs the paper's own settings: leave out -t")
    known = list(dict.fromkeys(r[0] for r in PAPER_ROWS))
    wanted = scenarios or known
    unknown = [sc for sc in wanted if sc not in known]
    if unknown:
        raise UserError(
            f"--paper: the paper's table has no {', '.join(map(repr, unknown))}; "
            f"its scenarios are {', '.join(known)}"
        )
    return [Setting(sc, dict(lim)) for sc, lim, _, _ in PAPER_ROWS if sc in wanted]


def format_paper(rows: list[dict]) -> str:
    """The paper's table beside this run's: min velocity and collision, and whether the
    collision column agrees."""
    by = {(r["scenario"], r["setting"]): r for r in rows}
    head = ("scenario", "setting", "min v paper", "min v here", "collision paper", "here", "same")
    body = []
    for sc, lim, v_paper, c_paper in PAPER_ROWS:
        label = Setting(sc, dict(lim)).label
        r = by.get((sc, label))
        if r is None:
            continue
        paper_c = "yes" if c_paper else "no"
        if "error" in r:
            body.append((sc, label, f"{v_paper:.3f}", "error", paper_c, "-", "-"))
            continue
        here = bool(r["collision"])
        same = "yes" if here == c_paper else "NO"
        v_here = f"{r['min_velocity']:.3f}"
        body.append((sc, label, f"{v_paper:.3f}", v_here, paper_c, "yes" if here else "no", same))
    lines = ["The paper's table (Moller et al. 2024, scenarios 1 and 4) beside this run:"]
    lines += columns(head, body)
    agree = sum(b[-1] == "yes" for b in body)
    lines.append(f"collision column agrees in {agree} of {len(body)} rows")
    return "\n".join(lines)


def sweep_settings(
    scenarios: list[str], items: list[str] | None, memory: tuple[bool, ...] = (False,)
) -> list[Setting]:
    """The baseline plus one run per threshold value and memory mode, for every
    scenario."""
    per_metric: list[tuple[str, float]] = []
    for item in items or []:
        if "=" not in item:
            raise UserError(f"threshold {item!r}: expected NAME=V1,V2,...")
        name, _, values = item.partition("=")
        for v in values.split(","):
            t = parse_thresholds([f"{name.strip()}={v.strip()}"])
            per_metric.extend(t.enabled().items())
    if any(memory) and not per_metric:
        raise UserError("sweep --memory: the memory applies to runs with limits; give -t")
    out = []
    for sc in scenarios:
        out.append(Setting(sc, {}))
        out.extend(Setting(sc, {n: v}, m) for n, v in per_metric for m in memory)
    return out


def _run_one(
    setting: Setting,
    scenario_dir: str | None,
    max_time: float | None,
    rec_dir: str | None,
    record_all: bool,
    keep_overlapping: bool = False,
) -> dict:
    """One run of a sweep as a row; any failure (a bad file, a route that cannot be
    planned, a bug) becomes a row with its one-line error instead of ending the sweep."""
    base = {"scenario": setting.scenario, "setting": setting.label}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        try:
            row = _simulate_row(
                setting, scenario_dir, max_time, rec_dir, record_all, keep_overlapping
            )
        except UserError as e:
            row = {**base, "error": str(e)}
        except Exception as e:  # noqa: BLE001 - one bad file never ends a sweep
            msg = " ".join(str(e).split())[:300]
            row = {**base, "error": f"internal error: {type(e).__name__}: {msg}"}
    notes = list(dict.fromkeys(" ".join(str(w.message).split()) for w in caught))
    if notes:
        row["warnings"] = notes
    return row


def _simulate_row(setting, scenario_dir, max_time, rec_dir, record_all, keep_overlapping) -> dict:
    world = load_scenario(setting.scenario, scenario_dir)
    thresholds = Thresholds.from_mapping(setting.thresholds)
    cfg = SimConfig(
        thresholds=thresholds,
        occlusion=setting.occlusion,
        max_time=max_time,
        keep_overlapping=keep_overlapping,
        memory=setting.memory,
    )
    try:
        run = simulate(world, cfg)
    except SimulationError as e:
        raise UserError(simulation_error(setting.scenario, world, e)) from None
    row = report.brief(run)
    row["scenario"] = setting.scenario
    row["setting"] = setting.label
    failed = (
        run.outcome != "goal_reached"
        or any(f.fallback for f in run.frames)
        or any(not (f.valid & f.feasible & f.collision_free).any() for f in run.frames)
    )
    if rec_dir and (record_all or failed):
        from .record import write_recording

        name = Path(setting.scenario).stem
        path = Path(rec_dir) / f"{name}__{setting.slug}.rrd"
        write_recording(run, path)
        row["recording"] = str(path)
    return row


def _ignore_sigint() -> None:
    """Sweep workers leave Ctrl-C to the parent (which stops them): no tracebacks."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def columns(head: tuple[str, ...], body: list[tuple[str, ...]]) -> list[str]:
    """A plain-text table: the header, a rule and the rows, each column as wide as needed."""
    widths = [
        max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)
    ]
    fmt = "  ".join(f"{{:{w}}}" for w in widths)
    return [fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [
        fmt.format(*b) for b in body
    ]


def _short(scenario: str) -> str:
    """A file's stem, a bundled name as it is."""
    return Path(scenario).stem if scenario.endswith(".xml") else scenario


def format_table(rows: list[dict]) -> str:
    head = (
        "scenario",
        "setting",
        "outcome",
        "min v [m/s]",
        "collision",
        "goal reached",
        "time to goal [s]",
    )
    body = []
    for r in rows:
        name = (
            Path(str(r["scenario"])).stem if str(r["scenario"]).endswith(".xml") else r["scenario"]
        )
        if "error" in r:
            body.append((name, r["setting"], "error", "-", "-", "-", "-"))
            continue
        ttg = r["time_to_goal"]
        outcome = r["outcome"] + (f" ({r['collision_kind']})" if r.get("collision_kind") else "")
        body.append(
            (
                name,
                r["setting"],
                outcome,
                f"{r['min_velocity']:.3f}",
                "yes" if r["collision"] else "no",
                "yes" if r["goal_reached"] else "no",
                f"{ttg:.1f}" if isinstance(ttg, (int, float)) else "-",
            )
        )
    lines = columns(head, body)
    errors = [r for r in rows if "error" in r]
    if errors:
        lines.append("")
        lines += [f"error: {r['error']}" for r in errors]
    return "\n".join(lines)


def summarize(rows: list[dict], slowest: int = 5) -> dict:
    """Counts by outcome and by collision kind, at-fault collisions, the median step
    time over the runs (ms) and the slowest files, per setting."""
    out: dict[str, dict] = {}
    for label in dict.fromkeys(r["setting"] for r in rows):
        rs = [r for r in rows if r["setting"] == label]
        ok = [r for r in rs if "error" not in r]
        outcomes = Counter(r["outcome"] for r in ok)
        outcomes["error"] = len(rs) - len(ok)
        kinds = Counter(r["collision_kind"] for r in ok if r.get("collision_kind"))
        steps = [r["step_ms"] for r in ok if r.get("step_ms") is not None]
        slow = sorted((r for r in ok if r.get("step_ms") is not None), key=lambda r: -r["step_ms"])
        out[label] = {
            "runs": len(rs),
            "outcomes": {k: v for k, v in outcomes.items() if v},
            "collision_kinds": dict(kinds),
            "at_fault": sum(kinds[k] for k in AT_FAULT),
            "goal_reached_share": round(outcomes["goal_reached"] / max(len(rs), 1), 4),
            "median_step_ms": round(float(np.median(steps)), 3) if steps else None,
            "slowest": [
                {"scenario": r["scenario"], "step_ms": r["step_ms"]} for r in slow[:slowest]
            ],
        }
    return out


def format_summary(summary: dict) -> str:
    lines = []
    for label, s in summary.items():
        outc = ", ".join(f"{k} {v}" for k, v in sorted(s["outcomes"].items()))
        kinds = ", ".join(f"{k} {v}" for k, v in sorted(s["collision_kinds"].items())) or "none"
        step = f"{s['median_step_ms']:.2f} ms" if s["median_step_ms"] is not None else "-"
        lines.append(f"{label}: {s['runs']} runs: {outc}")
        lines.append(f"  collision kinds: {kinds} (ego at fault: {s['at_fault']})")
        lines.append(
            f"  median step {step}; slowest: "
            + ", ".join(
                f"{_short(str(r['scenario']))} {r['step_ms']:.1f} ms" for r in s["slowest"][:3]
            )
        )
    return "\n".join(lines)


def cmd_sweep(args) -> int:
    scenario_folder(args.scenario_dir)
    modes = tuple(m for m, asked in ((False, args.no_memory), (True, args.memory)) if asked)
    if args.paper:
        settings = [
            Setting(st.scenario, st.thresholds, m)
            for st in paper_settings(args.scenario, args.threshold)
            for m in modes or (False,)
        ]
    else:
        if not args.scenario:
            raise UserError("sweep: name at least one scenario, file or folder (or --paper)")
        names = expand_scenarios(args.scenario, args.scenario_dir)
        settings = sweep_settings(names, args.threshold, modes or (False,))
    json_path = check_writable(Path(args.json), "JSON output") if args.json else None
    if args.recordings:
        rd = Path(args.recordings)
        if rd.exists() and not rd.is_dir():
            raise UserError(f"recordings folder {rd}: exists and is not a folder")
        rd.mkdir(parents=True, exist_ok=True)
        if not os.access(rd, os.W_OK):
            raise UserError(f"recordings folder {rd}: not writable")
    jobs = args.jobs or min(len(settings), os.cpu_count() or 1)
    rows: list[dict | None] = [None] * len(settings)
    bar = Progress(len(settings), "sweep")
    work = (
        args.scenario_dir,
        args.max_time,
        args.recordings,
        args.record_all,
        args.keep_overlapping,
    )
    if jobs == 1:
        for i, s in enumerate(settings):
            rows[i] = _run_one(s, *work)
            bar.advance(note=f"{Path(s.scenario).stem} {s.label}")
    else:
        ex = ProcessPoolExecutor(max_workers=jobs, initializer=_ignore_sigint)
        try:
            futs = {ex.submit(_run_one, s, *work): i for i, s in enumerate(settings)}
            for fut in as_completed(futs):
                i = futs[fut]
                rows[i] = fut.result()
                bar.advance(note=f"{Path(settings[i].scenario).stem} {settings[i].label}")
        except BaseException:
            # Ctrl-C: stop the other runs now instead of waiting for them.
            for proc in list((getattr(ex, "_processes", None) or {}).values()):
                proc.terminate()
            ex.shutdown(wait=True, cancel_futures=True)
            raise
        ex.shutdown()
    bar.close()
    done = [r for r in rows if r is not None]
    print(format_table(done))
    summary = summarize(done)
    print()
    print(format_paper(done) if args.paper else format_summary(summary))
    if json_path:
        atomic_write_text(json_path, json.dumps({"runs": done, "summary": summary}, indent=1))
        print(f"json: {json_path}")
    return 0


def run_or_error(fn, args) -> int:
    try:
        return fn(args)
    except (UserError, ThresholdError) as e:
        from .common import fail

        return fail(str(e))
