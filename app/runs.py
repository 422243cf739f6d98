"""`occluscope run` and `occluscope sweep`: closed-loop runs from the command line."""

from __future__ import annotations

import json
import os
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from occluscope.core import report
from occluscope.core.assess import ThresholdError, Thresholds
from occluscope.core.conflict import AT_FAULT
from occluscope.core.simulation import Run, SimConfig, SimulationError, simulate

from .common import (
    Progress,
    UserError,
    atomic_write_bytes,
    atomic_write_text,
    check_writable,
    load_scenario,
    raise_if_interrupted,
    scenario_folder,
    scenario_path,
)
from .engines import RAY_MISSING, Engine, Task, execute, open_engine
from .results import (
    Results,
    check_results_path,
    config_dict,
    file_sha256,
    read_records,
    run_id,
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
    raise_if_interrupted()
    try:
        run = simulate(world, cfg, on_frame=raise_if_interrupted)
    except SimulationError as e:
        raise UserError(simulation_error(args.scenario, world, e)) from e
    raise_if_interrupted()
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


@dataclass(frozen=True)
class RunOptions:
    """What every run of a sweep shares besides its limits."""

    scenario_dir: str | None = None
    max_time: float | None = None
    keep_overlapping: bool = False
    recordings: Path | None = None
    record_all: bool = False


class Runner:
    """Runs settings on an engine (started on first use), streaming each finished run to
    the results file, and taking the runs the results file already holds from it."""

    def __init__(
        self,
        engine: str = "local",
        jobs: int | None = None,
        address: str | None = None,
        options: RunOptions = RunOptions(),
        results: Results | None = None,
    ) -> None:
        self.engine_name, self.jobs, self.address = engine, jobs, address
        self.options = options
        self.results = results
        self.engine: Engine | None = None
        self._files: dict[str, tuple[str, str] | str] = {}  # scenario -> (display, sha) | error
        # every finished run by run_id: those of the results file, then this runner's
        self.done: dict[str, dict[str, Any]] = (
            {k: lean(v) for k, v in results.done.items()} if results else {}
        )
        self.resumed = 0  # rows taken from the results file

    def config(self, setting: Setting) -> SimConfig:
        return sim_config(
            Thresholds.from_mapping(setting.thresholds),
            setting.occlusion,
            self.options.max_time,
            self.options.keep_overlapping,
            setting.memory,
        )

    def _file(self, scenario: str) -> tuple[str, str] | str:
        """(display path, SHA-256) of a scenario's file, or the error reading it."""
        if scenario not in self._files:
            path = scenario_path(scenario, self.options.scenario_dir)
            try:
                self._files[scenario] = (str(path), file_sha256(path.read_bytes()))
            except OSError as e:
                self._files[scenario] = f"{scenario}: cannot read ({e.strerror or e})"
        return self._files[scenario]

    def run(self, settings: list[Setting], label: str = "sweep") -> list[dict[str, Any]]:
        """One row per setting, in order; a run planned twice (the same file under two
        names, or the same setting) runs once."""
        rows: list[dict[str, Any] | None] = [None] * len(settings)
        todo: dict[str, list[int]] = {}  # run_id -> indexes of settings
        tasks: dict[str, tuple[Task, dict[str, Any]]] = {}
        for i, s in enumerate(settings):
            f = self._file(s.scenario)
            if isinstance(f, str):
                rows[i] = {"scenario": s.scenario, "setting": s.label, "error": f}
                continue
            display, sha = f
            cfg = self.config(s)
            cfgd = config_dict(cfg)
            rid = run_id(sha, cfgd)
            kept = self.done.get(rid)
            if kept is not None:
                rows[i] = {**kept, "scenario": s.scenario, "setting": s.label}
                self.resumed += bool(self.results and rid in self.results.done)
                continue
            if rid not in todo:
                record = self._record_policy()
                tasks[rid] = (Task(s.scenario, display, s.label, cfg, sha, record), cfgd)
            todo.setdefault(rid, []).append(i)
        if not todo:
            return [r for r in rows if r is not None]
        if self.engine is None:
            self.engine = open_engine(self.engine_name, self.jobs, self.address, len(todo))
        keys = list(todo)
        bar = Progress(len(keys), label)

        def read(task: Task) -> bytes | dict[str, Any]:
            try:
                data = Path(task.display).read_bytes()
            except OSError as e:
                return {"error": f"{task.scenario}: cannot read ({e.strerror or e})"}
            if file_sha256(data) != task.sha:
                return {"error": f"{task.scenario}: the file changed during the sweep"}
            return data

        def done(k: int, row: dict[str, Any], rrd: bytes | None) -> None:
            rid = keys[k]
            task, cfgd = tasks[rid]
            setting = settings[todo[rid][0]]
            row = {"scenario": task.scenario, "setting": task.label, **row}
            if rrd is not None and self.options.recordings is not None:
                name = f"{Path(task.scenario).stem}__{setting.slug}.rrd"
                path = self.options.recordings / name
                atomic_write_bytes(path, rrd, "recording")
                row["recording"] = str(path)
            record = {
                "run_id": rid,
                **row,
                "file_sha256": task.sha,
                "occluscope": _version(),
                "config": cfgd,
            }
            if self.results is not None:
                self.results.append(record)
            self.done[rid] = record = lean(record)
            for i in todo[rid]:
                rows[i] = {**record, "scenario": settings[i].scenario}
            bar.advance(note=f"{Path(task.scenario).stem} {task.label}")

        execute(self.engine, ((k, tasks[rid][0]) for k, rid in enumerate(keys)), read, done)
        bar.close()
        return [r for r in rows if r is not None]

    def _record_policy(self) -> str:
        if self.options.recordings is None:
            return ""
        return "all" if self.options.record_all else "failed"

    def close(self) -> None:
        if self.engine is not None:
            self.engine.close()
            self.engine = None

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def lean(record: dict[str, Any]) -> dict[str, Any]:
    """A run's record without its full configuration: that stays in the results file
    (the rows of a sweep of thousands of files are kept, printed and written as JSON)."""
    return {k: v for k, v in record.items() if k != "config"}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("occluscope")
    except PackageNotFoundError:
        return "unknown"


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


def recordings_folder(path: str | None) -> Path | None:
    if not path:
        return None
    rd = Path(path)
    if rd.exists() and not rd.is_dir():
        raise UserError(f"recordings folder {rd}: exists and is not a folder")
    rd.mkdir(parents=True, exist_ok=True)
    if not os.access(rd, os.W_OK):
        raise UserError(f"recordings folder {rd}: not writable")
    return rd


def check_engine_args(args) -> None:
    """The engine and results options that only make sense together."""
    if args.ray_address and args.engine != "ray":
        raise UserError("--ray-address needs --engine ray")
    if args.ray_address and args.jobs:
        raise UserError("--jobs sizes a local Ray instance: on a cluster its CPUs decide")
    if args.resume and not args.results:
        raise UserError("--resume needs --results PATH.jsonl (the file to continue)")
    if args.engine == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise UserError(RAY_MISSING)


def cmd_sweep(args) -> int:
    if args.summary:
        return cmd_summary(args)
    scenario_folder(args.scenario_dir)
    modes = tuple(m for m, asked in ((False, args.no_memory), (True, args.memory)) if asked)
    check_engine_args(args)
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
    results_path = check_results_path(args.results, args.resume) if args.results else None
    options = RunOptions(
        args.scenario_dir,
        args.max_time,
        args.keep_overlapping,
        recordings_folder(args.recordings),
        args.record_all,
    )
    results = Results(results_path, args.resume) if results_path else None
    try:
        with Runner(args.engine, args.jobs, args.ray_address, options, results) as runner:
            rows = runner.run(settings)
    finally:
        if results is not None:
            results.close()
    if runner.resumed:
        print(f"resumed: {runner.resumed} of {len(rows)} runs taken from {results_path}")
    print_sweep(rows, args.paper, json_path)
    if results_path:
        print(f"results: {results_path}")
    return 0


def print_sweep(rows: list[dict], paper: bool, json_path: Path | None) -> None:
    print(format_table(rows))
    summary = summarize(rows)
    print()
    print(format_paper(rows) if paper else format_summary(summary))
    if json_path:
        atomic_write_text(json_path, json.dumps({"runs": rows, "summary": summary}, indent=1))
        print(f"json: {json_path}")


def cmd_summary(args) -> int:
    """The table and summary of a results file alone (`sweep --summary PATH.jsonl`)."""
    given = [
        o
        for o, v in (
            ("SCENARIO_OR_DIR", args.scenario),
            ("-t", args.threshold),
            ("--paper", args.paper),
            ("--results", args.results),
            ("--resume", args.resume),
            ("--recordings", args.recordings),
        )
        if v
    ]
    if given:
        raise UserError(f"--summary reads a results file alone: leave out {', '.join(given)}")
    json_path = check_writable(Path(args.json), "JSON output") if args.json else None
    path = Path(args.summary)
    if path.is_dir():
        raise UserError(f"results file {path}: is a directory")
    records, torn = read_records(path)
    if torn:
        warnings.warn(
            f"results file {path}: its last line is torn (a sweep killed while writing it); "
            "left out",
            stacklevel=1,
        )
    if not records:
        raise UserError(f"results file {path}: holds no runs")
    print_sweep(sorted(map(lean, records), key=_plan_order), False, json_path)
    return 0


def _plan_order(r: dict) -> tuple:
    """Scenario, baseline first, then the settings by name (a file's completion order
    is the engine's)."""
    return (str(r.get("scenario")), r.get("setting") != "baseline", str(r.get("setting")))


def run_or_error(fn, args) -> int:
    try:
        return fn(args)
    except (UserError, ThresholdError) as e:
        from .common import fail

        return fail(str(e))
