"""`occluscope tune`: the bisection on a real bundled family, checked by runs of its own;
the search's bookkeeping on given outcomes; families from folders; bad input."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from occluscope import scenarios
from occluscope.app.tune import Group, Probe, Search, groups_of

CLI = [sys.executable, "-m", "occluscope.app.cli"]


def cli(*args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=timeout)


def run_json(tmp: Path, scenario: str, limit: str, name: str) -> dict:
    out = tmp / f"{name}.json"
    r = cli("run", scenario, "-t", limit, "--json", out)
    assert r.returncode in (0, 1), r.stderr  # 1: the run collided
    return json.loads(out.read_text())


@pytest.mark.slow
def test_tune_finds_the_limit_that_avoids_the_hidden_collision(tmp_path: Path) -> None:
    """left-turn-cyclist: the tuned btn limit avoids the cyclist and its clear variant
    reaches the goal; 10 % looser collides or misses the goal (each checked by runs of
    their own), unless the search says it hit its bound. The table, the JSON and the
    plot agree."""
    doc_path, plot = tmp_path / "tune.json", tmp_path / "tune.svg"
    r = cli(
        "tune", "left-turn-cyclist", "--metric", "btn", "--scan", "3", "--tolerance", "0.05",
        "-j", "2", "--json", doc_path, "--plot", plot,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    (res,) = json.loads(doc_path.read_text())["tuned"]
    assert res["metric"] == "btn" and res["kind"] == "max"
    assert res["scenarios"] == {
        "hidden": ["left-turn-cyclist"],
        "must_reach_goal": ["left-turn-cyclist-clear"],
    }
    assert res["status"] in ("tuned", "bound"), res
    limit = res["limit"]
    hidden = run_json(tmp_path, "left-turn-cyclist", f"btn={limit}", "hidden")
    clear = run_json(tmp_path, "left-turn-cyclist-clear", f"btn={limit}", "clear")
    assert not hidden["collision"], hidden["outcome"]
    assert clear["goal_reached"], clear["outcome"]
    if res["status"] == "tuned":
        margin = res["margin"]["limit"]
        assert limit < margin <= limit * 1.05 + 1e-9 or margin - limit <= 0.005 + 1e-9
        m = res["margin"]
        assert m["collides"] == ["left-turn-cyclist"] or m["no_goal"] == ["left-turn-cyclist-clear"]
        looser = f"btn={limit * 1.1:.4g}"
        hit = run_json(tmp_path, "left-turn-cyclist", looser, "looser")
        goal = run_json(tmp_path, "left-turn-cyclist-clear", looser, "looser-clear")
        assert hit["collision"] or not goal["goal_reached"], (hit["outcome"], goal["outcome"])
        assert f"<= {limit:g}" in r.stdout and f"btn={margin:g} " in r.stdout
    else:
        assert limit == 3.0 and "hit its bound" in res["note"] and " bound " in r.stdout
    # the price, against the baseline of the clear variant
    assert res["time_lost_s"] is not None and res["time_lost_s"] >= -0.05
    assert res["monotone"] is True and "monotonicity broken" not in r.stdout  # safety
    tried = res["tried"]
    assert [t["limit"] for t in tried] == sorted(t["limit"] for t in tried)  # strictest first
    assert tried[0]["limit"] == 0.0 and tried[-1]["limit"] == 3.0
    svg = ET.parse(plot).getroot()
    circles = svg.findall(".//{http://www.w3.org/2000/svg}circle")
    assert len(circles) == len(tried) + 1  # every value tried, and the ring of the tuned one


def probes(search: Search, outcome: dict[float, tuple[bool, bool]]) -> None:
    """Give `search` the outcome of each limit: (hidden collides, clear reaches goal)."""
    for v, (hit, goal) in outcome.items():
        search.probes[v] = Probe(
            v,
            {
                "h": {"collision_hidden": hit, "goal_reached": False},
                "c": {"collision_hidden": False, "goal_reached": goal, "time_to_goal": 12.0 + v},
            },
        )


def family() -> Group:
    g = Group("f", {"h": "hidden", "c": "clear"})
    g.baseline = {  # a hidden variant is not held to the goal, even where its baseline got there
        "h": {"goal_reached": True, "time_to_goal": 10.0, "min_velocity": 4.0},
        "c": {"goal_reached": True, "time_to_goal": 11.0, "min_velocity": 5.0},
    }
    return g


def test_the_search_bisects_the_bracket_and_reports_broken_monotonicity() -> None:
    s = Search(family(), "dce", tolerance=0.05, scan=5)
    first = s.wanted()
    assert first == [20.0, 15.0, 10.0, 5.0, 0.0]  # minima: strictest (largest) first
    probes(s, {20.0: (False, True), 15.0: (False, True), 10.0: (False, True)})
    probes(s, {5.0: (True, True), 0.0: (True, True)})
    assert s.bracket() == (10.0, 5.0) and s.wanted() == [7.5]
    probes(s, {7.5: (False, True)})
    assert s.bracket() == (7.5, 5.0) and s.wanted() == [6.25]
    # a looser value safe where a stricter one collided: the tuned value stays below the
    # first collision, and the report says where monotonicity broke
    probes(s, {6.25: (True, True), 0.0: (False, True)})
    res = s.result()
    assert res["limit"] == 7.5 and res["margin"]["limit"] == 6.25
    assert res["monotone"] is False
    assert res["broken"] == ["h: safe at dce=0, collided at dce=6.25"]
    assert res["time_lost_s"] == pytest.approx(12.0 + 7.5 - 11.0)


def test_the_search_says_when_it_hits_a_bound_or_finds_nothing() -> None:
    s = Search(family(), "risk", tolerance=0.05, scan=3)
    assert s.wanted() == [0.0001, 0.01, 1.0]  # a log scale from the floor to 1
    probes(s, {0.0001: (False, True), 0.01: (False, True), 1.0: (False, True)})
    assert s.wanted() == [] and s.result()["status"] == "bound"
    s = Search(family(), "btn", tolerance=0.05, scan=2)
    probes(s, {0.0: (True, True), 3.0: (True, True)})
    assert s.wanted() == [] and s.result()["status"] == "none"
    s = Search(family(), "btn", tolerance=0.05, scan=2)
    probes(s, {0.0: (False, False), 3.0: (True, True)})
    r = s.result()
    assert r["status"] == "no_goal" and r["limit"] is None
    assert "the loosest safe btn=0 misses it in c" in r["note"]
    # reaching the goal is bounded too: the tuned value is the loosest safe one that
    # reaches it, the margin the next looser value tried (which misses it)
    s = Search(family(), "btn", tolerance=0.05, scan=2)
    probes(s, {0.0: (False, True), 0.4: (False, True), 0.45: (False, False)})
    probes(s, {0.5: (True, True), 3.0: (True, True)})
    assert s.bracket() == (0.4, 0.45) and s.wanted() == [0.425]
    probes(s, {0.1: (False, False)})  # a stricter value that misses the goal
    r = s.result()
    assert r["status"] == "tuned"
    assert r["margin"] == {"limit": 0.45, "collides": [], "no_goal": ["c"]}
    assert r["goal_not_monotone"] == ["c: reaches it at btn=0, misses it at btn=0.1"]


def test_folders_pair_files_into_families(tmp_path: Path) -> None:
    for stem, src in (
        ("a", "left-turn-cyclist"),
        ("a-clear", "left-turn-cyclist-clear"),
        ("b", "right-turn-pedestrian"),
    ):
        (tmp_path / f"{stem}.xml").write_bytes(scenarios.path_of(src).read_bytes())
    fams = groups_of([str(tmp_path)], None, per_family=True)
    roles = {g.name: {Path(k).stem: v for k, v in g.roles.items()} for g in fams}
    assert roles == {"a": {"a": "hidden", "a-clear": "clear"}, "b": {"b": "file"}}
    (whole,) = groups_of([str(tmp_path), "parked-cars-pedestrian"], None, per_family=False)
    assert whole.name == "all" and len(whole.roles) == 5
    assert whole.roles["parked-cars-pedestrian-clear"] == "clear"


BAD = {
    "no metric": (["left-turn-cyclist"], ["--metric"]),
    "unknown metric": (["left-turn-cyclist", "-m", "speed"], ["unknown metric 'speed'"]),
    "no scenario": (["-m", "btn"], ["at least one scenario"]),
    "unknown family": (["left-turn-bus", "-m", "btn"], ["unknown scenario 'left-turn-bus'"]),
    "tolerance": (["left-turn-cyclist", "-m", "btn", "--tolerance", "0"], ["--tolerance"]),
    "scan": (["left-turn-cyclist", "-m", "btn", "--scan", "1"], ["--scan 1"]),
    "reference untuned": (
        ["left-turn-cyclist", "-m", "btn", "--reference", "risk=0.01"],
        ["risk is not among the --metric"],
    ),
    "reference bad": (
        ["left-turn-cyclist", "-m", "risk", "--reference", "risk=2"],
        ["cannot exceed 1"],
    ),
    "plot not svg": (
        ["left-turn-cyclist", "-m", "btn", "--plot", "{tmp}/p.png"],
        ["must end in .svg"],
    ),
    "plot missing folder": (
        ["left-turn-cyclist", "-m", "btn", "--plot", "{tmp}/no/p.svg"],
        ["does not exist"],
    ),
    "resume alone": (["left-turn-cyclist", "-m", "btn", "--resume"], ["--results"]),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_tune_input_is_a_one_line_error(tmp_path: Path, name: str) -> None:
    args, needles = BAD[name]
    r = cli("tune", *[a.format(tmp=tmp_path) for a in args], timeout=60)
    assert "Traceback" not in r.stdout + r.stderr
    assert r.returncode == 2 and r.stdout == "", (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("occluscope: error: "), r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert list(tmp_path.iterdir()) == []
