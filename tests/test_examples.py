"""The examples for planner authors run as a user runs them, and say what they should."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def run(script: str, *args: str, cwd: Path | None = None) -> str:
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_every_example_is_tested() -> None:
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == [
        "01_observe.py",
        "02_bring_your_own_planner.py",
        "03_record.py",
    ]


def test_observe_prints_phantoms_and_verdicts(tmp_path: Path) -> None:
    out = run("01_observe.py", cwd=tmp_path)  # from any folder
    assert "pedestrian behind turn" in out
    assert "True" in out and "dce" in out


def test_readme_library_example_is_01_observe() -> None:
    """The README shows exactly the example's code (after its docstring)."""
    readme = (ROOT / "README.md").read_text()
    shown = re.search(r"```python\n(.*?)```", readme, re.S).group(1).strip()
    code = (EXAMPLES / "01_observe.py").read_text().split('"""', 2)[2].strip()
    assert shown == code


def test_bring_your_own_planner_drives_the_loop() -> None:
    out = run("02_bring_your_own_planner.py", "left-turn-cyclist-clear", "0.01")
    assert "left-turn-cyclist-clear: goal_reached" in out


def test_own_planner_slows_down_for_the_occlusion_limit() -> None:
    """The example planner's decisions go through the occlusion module: with R_max = 0.01
    it drives slower near the hidden cyclist than with a limit that admits everything."""

    def min_speed(limit: str) -> float:
        out = run("02_bring_your_own_planner.py", "left-turn-cyclist", limit)
        return float(re.search(r"min speed (\d+\.\d+) m/s", out).group(1))

    assert min_speed("0.01") < min_speed("1") - 1.0


def test_record_writes_and_reopens(tmp_path: Path) -> None:
    out = run("03_record.py", "left-turn-cyclist", str(tmp_path / "run.rrd"))
    assert (tmp_path / "run.rrd").stat().st_size > 0
    assert "trajectories" in out and "phantoms" in out and "visibility" in out
