"""The command line on real bundled scenarios: run, sweep, scenarios, bench."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from occluscope import scenarios

CLI = [sys.executable, "-m", "occluscope.app.cli"]

RUN_KEYS = {
    "scenario",
    "thresholds",
    "occlusion",
    "dt",
    "steps",
    "outcome",
    "collision",
    "collision_step",
    "collision_with",
    "goal_reached",
    "min_velocity",
    "time_to_goal",
    "timing_ms",
    "per_step",
}
STEP_KEYS = {
    "step",
    "time",
    "x",
    "y",
    "s",
    "v",
    "a",
    "n_candidates",
    "n_feasible",
    "n_valid",
    "n_spawn_points",
    "n_phantoms",
    "intention",
    "phantoms",
    "visible_area",
    "occluded_area",
    "fallback",
    "detected",
    "chosen_metrics",
}


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def test_scenarios_lists_every_bundled_scenario() -> None:
    r = cli("scenarios")
    assert r.returncode == 0
    for name in scenarios.names():
        assert name in r.stdout
    assert "missing" not in r.stdout


def test_run_writes_the_documented_json(tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    r = cli(
        "run", "parked-cars-pedestrian", "-t", "harm=0.3", "--max-time", "3", "--json", str(out)
    )
    assert r.returncode == 0, r.stderr
    assert "outcome" in r.stdout and "time_limit" in r.stdout
    doc = json.loads(out.read_text())
    assert RUN_KEYS <= set(doc)
    assert doc["scenario"] == "parked-cars-pedestrian"
    assert doc["thresholds"] == {"harm": 0.3}
    assert doc["occlusion"] is True and doc["dt"] == pytest.approx(0.1)
    assert doc["outcome"] == "time_limit" and doc["steps"] == len(doc["per_step"])
    assert {"median", "max"} <= set(doc["timing_ms"]["step"])
    first = doc["per_step"][0]
    assert STEP_KEYS <= set(first)
    assert first["n_candidates"] >= first["n_feasible"] >= first["n_valid"] >= 0
    assert set(first["chosen_metrics"]) == {
        "ttc",
        "wttc",
        "ttce",
        "dce",
        "cp",
        "harm",
        "risk",
        "btn",
    }
    assert any(s["n_spawn_points"] > 0 for s in doc["per_step"])
    # Which phantoms were placed: on this straight street only pedestrians behind the
    # parked cars (no turn ahead, no moving vehicle), one entry per phantom.
    placed = [p for s in doc["per_step"] for p in s["phantoms"]]
    assert placed and all(set(p) == {"kind", "source", "x", "y"} for p in placed)
    assert {(p["kind"], p["source"]) for p in placed} == {("pedestrian", "static")}
    assert all(len(s["phantoms"]) == s["n_phantoms"] for s in doc["per_step"])
    assert {s["intention"] for s in doc["per_step"]} == {"straight"}
    assert all(25.0 < p["x"] < 90.0 and -4.5 < p["y"] < 0.0 for p in placed)


def test_run_of_a_collision_exits_1_and_records_the_obstacle(tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    r = cli("run", "left-turn-cyclist", "--no-occlusion", "--json", str(out))
    assert r.returncode == 1
    doc = json.loads(out.read_text())
    assert doc["collision"] is True and doc["collision_with"] == 201
    assert doc["collision_kind"] in ("ego_moving", "ego_stopped_in_conflict_zone")
    assert doc["occlusion"] is False
    assert doc["per_step"][-1]["chosen_metrics"] == {}
    assert all(s["phantoms"] == [] for s in doc["per_step"])  # none without the module


def test_sweep_prints_the_table_and_writes_runs(tmp_path: Path) -> None:
    out = tmp_path / "sweep.json"
    r = cli(
        "sweep",
        "parked-cars-pedestrian",
        "-t",
        "harm=0.3",
        "--max-time",
        "2",
        "-j",
        "2",
        "--json",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    assert "baseline" in r.stdout and "harm=0.3" in r.stdout
    runs = json.loads(out.read_text())["runs"]
    assert [x["thresholds"] for x in runs] == [{}, {"harm": 0.3}]
    for x in runs:
        assert {
            "scenario",
            "thresholds",
            "outcome",
            "collision",
            "goal_reached",
            "min_velocity",
            "time_to_goal",
        } <= set(x)


def test_run_with_the_memory_says_so_and_reports_what_it_saw_empty(tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    r = cli(
        "run", "left-turn-truck-clear", "-t", "risk=0.01", "--memory", "--max-time", "10",
        "--json", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "occlusion memory on" in r.stdout
    doc = json.loads(out.read_text())
    assert doc["memory"] is True
    assert "memory" in doc["timing_ms"]  # the stage's own timing, as every stage's
    areas = [s["seen_empty_area"] for s in doc["per_step"]]
    assert all(a >= 0 for a in areas) and max(areas) > 1.0
    off = tmp_path / "off.json"
    r = cli("run", "left-turn-truck-clear", "--no-memory", "--max-time", "1", "--json", str(off))
    doc = json.loads(off.read_text())
    assert doc["memory"] is False and "memory" not in doc["timing_ms"]
    assert all("seen_empty_area" not in s for s in doc["per_step"])


def test_sweep_runs_each_setting_with_and_without_the_memory(tmp_path: Path) -> None:
    out = tmp_path / "sweep.json"
    r = cli(
        "sweep", "left-turn-truck-clear", "-t", "risk=0.01", "--memory", "--no-memory",
        "--max-time", "1", "-j", "2", "--json", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    runs = json.loads(out.read_text())["runs"]
    assert [(x["setting"], x["memory"]) for x in runs] == [
        ("baseline", False),
        ("risk=0.01", False),
        ("risk=0.01, memory", True),
    ]
    assert "risk=0.01, memory" in r.stdout


def test_bench_quick_reports_every_part(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    r = cli("bench", "--quick", "--json", str(out), timeout=600)
    assert r.returncode == 0, r.stderr
    for word in (
        "machine:",
        "sensor",
        "phantoms",
        "metric alone",
        "closed loop",
        "compiled kernels",
        "targets",
    ):
        assert word in r.stdout
    doc = json.loads(out.read_text())
    assert [x["trajectories"] for x in doc["scaling_trajectories_ms"]] == [100, 300, 1000]
    assert doc["closed_loop"] and all(x["real_time_factor"] > 0 for x in doc["closed_loop"])
    assert all(x["real_time_factor_best_run"] >= x["real_time_factor"] for x in doc["closed_loop"])
    # one probe before the runs, one after each scenario, after the 3,000-candidate run,
    # the memory's runs, the scenario loading and the compile measurement, and one after
    # each scaling size
    probe = doc["speed_probe_ms"]
    assert len(probe["samples"]) == 1 + len(doc["closed_loop"]) + 4 + 3
    assert doc["closed_loop_3000"]["candidates_median"] >= 3000
    assert all(x["candidates_median"] >= 308 for x in doc["closed_loop"])
    cm = doc["compile_ms"]
    assert cm["cold"] is None and cm["warm"] > 0 and cm["kernels"] >= 10  # no cold in --quick
    assert cm["first_step_after_launch"] > 0
    for k in ("load 30 lanelets", "load 500 lanelets", "write 500 lanelets", "memory"):
        assert doc["stages_ms"][k]["median"] > 0
    assert doc["corpus"] is None
    assert doc["real_time_factor"]["scenarios"] == len(doc["closed_loop"])
    assert 0 < probe["min"] <= probe["median"] <= probe["max"]
    assert "machine speed probe" in r.stdout


def test_readme_metric_table_is_what_the_metrics_declare() -> None:
    from occluscope.app.common import metric_table

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert metric_table() in readme
    out = subprocess.run(
        [sys.executable, "-m", "occluscope.app.cli", "metrics"], capture_output=True, text=True
    )
    assert out.returncode == 0 and out.stdout.strip() == metric_table()


def test_sweep_of_a_folder_summarizes_outcomes(tmp_path: Path) -> None:
    """A folder is every *.xml in it; a bad file is a row with its error; the summary
    counts outcomes and collision kinds and names the slowest files."""
    folder = tmp_path / "files"
    folder.mkdir()
    for name in ("left-turn-cyclist", "right-turn-pedestrian-clear"):
        (folder / f"{name}.xml").write_bytes(scenarios.path_of(name).read_bytes())
    (folder / "broken.xml").write_text("<commonRoad")
    (folder / "notes.txt").write_text("not a scenario")
    out = tmp_path / "sweep.json"
    r = cli("sweep", str(folder), "--max-time", "2", "-j", "2", "--json", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert len(doc["runs"]) == 3  # the three XML files, baseline only
    assert sum("error" in x for x in doc["runs"]) == 1
    s = doc["summary"]["baseline"]
    assert s["runs"] == 3 and s["outcomes"]["error"] == 1 and sum(s["outcomes"].values()) == 3
    assert s["median_step_ms"] > 0 and len(s["slowest"]) == 2
    assert "collision kinds:" in r.stdout and "median step" in r.stdout
    empty = tmp_path / "empty"
    empty.mkdir()
    r = cli("sweep", str(empty))
    assert r.returncode == 2 and "holds no CommonRoad *.xml files" in r.stderr


def test_sweep_paper_prints_the_papers_table_beside_this_run(tmp_path: Path) -> None:
    out = tmp_path / "paper.json"
    r = cli(
        "sweep", "--paper", "left-turn-cyclist", "--max-time", "0.5", "-j", "2", "--json", str(out)
    )
    assert r.returncode == 0, r.stderr
    assert "The paper's table" in r.stdout and "collision column agrees in" in r.stdout
    rows = [ln for ln in r.stdout.splitlines() if ln.startswith("left-turn-cyclist ")]
    # the run table and the paper table: five settings each (baseline, btn 0.1/0.2, dce 1/2)
    assert len(rows) == 10 and any("3.053" in ln for ln in rows)
    assert {x["setting"] for x in json.loads(out.read_text())["runs"]} == {
        "baseline",
        "btn=0.1",
        "btn=0.2",
        "dce=1",
        "dce=2",
    }
    bad = cli("sweep", "--paper", "right-turn-pedestrian")
    assert bad.returncode == 2 and "has no 'right-turn-pedestrian'" in bad.stderr
    assert cli("sweep", "--paper", "-t", "risk=1").returncode == 2


def test_bench_corpus_takes_a_folder_and_survives_bad_files(tmp_path: Path) -> None:
    from occluscope.app.bench import corpus_steps

    folder = tmp_path / "files"
    folder.mkdir()
    (folder / "a.xml").write_bytes(scenarios.path_of("right-turn-pedestrian-clear").read_bytes())
    (folder / "broken.xml").write_text("<commonRoad")
    res = corpus_steps(folder, quick=True)
    assert res["files"] == 2 and res["failed"] == 1 and res["steps"] == 31
    ok = next(r for r in res["per_file"] if r["file"] == "a.xml")
    assert ok["steps"] == 31 and ok["median_ms"] > 0 and ok["candidates_median"] >= 308
    assert "error" in next(r for r in res["per_file"] if r["file"] == "broken.xml")
    r = cli("bench", "--quick", "--corpus", str(tmp_path / "nothing"))
    assert r.returncode == 2 and "not a folder" in r.stderr
