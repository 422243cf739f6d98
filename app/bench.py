"""`occluscope bench`: every stage timed on the bundled scenarios, beside the paper's figures.

Reports per stage (min, p25, median, p75, max in ms), scaling of the metrics with the
number of trajectories and of phantom predictions, closed-loop real-time factors with and
without recording, and the machine. No test asserts a time; targets are printed as such.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from occluscope import scenarios
from occluscope.core import allocator
from occluscope.core.assess import Thresholds, judge
from occluscope.core.metrics import evaluate, metric_names, synthetic_case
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
    "step": 15.0,  # full closed-loop step, median
    "real_time_factor": 10.0,  # each bundled scenario, at least
}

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


def bench(quick: bool = False, progress: bool = True) -> dict[str, Any]:
    names = [n for n in scenarios.names() if scenarios.path_of(n).is_file()]
    if not names:
        raise UserError("no bundled scenario files; run: occluscope generate")
    if quick:
        names = [n for n in names if not n.endswith("-clear")][:2]
    sizes_n = (100, 300, 1000) if quick else (100, 300, 1000, 3000)
    sizes_p = (1, 2, 4) if quick else (1, 2, 4, 8)
    repeat = 5 if quick else 20
    loop_runs = 1 if quick else 3
    work = len(names) * 2 + len(sizes_n) + len(sizes_p) + len(metric_names()) + 1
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
            }
        )
        rec.unlink(missing_ok=True)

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
        },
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
    runs = len(res["closed_loop"][0].get("wall_runs_s", [1])) if res["closed_loop"] else 0
    out.append(
        f"  (wall, RTF: median of {runs} run(s) per scenario, best: the fastest run; "
        "without writing the recording)"
    )
    rtf = [r["real_time_factor"] for r in res["closed_loop"] if r["real_time_factor"]]
    if rtf:
        met = sum(v >= TARGETS["real_time_factor"] for v in rtf)
        out.append(
            f"real-time factor >= {TARGETS['real_time_factor']:g}: lowest {min(rtf):.1f}, "
            f"met by {met} of {len(rtf)} scenarios"
        )
    out.append("")
    out.append(
        "targets (ms): "
        + "; ".join(
            f"{k} <= {t}: {v:.3f} {'ok' if v is not None and v <= t else 'MISSED'}"
            for k, (t, v) in res["targets_ms"].items()
        )
    )
    return "\n".join(out)


def cmd_bench(args) -> int:
    path = check_writable(Path(args.json), "JSON output") if args.json else None
    res = bench(quick=args.quick)
    print(format_report(res))
    if path:
        atomic_write_text(path, json.dumps(res, indent=1))
        print(f"json: {path}")
    return 0
