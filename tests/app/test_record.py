"""Recordings of real short runs, read back with rerun's own reader."""

from __future__ import annotations

import collections
import subprocess
import sys
from pathlib import Path

import pytest
import rerun as rr

from occluscope.app import record
from occluscope.app.common import UserError
from occluscope.layers import all_frame_drawables, static_drawables
from occluscope.layers.rerun_sink import entity_paths

RERUN = Path(sys.executable).parent / "rerun"


@pytest.fixture(scope="module")
def run():
    from occluscope.core.simulation import SimConfig, simulate
    from occluscope.scenarios.generate import build

    return simulate(build("left-turn-cyclist"), SimConfig(max_time=2.0))


@pytest.fixture(scope="module")
def rrd(run, tmp_path_factory):
    return record.write_recording(run, tmp_path_factory.mktemp("rec") / "run.rrd")


def read(path: Path):
    reader = rr.chunk.RrdReader(path)
    rows: collections.Counter[str] = collections.Counter()
    static: set[str] = set()
    timelines: set[str] = set()
    for c in reader.stream():
        if c.is_static:
            static.add(c.entity_path)
        else:
            rows[c.entity_path] += c.num_rows
            timelines.update(c.timeline_names)
    return reader, rows, static, timelines


def test_expected_entities_and_rows(run, rrd):
    reader, rows, static, timelines = read(rrd)
    assert len(reader.recordings()) == 1
    assert {"step", "sim_time"} <= timelines
    for p in entity_paths(static_drawables(run)):
        assert "/" + p in static
    assert "/meta" in static
    per_step = entity_paths(all_frame_drawables(run.frames[0], run.config))
    assert "trajectories/valid" in per_step and "visibility/visible/outline" in per_step
    n = len(run.frames)
    for p in per_step + ["plots/motion/velocity", "plots/counts/valid"]:
        assert rows["/" + p] == n, p
    n_events = sum(len(f.events) for f in run.frames)
    assert rows["/events"] == n_events


def test_blueprint_present(rrd):
    reader = rr.chunk.RrdReader(rrd)
    assert len(reader.blueprints()) >= 1


def test_rerun_verify_accepts(rrd):
    out = subprocess.run(
        [str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr


def test_no_temporary_files_left(rrd):
    assert sorted(p.name for p in rrd.parent.iterdir()) == ["run.rrd"]


def test_unwritable_path_is_user_error(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        record.check_recording_path(tmp_path / "missing" / "x.rrd")
    (tmp_path / "d.rrd").mkdir()
    with pytest.raises(UserError, match="directory"):
        record.check_recording_path(tmp_path / "d.rrd")
    with pytest.raises(UserError, match=".rrd"):
        record.check_recording_path(tmp_path / "x.txt")


def test_failure_mid_write_leaves_no_partial_file(run, tmp_path, monkeypatch):
    target = tmp_path / "fail.rrd"
    target.write_bytes(b"previous")
    calls = {"n": 0}
    real = record.rerun_sink.ColumnLog.add

    def flaky(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("disk on fire")
        return real(self, *a, **kw)

    monkeypatch.setattr(record.rerun_sink.ColumnLog, "add", flaky)
    with pytest.raises(RuntimeError, match="disk on fire"):
        record.write_recording(run, target)
    assert target.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["fail.rrd"]


def test_recording_bytes_readable(run, tmp_path):
    data = record.recording_bytes(run)
    p = tmp_path / "b.rrd"
    p.write_bytes(data)
    reader, rows, static, _ = read(p)
    assert "/road/lanelets" in static
    assert rows["/ego/body"] == len(run.frames)
    assert reader.blueprints()


def test_metadata(run):
    meta = record.run_metadata(run)
    assert meta["scenario"] == "left-turn-cyclist"
    assert meta["occluscope_version"] == record.version() != ""
    assert "date" in meta and "thresholds" in meta


def test_recordings_are_readable_by_others(rrd, tmp_path):
    import os
    import stat

    from occluscope.app.common import atomic_write_text

    assert stat.S_IMODE(os.stat(rrd).st_mode) == 0o644  # run --record, sweep --recordings
    atomic_write_text(tmp_path / "summary.json", "{}")  # --json goes the same way
    assert stat.S_IMODE(os.stat(tmp_path / "summary.json").st_mode) == 0o644
