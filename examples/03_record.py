"""03 - write a Rerun recording of a closed-loop run and read it back.

A recording holds what the inspector shows (the same layers under the same names), on
the timelines `step` and `sim_time`, plus plots and the event log: the file users share
when a run fails. Open it with `rerun FILE.rrd` (the viewer ships with rerun-sdk).

Run: python examples/03_record.py [SCENARIO] [OUT.rrd]
"""

import sys
import tempfile
from pathlib import Path

import rerun as rr

from occluscope import scenarios
from occluscope.app.record import write_recording
from occluscope.core.assess import Thresholds
from occluscope.core.commonroad import load_world
from occluscope.core.simulation import SimConfig, simulate


def main(argv: list[str]) -> int:
    name = argv[0] if argv else "left-turn-cyclist"
    out = Path(argv[1]) if len(argv) > 1 else Path(tempfile.mkdtemp()) / f"{name}.rrd"
    world = load_world(scenarios.path_of(name) if name in scenarios.names() else name)
    run = simulate(world, SimConfig(thresholds=Thresholds(risk=0.01), max_time=5.0))
    path = write_recording(run, out)
    print(f"{name}: {run.outcome}, {len(run.frames)} steps -> {path} ({path.stat().st_size} bytes)")

    # reopen it with rerun's own reader: which entities does the file hold?
    reader = rr.chunk.RrdReader(str(path))
    paths = sorted(reader.stream().collect().schema().entity_paths())
    layers = sorted({p.split("/")[1] for p in paths if p.count("/") >= 2})
    print(f"{len(paths)} entities; layers and groups: {', '.join(layers)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
