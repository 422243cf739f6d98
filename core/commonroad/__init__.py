"""The scenario edge: CommonRoad XML in and out, the project's only importer of commonroad.

`load_world` reads a CommonRoad scenario (formats 2018b and 2020a) into a `World` (the
project's own types; nothing else touches commonroad-io); `write_world` writes a `World`
back as a schema-valid CommonRoad 2020a XML file. Every bad input raises `ScenarioError`
with one line naming the file and the problem. Rooms: `checks` (the XML pre-pass),
`read`, `write`, `common` (what they share).
"""

from .common import OPEN_END_STEP, ScenarioError, ScenarioWarning
from .read import load_world
from .write import write_world

__all__ = ["OPEN_END_STEP", "ScenarioError", "ScenarioWarning", "load_world", "write_world"]
