"""Sweeps on both engines, results files and resuming: real runs of bundled scenarios, a
real local Ray instance (2 CPUs), a real `ray start` cluster on the loopback interface,
and a sweep killed with SIGKILL."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest

from occluscope import scenarios
from occluscope.app.results import TIMING_FIELDS, read_records, without_timing

CLI = [sys.executable, "-m", "occluscope.app.cli"]
FAMILY = ("right-turn-pedestrian", "right-turn-pedestrian-clear")  # short runs


def cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=timeout)


def one_line_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert "Traceback" not in r.stdout + r.stderr, r.stderr
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("occluscope"), r.stderr
    assert "error: " in lines[0], r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


def folder_of(tmp: Path, *names: str, broken: bool = False) -> Path:
    d = tmp / "files"
    d.mkdir()
    for n in names:
        (d / f"{n}.xml").write_bytes(scenarios.path_of(n).read_bytes())
    if broken:
        (d / "broken.xml").write_text("<commonRoad")
    return d


def comparable(records: list[dict]) -> list[dict]:
    """By run, without timings, recordings by file name (the folders differ)."""
    out = []
    for r in without_timing(records):
        if "recording" in r:
            r["recording"] = Path(r["recording"]).name
        out.append(r)
    return sorted(out, key=lambda r: (r.get("run_id") or "", r["scenario"]))


def test_ray_sweep_gives_the_local_pools_outcomes(tmp_path: Path) -> None:
    """The same runs on a local Ray instance of 2 CPUs as in the process pool: the same
    results lines (timings aside), errors named by the user's path, recordings written
    by the driver from the bytes the Ray workers return."""
    files = folder_of(tmp_path, *FAMILY, broken=True)
    out = {}
    for engine in ("local", "ray"):
        res = tmp_path / f"{engine}.jsonl"
        rec = tmp_path / f"rec-{engine}"
        r = cli(
            "sweep", files, "-t", "risk=0.01", "-t", "btn=0.5", "--max-time", "3",
            "-j", "2", "--engine", engine, "--results", res, "--recordings", rec,
            "--json", tmp_path / f"{engine}.json",
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        assert "Traceback" not in r.stderr
        records, torn = read_records(res)
        assert not torn and len(records) == 9  # 3 files x (baseline, risk, btn)
        out[engine] = (records, sorted(p.name for p in rec.iterdir()), r.stdout)
    (local, local_rec, _), (ray, ray_rec, ray_out) = out["local"], out["ray"]
    assert comparable(ray) == comparable(local)
    assert all(f in r for r in ray if "error" not in r for f in TIMING_FIELDS)
    errors = [r["error"] for r in ray if "error" in r]
    assert len(errors) == 3 and all(str(files / "broken.xml") in e for e in errors), errors
    assert "occluscope-" not in " ".join(errors)  # never the worker's private copy
    # every run that did not reach the goal in 3 s is recorded, on both engines alike
    assert ray_rec == local_rec and len(ray_rec) == 6
    assert all((tmp_path / "rec-ray" / n).stat().st_size > 0 for n in ray_rec)
    # the summary printed at the end is the same (the step times aside)
    summary = {e: json.loads((tmp_path / f"{e}.json").read_text())["summary"] for e in out}
    for s in summary.values():
        for v in s.values():
            v.pop("median_step_ms"), v.pop("slowest")
    assert summary["ray"] == summary["local"]
    assert "collision kinds:" in ray_out and "median step" in ray_out


def _lines(path: Path) -> list[bytes]:
    return path.read_bytes().splitlines(keepends=True) if path.exists() else []


def test_killed_sweep_resumes_to_the_same_results(tmp_path: Path) -> None:
    """SIGKILL a sweep once some runs are written (its pool workers die with it), tear
    its last line as a kill during a write would, resume: the results file ends as an
    uninterrupted sweep's (order and timings aside), the lines written before the kill
    kept as they were; --summary prints the sweep's summary from the file alone."""
    files = folder_of(tmp_path, *FAMILY)
    sweep = [files, "-t", "cp=0.1,0.2,0.5", "-t", "risk=0.01,0.1", "--max-time", "3", "-j", "2"]
    full = tmp_path / "full.jsonl"
    r = cli("sweep", *sweep, "--results", full, "--json", tmp_path / "full.json")
    assert r.returncode == 0, r.stderr
    total = len(_lines(full))
    assert total == 12

    part = tmp_path / "part.jsonl"
    p = subprocess.Popen(
        [*CLI, "sweep", *map(str, sweep), "--results", str(part)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    proc = psutil.Process(p.pid)
    workers: list[psutil.Process] = []
    while p.poll() is None and len(_lines(part)) < 2:
        workers = proc.children(recursive=True) or workers
        time.sleep(0.01)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    assert p.returncode == -signal.SIGKILL, "the sweep ended before it was killed"
    _, alive = psutil.wait_procs(workers, timeout=10)
    assert workers and not alive, alive
    before = _lines(part)
    assert 2 <= len(before) < total
    with open(part, "ab") as f:  # a write the kill cut short
        f.write(before[-1][: len(before[-1]) // 2])

    r = cli("sweep", *sweep, "--results", part)
    one_line_error(r, str(part), "exists", "--resume")
    r = cli("sweep", *sweep, "--results", part, "--resume")
    assert r.returncode == 0, r.stderr
    assert f"resumed: {len(before)} of {total} runs taken from {part}" in r.stdout
    after = _lines(part)
    assert after[: len(before)] == before  # kept as written
    assert comparable(read_records(part)[0]) == comparable(read_records(full)[0])

    # the summary again, from the results file alone
    r = cli("sweep", "--summary", full, "--json", tmp_path / "again.json")
    assert r.returncode == 0, r.stderr
    again = json.loads((tmp_path / "again.json").read_text())
    first = json.loads((tmp_path / "full.json").read_text())
    assert again["summary"] == first["summary"]
    assert comparable(again["runs"]) == comparable(first["runs"])
    assert "collision kinds:" in r.stdout and "risk=0.1:" in r.stdout


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_cluster():
    """An existing Ray cluster as `ray start` makes one (2 CPUs, loopback only; its
    folder short: Ray's socket paths must fit in 107 bytes)."""
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="ray-", dir="/tmp")
    ray = Path(sys.executable).with_name("ray")
    head = subprocess.Popen(
        [
            str(ray),
            "start",
            "--head",
            "--block",
            "--num-cpus",
            "2",
            "--port",
            str(port),
            "--node-ip-address",
            "127.0.0.1",
            "--include-dashboard",
            "false",
            "--disable-usage-stats",
            "--temp-dir",
            temp,
        ],  # fmt: skip
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"},
    )
    try:
        for _ in range(1200):  # until the head listens (or has failed)
            assert head.poll() is None, "ray start failed"
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.1)
        yield f"127.0.0.1:{port}"
    finally:
        head.terminate()  # `ray start --block` stops its cluster on SIGTERM
        head.wait(timeout=60)
        shutil.rmtree(temp, ignore_errors=True)


def test_sweep_on_an_existing_ray_cluster(tmp_path: Path, ray_cluster: str) -> None:
    """--ray-address: the runs go to the cluster; the files are sent to it and the
    recordings come back (no shared folder); the cluster is left running."""
    out = tmp_path / "runs.jsonl"
    rec = tmp_path / "rec"
    r = cli(
        "sweep", FAMILY[1], "-t", "risk=0.01", "--max-time", "1", "--engine", "ray",
        "--ray-address", ray_cluster, "--results", out, "--recordings", rec,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    records, _ = read_records(out)
    assert [x["outcome"] for x in records] == ["time_limit", "time_limit"]
    assert len(list(rec.iterdir())) == 2
    again = cli(
        "sweep", FAMILY[1], "--max-time", "1", "--engine", "ray", "--ray-address", ray_cluster
    )
    assert again.returncode == 0, again.stderr  # still there for the next driver


BAD = {
    # name: (arguments, words in the one-line error)
    "resume without results": (["{base}", "--resume"], ["--resume needs --results"]),
    "results not jsonl": (["{base}", "--results", "{tmp}/r.json"], ["must end in .jsonl"]),
    "results in a missing folder": (["{base}", "--results", "{tmp}/no/r.jsonl"], ["not exist"]),
    "address without ray": (["{base}", "--ray-address", "auto"], ["needs --engine ray"]),
    "address refused": (
        ["{base}", "--engine", "ray", "--ray-address", "127.0.0.1:{port}"],
        ["no Ray cluster answers there"],
    ),
    "address malformed": (
        ["{base}", "--engine", "ray", "--ray-address", "nowhere"],
        ["expected HOST:PORT"],
    ),
    "jobs on a cluster": (
        ["{base}", "--engine", "ray", "--ray-address", "auto", "-j", "2"],
        ["--jobs sizes a local Ray instance"],
    ),
    "engine unknown": (["{base}", "--engine", "spark"], ["invalid choice: 'spark'"]),
    "summary with scenarios": (["{base}", "--summary", "{tmp}/r.jsonl"], ["leave out"]),
    "summary missing": (["--summary", "{tmp}/none.jsonl"], ["no such file"]),
    "summary of a sweep json": (["--summary", "{tmp}/sweep.json"], ["line 1", "not a"]),
    "summary of a folder": (["--summary", "{tmp}"], ["is a directory"]),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_engine_and_results_options_are_one_line_errors(tmp_path: Path, name: str) -> None:
    (tmp_path / "sweep.json").write_text(json.dumps({"runs": [], "summary": {}}, indent=1))
    args, needles = BAD[name]
    args = [a.format(base=FAMILY[1], tmp=tmp_path, port=_free_port()) for a in args]
    before = sorted(p.name for p in tmp_path.iterdir())
    one_line_error(cli("sweep", *args, timeout=60), *needles)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_engine_ray_without_ray_says_how_to_install_it(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['ray'] = None\n"  # as if the extra were not installed
        "from occluscope.app.cli import main\n"
        f"sys.exit(main(['sweep', {FAMILY[1]!r}, '--engine', 'ray']))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    one_line_error(r, "pip install 'occluscope[ray]'")


def test_the_same_file_under_two_names_is_one_run(tmp_path: Path) -> None:
    """A run is its file's content and its configuration: a copy runs once, is listed
    under both names, and a resumed sweep of the copy alone takes it from the file."""
    data = scenarios.path_of(FAMILY[1]).read_bytes()
    (tmp_path / "a.xml").write_bytes(data)
    (tmp_path / "b.xml").write_bytes(data)
    out = tmp_path / "runs.jsonl"
    r = cli("sweep", tmp_path, "--max-time", "0.5", "-j", "1", "--results", out)
    assert r.returncode == 0, r.stderr
    (rec,) = read_records(out)[0]
    assert Path(rec["scenario"]).name == "a.xml"
    table = [ln.split()[0] for ln in r.stdout.splitlines() if ln.startswith(("a ", "b "))]
    assert table == ["a", "b"]
    (tmp_path / "a.xml").unlink()
    r = cli("sweep", tmp_path / "b.xml", "--max-time", "0.5", "--results", out, "--resume")
    assert r.returncode == 0, r.stderr
    assert f"resumed: 1 of 1 runs taken from {out}" in r.stdout
    assert len(read_records(out)[0]) == 1
    # another configuration of the same file is another run
    r = cli("sweep", tmp_path / "b.xml", "--max-time", "0.6", "--results", out, "--resume")
    assert r.returncode == 0 and "resumed:" not in r.stdout, r.stdout
    assert len(read_records(out)[0]) == 2
