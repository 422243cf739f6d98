"""Bad input through the real command line: every broken file, option and
output path is one line on stderr naming the input and the problem, a non-zero exit code
(2 for user errors), never a traceback and never a partial output file.

Every case runs `occluscope` as a subprocess, on scenario files made here from the
generator's worlds (core.commonroad.write_world) and then corrupted."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import replace
from pathlib import Path

import numpy as np
import psutil
import pytest
import shapely

from occluscope.core import roads
from occluscope.core.commonroad import load_world, write_world
from occluscope.core.types import AgentType
from occluscope.core.world import Goal, Obstacle, PlanningProblem, World
from occluscope.scenarios.generate import BOX, LANE, build

EXE = Path(sys.executable).parent / "occluscope"
CMD = [str(EXE)] if EXE.is_file() else [sys.executable, "-m", "occluscope.app.cli"]


def cli(*args: str | Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "OCCLUSCOPE_DEBUG"}
    return subprocess.run(
        [*CMD, *map(str, args)], capture_output=True, text=True, timeout=timeout, env=env
    )


def one_line_error(r: subprocess.CompletedProcess, *needles: str, code: int = 2) -> str:
    """The run failed with `code` and exactly one stderr line holding every needle."""
    both = r.stdout + r.stderr
    assert "Traceback" not in both, both
    lines = r.stderr.strip().splitlines()
    assert r.returncode == code, (r.returncode, both)
    assert len(lines) == 1, r.stderr
    line = lines[0]
    assert line.startswith("occluscope"), line
    assert "error" in line, line
    for n in needles:
        assert n in line, (n, line)
    return line


def listing(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


# --------------------------------------------------------------------------- worlds


def city_grid(n: int = 17, block: float = 30.0) -> World:
    """n east-west and n north-south streets of n-1 lanelets each (2 n (n-1) lanelets,
    544 for n = 17) crossing in a grid: a drivable area with (n-1)^2 holes (blocks) that
    the sensor has to cast rays against. The ego drives east along the middle street."""
    lanelets, links, lid = {}, [], 1
    for axis in (0, 1):
        for j in range(n):
            prev = None
            for i in range(n - 1):
                start = (block * i, block * j) if axis == 0 else (block * j, block * i)
                heading = 0.0 if axis == 0 else np.pi / 2
                centre = roads.straight(start, heading, block, 5.0)
                lanelets[lid] = roads.make_lanelet(lid, centre, LANE)
                if prev is not None:
                    links.append((prev, lid))
                prev, lid = lid, lid + 1
    roads.connect(lanelets, links)
    road = roads.road_map(lanelets)
    y = block * (n // 2)
    parked = Obstacle(
        900001,
        AgentType.STATIC,
        "parkedVehicle",
        True,
        4.5,
        1.8,
        0,
        np.array([[block * 3 + 10, y + 3.0, 0.0, 0.0, 0.0]]),
    )
    goal = Goal(area=shapely.box(block * (n - 3), y - 1.5, block * (n - 2), y + 1.5))
    problem = PlanningProblem(900000, block + 5.0, y, 0.0, 8.0, 0.0, goal)
    return World("city-grid", "", 0.1, road, (parked,), problem)


def long_road(n: int = 40, length: float = 50.0) -> World:
    """A 2 km single lane: a run to its end takes minutes of simulated time."""
    lanelets = {
        i: roads.make_lanelet(i, roads.straight((length * (i - 1), 0.0), 0.0, length, 5.0), LANE)
        for i in range(1, n + 1)
    }
    roads.connect(lanelets, [(i, i + 1) for i in range(1, n)])
    end = length * n
    goal = Goal(area=shapely.box(end - 20, -1.5, end, 1.5))
    problem = PlanningProblem(900000, 5.0, 0.0, 0.0, 8.0, 0.0, goal)
    return World("long-road", "", 0.1, roads.road_map(lanelets), (), problem)


def _sub_first(pattern: str, repl: str, text: str, start: str | None = None) -> str:
    """Replace the first match of `pattern` (after the first `start`, if given)."""
    i = text.index(start) if start else 0
    head, tail = text[:i], text[i:]
    new, n = re.subn(pattern, repl, tail, count=1, flags=re.S)
    assert n == 1, pattern
    return head + new


def _lanelet(lid: int, left, right) -> str:
    def pts(ps) -> str:
        return "".join(f"<point><x>{x}</x><y>{y}</y></point>" for x, y in ps)

    return (
        f'<lanelet id="{lid}"><leftBound>{pts(left)}</leftBound>'
        f"<rightBound>{pts(right)}</rightBound><laneletType>urban</laneletType></lanelet>"
    )


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("scenarios")
    world = build("left-turn-cyclist")
    base = d / "base.xml"
    write_world(world, base)
    text = base.read_text()
    out = {"base": base, "missing": d / "no-such-file.xml", "folder": d}

    def put(name: str, content: str | bytes) -> None:
        p = d / f"{name}.xml"
        (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
        out[name] = p

    put("empty", "")
    put("blank", "  \n\t\n")
    put("not-xml", "scenario: left-turn\nlanes: 3\n")
    put("binary", bytes(range(256)) * 4)
    put("truncated", text[: len(text) // 2])
    put("truncated-tail", text[:-20])
    put("html", "<html><body><p>404 not found</p></body></html>")
    put("svg", '<?xml version="1.0"?><svg xmlns="http://www.w3.org/2000/svg"/>')
    put("no-problem", re.sub(r"<planningProblem.*?</planningProblem>", "", text, flags=re.S))
    put("no-lanelets", re.sub(r"<lanelet .*?</lanelet>", "", text, flags=re.S))
    # The goal on the south arm's outbound lane: no U-turn from the ego's inbound lane.
    unreachable = replace(
        world,
        problem=replace(
            world.problem,
            goal=replace(
                world.problem.goal,
                area=shapely.box(-LANE + 0.5, -BOX - 40, -0.5, -BOX - 30),
            ),
        ),
    )
    write_world(unreachable, d / "unreachable.xml")
    out["unreachable"] = d / "unreachable.xml"
    obst = "<dynamicObstacle"
    put("zero-length", _sub_first(r"<length>[^<]*</length>", "<length>0</length>", text, obst))
    put("neg-width", _sub_first(r"<width>[^<]*</width>", "<width>-1.8</width>", text, obst))
    put("nan-lanelet", _sub_first(r"<x>[^<]*</x>", "<x>nan</x>", text, "<lanelet "))
    put("inf-obstacle", _sub_first(r"<x>[^<]*</x>", "<x>inf</x>", text, obst))
    put("neg-inf-ego", _sub_first(r"<y>[^<]*</y>", "<y>-inf</y>", text, "<planningProblem"))
    put(
        "off-road",
        _sub_first(
            r"(<initialState>.*?<x>)[^<]*(</x>)", r"\g<1>500.0\g<2>", text, "<planningProblem"
        ),
    )
    # Degenerate lanelets beside an otherwise valid scenario: one of zero area (both
    # bounds equal), one self-intersecting (a bow tie).
    line = [(200.0, 0.0), (210.0, 0.0), (220.0, 0.0)]
    zero = _lanelet(9001, line, line)
    bow = _lanelet(9002, [(300, 2), (310, -2), (320, 2)], [(300, -2), (310, 2), (320, -2)])
    i = text.index("<lanelet ")
    put("degenerate-lanelets", text[:i] + zero + bow + text[i:])
    write_world(city_grid(), d / "city-grid.xml")
    out["city-grid"] = d / "city-grid.xml"
    write_world(long_road(), d / "long-road.xml")
    out["long-road"] = d / "long-road.xml"
    return out


# --------------------------------------------------------------------------- bad files

BAD_FILES = {
    # name: words the error line must hold besides the file name
    "missing": ["no such file"],
    "folder": ["is a directory"],
    "empty": ["file is empty"],
    "blank": ["file is empty"],
    "not-xml": ["not an XML file"],
    "binary": ["not an XML file"],
    "truncated": ["truncated or malformed XML"],
    "truncated-tail": ["truncated or malformed XML"],
    "html": ["not a CommonRoad scenario", "<html>"],
    "svg": ["not a CommonRoad scenario"],
    "no-problem": ["no planning problem"],
    "no-lanelets": ["no lanelets"],
    "zero-length": ["Obstacle 101", "zero or negative size"],
    "neg-width": ["Obstacle 101", "zero or negative size"],
    "nan-lanelet": ["NaN or infinite", "lanelet"],
    "inf-obstacle": ["NaN or infinite", "Obstacle 101"],
    "neg-inf-ego": ["NaN or infinite", "planningProblem"],
    "off-road": ["ego initial position", "off the drivable area"],
}


@pytest.mark.parametrize("name", list(BAD_FILES))
def test_bad_file_is_one_line_error(files, name):
    t = time.perf_counter()
    r = cli("run", files[name], "--max-time", "1", timeout=30)
    one_line_error(r, str(files[name]), *BAD_FILES[name])
    assert time.perf_counter() - t < 20  # an error, not a hang
    assert r.stdout == ""


def test_unreachable_goal_drives_on_with_a_one_line_warning(files):
    """No route reaches the goal: the run goes straight ahead (and can only end at its time
    limit), saying so in one line, instead of refusing the file."""
    r = cli("run", files["unreachable"], "--max-time", "1")
    assert r.returncode == 0 and "Traceback" not in r.stderr
    warn = [ln for ln in r.stderr.splitlines() if "cannot be reached" in ln]
    assert len(warn) == 1 and warn[0].startswith("occluscope: warning:")
    assert "lanelet graph" in warn[0] and "straight ahead" in warn[0]
    assert "outcome      time_limit" in r.stdout


def test_bad_file_in_sweep_and_serve(files, tmp_path):
    """A sweep survives a bad file: it becomes a row with its one-line error, the other
    files run; serve refuses the file named on its command line before listening."""
    out = tmp_path / "sweep.json"
    r = cli("sweep", files["base"], files["truncated"], "--max-time", "1", "--json", str(out))
    assert r.returncode == 0 and "Traceback" not in r.stderr + r.stdout
    errors = [ln for ln in r.stdout.splitlines() if ln.startswith("error: ")]
    assert errors and all(str(files["truncated"]) in ln for ln in errors)
    assert "truncated or malformed XML" in errors[0]
    runs = json.loads(out.read_text())["runs"]
    bad = [x for x in runs if x["scenario"] == str(files["truncated"])]
    assert bad and all("error" in x for x in bad)
    assert all("outcome" in x for x in runs if x["scenario"] == str(files["base"]))
    # serve checks the file named on the command line before it starts listening
    one_line_error(cli("serve", files["empty"], "--port", "0", timeout=30), "file is empty")


def test_degenerate_lanelets_are_skipped_or_repaired_and_the_run_works(files):
    p = files["degenerate-lanelets"]
    r = cli("run", p, "--max-time", "1")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stdout + r.stderr
    warns = r.stderr.strip().splitlines()
    assert len(warns) == 2, r.stderr  # one line per problem
    assert all(w.startswith("occluscope: warning: ") and str(p) in w for w in warns), warns
    assert "lanelet 9001 skipped" in warns[0] and "zero area" in warns[0]
    assert "lanelet 9002" in warns[1] and "self-intersecting" in warns[1]
    assert "outcome      time_limit" in r.stdout and "steps        11" in r.stdout


def test_500_lanelets_load_and_run(files):
    p = files["city-grid"]
    world = load_world(p)
    assert len(world.road.lanelets) == 544
    assert len(world.road.drivable.interiors) == 16 * 16  # every block a hole
    t = time.perf_counter()
    r = cli("run", p, "--max-time", "1", "--json", p.with_suffix(".json"), timeout=60)
    took = time.perf_counter() - t
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    summary = json.loads(p.with_suffix(".json").read_text())
    assert "outcome      time_limit" in r.stdout and summary
    assert took < 30, took


# --------------------------------------------------------------------------- options

BAD_OPTIONS = {
    # name: (arguments after the command, words in the error)
    "threshold unknown": (["run", "{base}", "-t", "foo=1"], ["unknown threshold 'foo'"]),
    "threshold negative": (["run", "{base}", "-t", "cp=-1"], ["threshold cp", "negative"]),
    "threshold cp>1": (["run", "{base}", "-t", "cp=2"], ["threshold cp", "cannot exceed 1"]),
    "threshold nan": (["run", "{base}", "-t", "cp=nan"], ["threshold cp", "NaN"]),
    "threshold inf": (["run", "{base}", "-t", "ttc=inf"], ["threshold ttc", "finite"]),
    "threshold text": (["run", "{base}", "-t", "harm=high"], ["threshold harm", "'high'"]),
    "threshold no =": (["run", "{base}", "-t", "cp"], ["'cp'", "NAME=VALUE"]),
    "sweep threshold": (
        ["sweep", "{base}", "-t", "cp=0.1,2"],
        ["threshold cp", "cannot exceed 1"],
    ),
    "port -1": (["serve", "--port", "-1"], ["--port", "-1", "0..65535"]),
    "port 70000": (["serve", "--port", "70000"], ["--port", "70000", "0..65535"]),
    "port text": (["serve", "--port", "http"], ["--port", "'http'", "not an integer"]),
    "host unknown": (
        ["serve", "--host", "no-such-host.invalid", "--port", "0"],
        ["host 'no-such-host.invalid'", "cannot resolve"],
    ),
    "host not local": (
        ["serve", "--host", "192.0.2.1", "--port", "0"],
        ["cannot listen on 192.0.2.1:0"],
    ),
    "scenario-dir missing": (
        ["serve", "--scenario-dir", "{tmp}/nowhere", "--port", "0"],
        ["scenario folder", "no such folder"],
    ),
    "run scenario-dir missing": (
        ["run", "{base}", "--scenario-dir", "{tmp}/nowhere"],
        ["scenario folder", "no such folder"],
    ),
    "sweep scenario-dir missing": (
        ["sweep", "{base}", "--scenario-dir", "{tmp}/nowhere"],
        ["scenario folder", "no such folder"],
    ),
    "jobs 0": (["sweep", "{base}", "--jobs", "0"], ["--jobs", "at least 1"]),
    "jobs -2": (["sweep", "{base}", "-j", "-2"], ["--jobs", "at least 1"]),
    "jobs text": (["sweep", "{base}", "--jobs", "many"], ["--jobs", "'many'"]),
    "max-time 0": (["run", "{base}", "--max-time", "0"], ["--max-time", "'0'", "positive"]),
    "max-time -1": (["run", "{base}", "--max-time", "-1"], ["--max-time", "'-1'", "positive"]),
    "max-time nan": (["run", "{base}", "--max-time", "nan"], ["--max-time", "positive"]),
    "max-time inf": (["sweep", "{base}", "--max-time", "inf"], ["--max-time", "positive"]),
    "unknown scenario": (["run", "no-such-scenario"], ["unknown scenario 'no-such-scenario'"]),
    "unknown command": (["frobnicate"], ["invalid choice", "'frobnicate'"]),
    "no command": ([], ["COMMAND"]),
    "unknown option": (["run", "{base}", "--fast"], ["unrecognized arguments: --fast"]),
    "memory and no memory": (
        ["run", "{base}", "--memory", "--no-memory"],
        ["--no-memory", "not allowed with argument --memory"],
    ),
    "memory without occlusion": (
        ["run", "{base}", "--memory", "--no-occlusion"],
        ["--memory needs the occlusion module"],
    ),
    "sweep memory without limits": (
        ["sweep", "{base}", "--memory"],
        ["--memory", "give -t"],
    ),
}


@pytest.mark.parametrize("name", list(BAD_OPTIONS))
def test_bad_option_is_one_line_error(files, tmp_path, name):
    args, needles = BAD_OPTIONS[name]
    args = [a.format(base=files["base"], tmp=tmp_path) for a in args]
    one_line_error(cli(*args, timeout=30), *needles)


def test_busy_port(files):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    port = s.getsockname()[1]
    try:
        r = cli("serve", files["base"], "--port", str(port), timeout=30)
    finally:
        s.close()
    one_line_error(r, f"port {port}", "already in use")


UNWRITABLE = {
    # name: (command, option, target relative to the test folder, words in the error)
    "json in a missing folder": ("run", "--json", "nodir/out.json", ["folder", "does not exist"]),
    "json is a folder": ("run", "--json", "adir", ["is a directory"]),
    "record in a missing folder": (
        "run",
        "--record",
        "nodir/out.rrd",
        ["recording", "does not exist"],
    ),
    "record is a folder": ("run", "--record", "dir.rrd", ["recording", "is a directory"]),
    "record not .rrd": ("run", "--record", "out.txt", ["recording", "must end in .rrd"]),
    "sweep json is a folder": ("sweep", "--json", "adir", ["JSON output", "is a directory"]),
    "sweep json missing folder": ("sweep", "--json", "nodir/x.json", ["does not exist"]),
    "sweep recordings is a file": (
        "sweep",
        "--recordings",
        "afile",
        ["recordings folder", "not a folder"],
    ),
}


@pytest.mark.parametrize("name", list(UNWRITABLE))
def test_unwritable_output_is_an_error_before_the_run(files, tmp_path, name):
    command, option, rel, needles = UNWRITABLE[name]
    (tmp_path / "adir").mkdir()
    (tmp_path / "dir.rrd").mkdir()
    (tmp_path / "afile").write_text("keep me")
    before = listing(tmp_path)
    target = tmp_path / rel
    t = time.perf_counter()
    r = cli(command, files["base"], "--max-time", "1", option, target, timeout=30)
    one_line_error(r, str(target), *needles)
    assert r.stdout == ""  # failed before the run, printed no summary
    assert time.perf_counter() - t < 15
    assert listing(tmp_path) == before  # nothing written, no temporary file left
    assert not list((tmp_path / "adir").iterdir()) and not list((tmp_path / "dir.rrd").iterdir())
    assert (tmp_path / "afile").read_text() == "keep me"


def test_outputs_are_written_when_all_is_well(files, tmp_path):
    """The counterpart of the failures above: json and recording land, nothing else."""
    r = cli(
        "run",
        files["base"],
        "--max-time",
        "1",
        "--json",
        tmp_path / "out.json",
        "--record",
        tmp_path / "out.rrd",
    )
    assert r.returncode == 0, r.stderr
    assert listing(tmp_path) == {"out.json", "out.rrd"}
    assert json.loads((tmp_path / "out.json").read_text())["outcome"] == "time_limit"


# --------------------------------------------------------------------------- nothing lost


def _cpu_seconds(proc: psutil.Process) -> float:
    t = proc.cpu_times()
    return t.user + t.system


def _interrupt_when_busy(p: subprocess.Popen, cpu: float = 1.5, timeout: float = 30.0):
    """SIGINT once the process has spent `cpu` s of CPU (past its imports, mid-run)."""
    proc = psutil.Process(p.pid)
    end = time.monotonic() + timeout
    while time.monotonic() < end and p.poll() is None:
        family = [proc, *proc.children(recursive=True)]
        busy = 0.0
        for q in family:
            try:
                busy += _cpu_seconds(q)
            except psutil.NoSuchProcess:
                pass
        if busy >= cpu:
            break
        time.sleep(0.05)
    assert p.poll() is None, "the run ended before it could be interrupted"
    children = proc.children(recursive=True)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err), children


def test_interrupted_run_leaves_no_partial_file(files, tmp_path):
    (tmp_path / "old.json").write_text('{"old": true}')
    args = [
        *CMD,
        "run",
        str(files["long-road"]),
        "--max-time",
        "120",
        "--json",
        str(tmp_path / "out.json"),
        "--record",
        str(tmp_path / "out.rrd"),
    ]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    r, _ = _interrupt_when_busy(p)
    one_line_error(r, "interrupted", code=130)
    assert listing(tmp_path) == {"old.json"}
    # an existing target is left as it was
    p = subprocess.Popen(
        [*args[:-4], "--json", str(tmp_path / "old.json")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    r, _ = _interrupt_when_busy(p)
    one_line_error(r, "interrupted", code=130)
    assert listing(tmp_path) == {"old.json"}
    assert (tmp_path / "old.json").read_text() == '{"old": true}'


def test_ctrl_c_while_the_kernels_compile_still_interrupts(tmp_path):
    """numba swallows a KeyboardInterrupt that arrives while it compiles (the first run
    after an install compiles for about 20 s): Ctrl-C then must still end the run."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))  # an empty cache: cold
    env.pop("OCCLUSCOPE_NO_JIT", None)
    args = [*CMD, "run", "left-turn-cyclist", "--json", str(tmp_path / "out.json")]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    r, _ = _interrupt_when_busy(p, cpu=8.0)  # mid-compile (a cold one takes ~25 s)
    one_line_error(r, "interrupted", code=130)
    assert not (tmp_path / "out.json").exists()


def test_interrupted_sweep_stops_its_workers(files, tmp_path):
    rec = tmp_path / "rec"
    p = subprocess.Popen(
        [
            *CMD,
            "sweep",
            str(files["long-road"]),
            "-t",
            "cp=0.2,0.5",
            "--max-time",
            "120",
            "-j",
            "2",
            "--json",
            str(tmp_path / "out.json"),
            "--recordings",
            str(rec),
            "--record-all",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t = time.perf_counter()
    r, workers = _interrupt_when_busy(p, cpu=2.5)
    assert time.perf_counter() - t < 40
    one_line_error(r, "interrupted", code=130)
    assert len(workers) >= 2
    gone, alive = psutil.wait_procs(workers, timeout=5)
    assert not alive, alive
    assert listing(tmp_path) == {"rec"} and listing(rec) == set()


def test_failing_writers_leave_nothing(files, tmp_path, monkeypatch, capsys):
    """In-process: the recording writer interrupted half way, the JSON writer hitting a
    full disk. Neither leaves a file (nor a temporary one) at the target."""
    from occluscope.app import cli as cli_mod
    from occluscope.app import record

    real = record.log_run

    def interrupted(rec, run):
        real(rec, run)
        rec.flush()
        assert any(p.name.endswith(".tmp") for p in tmp_path.iterdir())  # half written
        raise KeyboardInterrupt

    monkeypatch.setattr(record, "log_run", interrupted)
    base = ["run", str(files["base"]), "--max-time", "1"]
    code = cli_mod.main([*base, "--record", str(tmp_path / "out.rrd")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 130 and err == ["occluscope: error: interrupted"]
    assert listing(tmp_path) == set()
    monkeypatch.undo()

    def disk_full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("occluscope.app.common.os.fsync", disk_full)
    code = cli_mod.main([*base, "--json", str(tmp_path / "out.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert str(tmp_path / "out.json") in err[0] and "No space left" in err[0]
    assert listing(tmp_path) == set()


def test_an_unexpected_bug_is_one_line_too(files, tmp_path):
    """A bug (here: a sitecustomize that breaks the simulation) is one line, exit 1."""
    (tmp_path / "sitecustomize.py").write_text(
        "import occluscope.core.simulation as s\n"
        "def boom(*a, **k):\n"
        "    raise ZeroDivisionError('planted bug')\n"
        "s.simulate = boom\n"
    )
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    env.pop("OCCLUSCOPE_DEBUG", None)
    r = subprocess.run(
        [*CMD, "run", str(files["base"]), "--max-time", "1"],
        capture_output=True,
        text=True,
        env=env,
        timeout=30,
    )
    one_line_error(r, "internal error", "ZeroDivisionError", "planted bug", code=1)
    env["OCCLUSCOPE_DEBUG"] = "1"
    r = subprocess.run(
        [*CMD, "run", str(files["base"]), "--max-time", "1"],
        capture_output=True,
        text=True,
        env=env,
        timeout=30,
    )
    assert r.returncode == 1 and "Traceback" in r.stderr  # developers can still see it
    shutil.rmtree(tmp_path / "__pycache__", ignore_errors=True)


def test_serve_binds_localhost_prints_the_url_and_stops_on_ctrl_c(files):
    p = subprocess.Popen(
        [*CMD, "serve", str(files["base"]), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = p.stdout.readline()
        m = re.search(r"http://127\.0\.0\.1:(\d+)", line)
        assert m, line
        port = int(m.group(1))
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
            s.sendall(b"garbage\r\n\r\n")  # a broken client: no traceback in the log
        time.sleep(0.3)
        listening = [
            c.laddr
            for c in psutil.Process(p.pid).net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN
        ]
        assert {a.ip for a in listening} == {"127.0.0.1"}, listening
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert "Traceback" not in out + err and "stopped" in out
