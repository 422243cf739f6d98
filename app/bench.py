"""`occluscope bench`: every stage timed on the bundled scenarios, beside the paper's figures.

Reports per stage (min, p25, median, p75, max in ms; scenario loading included), scaling of
the metrics with the number of trajectories and of phantom predictions, closed-loop
real-time factors with and without recording, a closed loop with 3,000 candidates per
step, the compiled kernels' first-call cost (cold: compiled into a fresh cache; warm:
loaded from it; and how soon a run's first step starts after launch), optionally the
median step over a folder of CommonRoad files (`--corpus DIR`), and the machine. No test
asserts a time; targets are printed as such.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from occluscope import scenarios
from occluscope.core import allocator
from occluscope.core.assess import Thresholds, judge
from occluscope.core.metrics import evaluate, metric_names, synthetic_case
from occluscope.core.planner import PlannerConfig
from occluscope.core.simulation import SimConfig, simulate

from .common import Progress, UserError, atomic_write_text, check_writable, load_scenario

# The paper's runtime tables (12th-gen i7-1270P laptop): per trajectory against about two
# phantoms for metrics; per timestep for the perception stages. Median (max) in ms.
PAPER = {
    "sensor": "16.2 (27.2) per step",
    "spawn": "7.1 (7.8) per step",
    "phantoms": "110 (183) vehicle, 0.39 (0.57) pedestrian, per step",
    "metric:cp": "0.79 (1.83) per trajectory",
    "metric:dce": "4.33 (10.6) per trajectory",
    "metric:ttc": "0.08 (0.15) per trajectory",
    "metric:harm": "0.18 (0.41) per trajectory (HR)",
    "metric:btn": "15.5 (40.8) per trajectory",
}

TARGETS = {
    "observe": 5.0,  # sensor model + spawn points + phantom prediction, median per step
    "metrics+verdict 1000x30x4": 10.0,
    "step": 8.0,  # full closed-loop step on the bundled scenarios, median
    "corpus step": 12.0,  # full closed-loop step over a folder of real files, median
    "step 3000 candidates": 30.0,  # full closed-loop step with 3,000 candidates, median
    "first step after launch": 1500.0,  # `occluscope run`, kernels in a warm cache
    "real_time_factor": 10.0,  # each bundled scenario, at least
    "memory": 1.0,  # the occlusion memory's own stage, median per step
}

# 8 x 25 x 15 = 3,000 candidates per step (plus the loop's extra ones)
PLANNER_3000 = PlannerConfig(n_t=8, n_v=25, n_d=15)

# Limits that make the ego react to blind spots in every bundled scenario.
BENCH_THRESHOLDS = {"risk": 0.01}


def _stats(v: list[float] | np.ndarray) -> dict[str, float]:
    a = np.asarray(v, dtype=float)
    if a.size == 0:
        return {}
    q = np.percentile(a, [0, 25, 50, 75, 100])
    return {
        k: round(float(x), 4)
        for k, x in zip(("min", "p25", "median", "p75", "max"), q, strict=True)
    }


def machine() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "platform": platform.platform(),
        "allocator_tuned": allocator.tune(),
    }


def _time(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return out


_PROBE_BIG = np.linspace(0.0, 1.0, 100_000)
_PROBE_SMALL = np.linspace(0.0, 1.0, 31)


def speed_probe() -> float:
    """ms of a fixed numpy workload (large sin/multiply passes plus a few hundred tiny
    calls, the two kinds of work a step is made of), best of 3. Sampled through a run, it
    shows how much the machine's own speed drifted while the numbers were taken."""
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(4):
            np.sin(_PROBE_BIG) * _PROBE_BIG
        for _ in range(200):
            np.sin(_PROBE_SMALL) + _PROBE_SMALL
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def bench(quick: bool = False, progress: bool = True, corpus: str | None = None) -> dict[str, Any]:
    names = [n for n in scenarios.names() if scenarios.path_of(n).is_file()]
    if not names:
        raise UserError("no bundled scenario files; run: occluscope generate")
    if quick:
        names = [n for n in names if not n.endswith("-clear")][:2]
    sizes_n = (100, 300, 1000) if quick else (100, 300, 1000, 3000)
    sizes_p = (1, 2, 4) if quick else (1, 2, 4, 8)
    repeat = 5 if quick else 20
    loop_runs = 1 if quick else 3
    work = len(names) * 3 + len(sizes_n) + len(sizes_p) + len(metric_names()) + 4 + bool(corpus)
    bar = Progress(work, "bench") if progress else None

    def tick(note: str) -> None:
        if bar:
            bar.advance(note=note)

    stages: dict[str, list[float]] = {}
    probe: list[float] = [speed_probe()]
    loop: list[dict[str, Any]] = []
    frames_for_metrics = []
    tmp = Path(tempfile.mkdtemp(prefix="occluscope-bench-"))
    from .record import write_recording

    for name in names:
        world = load_scenario(name)
        cfg = SimConfig(
            thresholds=Thresholds.from_mapping(BENCH_THRESHOLDS), max_time=6.0 if quick else None
        )
        # the median of a few runs: single runs on a shared 2-core machine scatter by 30 %
        walls = []
        for _ in range(loop_runs):
            t0 = time.perf_counter()
            run = simulate(world, cfg)
            walls.append(time.perf_counter() - t0)
        wall = float(np.median(walls))
        probe.append(speed_probe())
        tick(f"{name}")
        cands = [f.candidates.n for f in run.frames]
        for f in run.frames:
            for k, v in f.timings.items():
                stages.setdefault(k, []).append(v)
            stages.setdefault("observe", []).append(
                f.timings.get("sensor", 0)
                + f.timings.get("spawn", 0)
                + f.timings.get("phantoms", 0)
                + f.timings.get("perceive", 0)
            )
        frames_for_metrics += [f for f in run.frames if f.predictions.n][:: 5 if quick else 2]
        t0 = time.perf_counter()
        rec = tmp / f"{name}.rrd"
        write_recording(run, rec)
        rec_s = time.perf_counter() - t0
        tick(f"{name} recording")
        sim_time = run.duration
        stages.setdefault("recording per step", []).append(rec_s * 1e3 / max(len(run.frames), 1))
        loop.append(
            {
                "scenario": name,
                "steps": len(run.frames),
                "simulated_s": round(sim_time, 2),
                "wall_s": round(wall, 3),
                "wall_runs_s": [round(w, 3) for w in walls],
                "real_time_factor": round(sim_time / wall, 1) if wall > 0 else None,
                "real_time_factor_best_run": round(sim_time / min(walls), 1),
                "wall_with_recording_s": round(wall + rec_s, 3),
                "real_time_factor_with_recording": round(sim_time / (wall + rec_s), 1),
                "recording_s": round(rec_s, 3),
                "recording_mb": round(rec.stat().st_size / 1e6, 2),
                "outcome": run.outcome,
                "candidates_median": int(np.median(cands)) if cands else 0,
                "candidates_max": int(max(cands, default=0)),
            }
        )
        rec.unlink(missing_ok=True)

    # The occlusion memory's own stage: each scenario once more with the memory on.
    for name in names:
        cfg = SimConfig(
            thresholds=Thresholds.from_mapping(BENCH_THRESHOLDS),
            max_time=6.0 if quick else None,
            memory=True,
        )
        run = simulate(load_scenario(name), cfg)
        stages.setdefault("memory", []).extend(f.timings["memory"] for f in run.frames)
        tick(f"{name} memory")
    probe.append(speed_probe())
    # The closed loop with 3,000 candidates per step, on the first scenario.
    big = closed_loop_3000(names[0], quick)
    probe.append(speed_probe())
    tick("3000 candidates")
    for k, v in scenario_loading(tmp, quick).items():
        stages[k] = v
    probe.append(speed_probe())
    tick("scenario loading")
    compile_ms = kernel_compile_ms(names[0], quick)
    probe.append(speed_probe())
    tick("compile")
    corpus_res = corpus_steps(Path(corpus), quick) if corpus else None
    if corpus_res is not None:
        probe.append(speed_probe())
        tick("corpus")

    # Each metric alone on real frames (per step and per trajectory).
    per_metric: dict[str, dict[str, Any]] = {}
    ego = SimConfig().ego
    for m in metric_names():
        times, per_traj = [], []
        for f in frames_for_metrics:
            dt_ms = min(
                _time(
                    lambda f=f, m=m: evaluate(f.candidates, f.predictions, ego, [m]),
                    2 if quick else 3,
                )
            )
            times.append(dt_ms)
            per_traj.append(dt_ms / max(f.candidates.n, 1))
        per_metric[m] = {"per_step": _stats(times), "per_trajectory": _stats(per_traj)}
        tick(f"metric {m}")

    # Scaling on the synthetic case.
    scaling_n, scaling_p = [], []
    th = Thresholds(risk=0.01, btn=0.5, dce=1.0)
    for n in sizes_n:
        tr, pr, eg = synthetic_case(n=n, t=30, p=4)
        table = evaluate(tr, pr, eg)
        ts = _time(lambda tr=tr, pr=pr, eg=eg: judge(evaluate(tr, pr, eg), th), repeat)
        scaling_n.append(
            {
                "trajectories": n,
                "phantoms": 4,
                "steps": 30,
                **_stats(ts),
                "valid": int(judge(table, th).valid.sum()),
            }
        )
        probe.append(speed_probe())
        tick(f"scaling n={n}")
    for p in sizes_p:
        tr, pr, eg = synthetic_case(n=1000, t=30, p=p)
        ts = _time(lambda tr=tr, pr=pr, eg=eg: evaluate(tr, pr, eg), repeat)
        scaling_p.append({"trajectories": 1000, "phantoms": p, "steps": 30, **_stats(ts)})
        tick(f"scaling p={p}")
    tr, pr, eg = synthetic_case(n=1000, t=30, p=4)
    table = evaluate(tr, pr, eg)
    judge_ms = _time(lambda: judge(table, th), repeat * 5)
    tick("verdict")
    if bar:
        bar.close()

    target_metrics = next(r["median"] for r in scaling_n if r["trajectories"] == 1000)
    rtf = [r["real_time_factor"] for r in loop if r["real_time_factor"]]
    rtf_rec = [r["real_time_factor_with_recording"] for r in loop]
    return {
        "machine": machine(),
        "quick": quick,
        "scenarios": names,
        "thresholds": BENCH_THRESHOLDS,
        "stages_ms": {k: _stats(v) for k, v in sorted(stages.items())},
        "metrics_ms": per_metric,
        "verdict_ms_1000": _stats(judge_ms),
        "scaling_trajectories_ms": scaling_n,
        "scaling_phantoms_ms": scaling_p,
        "closed_loop": loop,
        "closed_loop_3000": big,
        "compile_ms": compile_ms,
        "corpus": corpus_res,
        "speed_probe_ms": {"samples": [round(v, 3) for v in probe], **_stats(probe)},
        "paper_ms": PAPER,
        "targets_ms": {
            "observe (median per step)": [
                TARGETS["observe"],
                _stats(stages.get("observe", [])).get("median"),
            ],
            "metrics+verdict 1000x30x4 (median)": [
                TARGETS["metrics+verdict 1000x30x4"],
                target_metrics,
            ],
            "full step (median)": [TARGETS["step"], _stats(stages.get("step", [])).get("median")],
            "corpus step (median)": [
                TARGETS["corpus step"],
                corpus_res["step_ms"].get("median") if corpus_res else None,
            ],
            "step with 3000 candidates (median)": [
                TARGETS["step 3000 candidates"],
                big["step_ms"].get("median"),
            ],
            "first step after launch": [
                TARGETS["first step after launch"],
                compile_ms.get("first_step_after_launch"),
            ],
            "memory (median per step)": [
                TARGETS["memory"],
                _stats(stages.get("memory", [])).get("median"),
            ],
        },
        "real_time_factor": {
            "target": TARGETS["real_time_factor"],
            "met": sum(v >= TARGETS["real_time_factor"] for v in rtf),
            "met_with_recording": sum(v >= TARGETS["real_time_factor"] for v in rtf_rec),
            "scenarios": len(loop),
        },
    }


def closed_loop_3000(name: str, quick: bool) -> dict[str, Any]:
    """Step times of one scenario planned with the 3,000-candidate grid."""
    world = load_scenario(name)
    cfg = SimConfig(
        planner=PLANNER_3000,
        thresholds=Thresholds.from_mapping(BENCH_THRESHOLDS),
        max_time=2.0 if quick else 6.0,
    )
    run = simulate(world, cfg)
    cands = [f.candidates.n for f in run.frames]
    return {
        "scenario": name,
        "steps": len(run.frames),
        "candidates_median": int(np.median(cands)),
        "step_ms": _stats([f.timings["step"] for f in run.frames]),
    }


def _grid_world(nx: int, ny: int):
    """A bundled scenario's world on a grid of ny parallel lanes of nx lanelets of 25 m
    (linked along and across), without obstacles."""
    from occluscope.core import roads

    lanelets = {}
    for j in range(ny):
        for i in range(nx):
            lid = 1 + j * nx + i
            centre = roads.straight((25.0 * i, 3.5 * j), 0.0, 25.0, step=5.0)
            lanelets[lid] = roads.make_lanelet(lid, centre, 3.5)
    roads.connect(
        lanelets, [(1 + j * nx + i, 2 + j * nx + i) for j in range(ny) for i in range(nx - 1)]
    )
    roads.neighbours(
        lanelets, [(1 + j * nx + i, 1 + (j + 1) * nx + i) for j in range(ny - 1) for i in range(nx)]
    )
    from occluscope.core.world import Goal

    base = load_scenario(scenarios.names()[0])
    goal = Goal(lanelets=(nx,), time=(0.0, 20.0), velocity=(0.0, 15.0))
    problem = replace(base.problem, x=5.0, y=0.0, heading=0.0, v=8.0, time=0.0, goal=goal)
    return replace(base, road=roads.road_map(lanelets), obstacles=(), problem=problem)


def scenario_loading(tmp: Path, quick: bool) -> dict[str, list[float]]:
    """ms to write and to load a CommonRoad file of a 30- and a 500-lanelet network."""
    from occluscope.core.commonroad import load_world, write_world

    out: dict[str, list[float]] = {}
    for nx, ny in ((10, 3), (25, 20)):
        world = _grid_world(nx, ny)
        n = len(world.road.lanelets)
        path = tmp / f"grid-{n}.xml"
        out[f"write {n} lanelets"] = _time(
            lambda w=world, p=path: write_world(w, p), 1 if quick else 3
        )
        load_world(path)  # imports and caches outside the timing
        out[f"load {n} lanelets"] = _time(lambda p=path: load_world(p), 2 if quick else 5)
        path.unlink(missing_ok=True)
    return out


_COMPILE_PROBE = """
import time
t0 = time.perf_counter()
import numba
t1 = time.perf_counter()
from occluscope.core.metrics import _jit
s = _jit.warm_up()
print(round((t1 - t0) * 1e3, 1), round(s * 1e3, 1), len(_jit.KERNELS))
"""

_FIRST_STEP = """
import os, sys, time
from occluscope.app.cli import main
from occluscope.core import simulation
real = simulation.steps
def steps(*a, **k):
    it = real(*a, **k)
    try:
        frame = next(it)
    except StopIteration as e:
        return e.value
    sys.stderr.write(f"FIRST-STEP {time.time() - frame.timings['step'] / 1e3}\\n")
    yield frame
    return (yield from it)
simulation.steps = steps
main(["run", sys.argv[1], "--max-time", "0.3"])
"""


def _first_step_ms(name: str, env: dict[str, str]) -> float | None:
    """ms from launching a process that runs `occluscope run NAME` to the start of its
    first closed-loop step."""
    t0 = time.time()
    r = subprocess.run(
        [sys.executable, "-c", _FIRST_STEP, name],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    for line in r.stderr.splitlines():
        if line.startswith("FIRST-STEP "):
            return round((float(line.split()[1]) - t0) * 1e3, 1)
    return None


def kernel_compile_ms(name: str, quick: bool) -> dict[str, Any]:
    """First-call cost of the compiled kernels, each in a fresh process: cold (compiled
    into an empty cache folder; not in --quick, where it would take most of the minute),
    warm (loaded from that cache, or in --quick from the usual one, which this bench has
    just filled; best of two), the import of numba, and how soon `occluscope run` starts
    its first step on a warm cache (best of two)."""
    env = {k: v for k, v in os.environ.items() if k != "OCCLUSCOPE_NO_JIT"}

    def probe() -> list[float]:
        r = subprocess.run(
            [sys.executable, "-c", _COMPILE_PROBE],
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
            check=True,
        )
        return [float(x) for x in r.stdout.split()]

    with tempfile.TemporaryDirectory(prefix="occluscope-numba-") as cache:
        cold = None
        if not quick:
            env["NUMBA_CACHE_DIR"] = cache
            cold = probe()[1]
        results = [probe() for _ in range(2)]
        imp, warm, count = min(r[0] for r in results), min(r[1] for r in results), results[0][2]
        first = [_first_step_ms(name, env) for _ in range(2)]
    first = [v for v in first if v is not None]
    return {
        "kernels": int(count),
        "cold": cold,
        "warm": warm,
        "numba_import": imp,
        "first_step_after_launch": min(first) if first else None,
    }


def corpus_steps(folder: Path, quick: bool) -> dict[str, Any]:
    """Closed-loop step times over every *.xml in folder (the bench's limits; in --quick
    the first 3 s of each): the median over all steps, per file its steps, median and
    outcome, or the error that stopped it."""
    from occluscope.core.commonroad import load_world

    files = sorted(folder.glob("*.xml"))
    if not files:
        raise UserError(f"--corpus {folder}: no *.xml files")
    steps_all: list[float] = []
    rows = []
    cfg = SimConfig(
        thresholds=Thresholds.from_mapping(BENCH_THRESHOLDS), max_time=3.0 if quick else None
    )
    for path in files:
        row: dict[str, Any] = {"file": path.name}
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                run = simulate(load_world(path), cfg)
        except Exception as e:  # noqa: BLE001 - a bad file is a row, not the end
            row["error"] = f"{type(e).__name__}: {' '.join(str(e).split())[:160]}"
            rows.append(row)
            continue
        st = [f.timings["step"] for f in run.frames]
        steps_all += st
        row.update(
            steps=len(st),
            median_ms=round(float(np.median(st)), 3) if st else None,
            candidates_median=int(np.median([f.candidates.n for f in run.frames])) if st else 0,
            outcome=run.outcome,
        )
        rows.append(row)
    return {
        "folder": str(folder),
        "files": len(files),
        "failed": sum("error" in r for r in rows),
        "steps": len(steps_all),
        "step_ms": _stats(steps_all),
        "per_file": rows,
    }


def _growth(rows: list[dict], key: str) -> str:
    """Time per unit of the scaled quantity, relative to the smallest size."""
    base = rows[0]["median"] / rows[0][key]
    return ", ".join(f"{r[key]}: x{(r['median'] / r[key]) / base:.2f}" for r in rows)


def format_report(res: dict[str, Any]) -> str:
    m = res["machine"]
    out = [
        f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}",
        f"scenarios: {', '.join(res['scenarios'])} (limits {res['thresholds']})",
    ]
    pr = res.get("speed_probe_ms")
    if pr:
        out.append(
            f"machine speed probe (fixed numpy work, {len(pr['samples'])} samples through the "
            f"run): min {pr['min']:.2f}, median {pr['median']:.2f}, max {pr['max']:.2f} ms "
            f"(slowest / fastest = {pr['max'] / pr['min']:.2f})"
        )
    out.append("")
    out.append(f"{'stage [ms]':24}{'min':>9}{'p25':>9}{'median':>9}{'p75':>9}{'max':>9}  paper")
    for k, s in res["stages_ms"].items():
        out.append(
            f"{k:24}"
            + "".join(f"{s[q]:9.3f}" for q in ("min", "p25", "median", "p75", "max"))
            + f"  {PAPER.get(k, '')}"
        )
    out.append("")
    out.append(
        f"{'metric alone [ms/step]':24}{'min':>9}{'p25':>9}{'median':>9}{'p75':>9}"
        f"{'max':>9}  per trajectory (median) | paper"
    )
    for k, d in res["metrics_ms"].items():
        s = d["per_step"]
        if not s:
            continue
        out.append(
            f"{k:24}"
            + "".join(f"{s[q]:9.3f}" for q in ("min", "p25", "median", "p75", "max"))
            + f"  {d['per_trajectory']['median']:.5f} | {PAPER.get('metric:' + k, '-')}"
        )
    out.append(f"verdict (1000 trajectories): median {res['verdict_ms_1000']['median']:.4f} ms")
    out.append("")
    out.append("all metrics + verdict vs trajectories (30 steps, 4 phantom predictions):")
    for r in res["scaling_trajectories_ms"]:
        out.append(
            f"  N={r['trajectories']:5}  median {r['median']:8.3f} ms  "
            f"({r['median'] / r['trajectories'] * 1e3:.2f} us per trajectory)"
        )
    out.append(
        "  cost per trajectory relative to N=100: "
        + _growth(res["scaling_trajectories_ms"], "trajectories")
    )
    out.append("all metrics vs phantom predictions (1000 trajectories):")
    for r in res["scaling_phantoms_ms"]:
        out.append(f"  P={r['phantoms']:2}  median {r['median']:8.3f} ms")
    out.append(
        "  cost per prediction relative to P=1: " + _growth(res["scaling_phantoms_ms"], "phantoms")
    )
    out.append("")
    out.append(
        f"{'closed loop':30}{'steps':>6}{'sim s':>7}{'wall s':>8}{'RTF':>7}{'best':>6}"
        f"{'RTF+rec':>9}{'rec MB':>8}  outcome"
    )
    for r in res["closed_loop"]:
        out.append(
            f"{r['scenario']:30}{r['steps']:6}{r['simulated_s']:7.1f}{r['wall_s']:8.2f}"
            f"{r['real_time_factor']:7.1f}{r['real_time_factor_best_run']:6.1f}"
            f"{r['real_time_factor_with_recording']:9.1f}{r['recording_mb']:8.2f}  {r['outcome']}"
        )
    big = res.get("closed_loop_3000")
    if big:
        out.append(
            f"  {big['scenario']} with {big['candidates_median']} candidates per step: median "
            f"step {big['step_ms']['median']:.2f} ms over {big['steps']} steps"
        )
    runs = len(res["closed_loop"][0].get("wall_runs_s", [1])) if res["closed_loop"] else 0
    out.append(
        f"  (wall, RTF: median of {runs} run(s) per scenario, best: the fastest run; "
        "without writing the recording)"
    )
    rtf = [r["real_time_factor"] for r in res["closed_loop"] if r["real_time_factor"]]
    if rtf:
        met = sum(v >= TARGETS["real_time_factor"] for v in rtf)
        rec = res.get("real_time_factor", {}).get("met_with_recording")
        out.append(
            f"real-time factor >= {TARGETS['real_time_factor']:g}: lowest {min(rtf):.1f}, "
            f"met by {met} of {len(rtf)} scenarios"
            + (f" ({rec} with recording)" if rec is not None else "")
        )
    cm = res.get("compile_ms")
    if cm:
        first = cm.get("first_step_after_launch")
        out.append(
            f"compiled kernels ({cm['kernels']}): cold "
            + ("not measured (--quick)" if cm["cold"] is None else f"{cm['cold'] / 1e3:.1f} s")
            + f" (compiled into an empty cache), warm {cm['warm'] / 1e3:.2f} s (loaded from "
            f"it), numba's import "
            f"{cm['numba_import'] / 1e3:.2f} s; `occluscope run` starts its first step "
            + (f"{first / 1e3:.2f} s after launch" if first is not None else "(not measured)")
        )
    co = res.get("corpus")
    if co:
        st = co["step_ms"]
        out.append(
            f"corpus {co['folder']}: {co['files']} files ({co['failed']} failed), {co['steps']} "
            f"steps, step median {st.get('median', float('nan')):.2f} ms, p75 "
            f"{st.get('p75', float('nan')):.2f}, max {st.get('max', float('nan')):.2f}"
        )
        slow = sorted(
            (r for r in co["per_file"] if r.get("median_ms") is not None),
            key=lambda r: -r["median_ms"],
        )[:3]
        if slow:
            out.append(
                "  slowest: " + ", ".join(f"{r['file']} {r['median_ms']:.1f} ms" for r in slow)
            )
    out.append("")
    out.append(
        "targets (ms): "
        + "; ".join(
            f"{k} <= {t:g}: "
            + ("not measured" if v is None else f"{v:.3f} {'ok' if v <= t else 'MISSED'}")
            for k, (t, v) in res["targets_ms"].items()
        )
    )
    return "\n".join(out)


def cmd_bench(args) -> int:
    path = check_writable(Path(args.json), "JSON output") if args.json else None
    corpus = getattr(args, "corpus", None)
    if corpus and not Path(corpus).is_dir():
        raise UserError(f"--corpus {corpus}: not a folder")
    res = bench(quick=args.quick, corpus=corpus)
    print(format_report(res))
    if path:
        atomic_write_text(path, json.dumps(res, indent=1))
        print(f"json: {path}")
    return 0
