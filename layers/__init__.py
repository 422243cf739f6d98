"""Visual layers: pure functions from frames (and the static world) to drawables.

    static_drawables(run)            # or (world, reference_path): the road layer
    frame_drawables(frame, config)   # {layer name: [drawables]} for one step

Drawable names are "<layer>/<part>"; the viser scene and the rerun entity paths use them
as they are. Nothing here imports a renderer.
"""

from __future__ import annotations

from typing import Any

from .conflict_zones import conflict_drawables
from .drawables import Drawable, Labels
from .ego import ego_drawables
from .labels import layout
from .memory import memory_drawables
from .obstacles import obstacle_drawables
from .phantoms import phantom_drawables
from .road import road_drawables
from .spawn_points import spawn_drawables
from .trajectories import trajectory_drawables
from .visibility import visibility_drawables

LAYERS: tuple[str, ...] = (
    "road",
    "visibility",
    "conflict_zones",
    "memory",
    "spawn_points",
    "phantoms",
    "trajectories",
    "obstacles",
    "ego",
)
FRAME_LAYERS: tuple[str, ...] = LAYERS[1:]


def static_drawables(run_or_world: Any, ref: Any = None) -> list[Drawable]:
    """The road layer of a Run, of a (World, ReferencePath) pair or of World and ref."""
    if hasattr(run_or_world, "frames") and hasattr(run_or_world, "world"):
        return road_drawables(run_or_world.world, run_or_world.reference)
    if isinstance(run_or_world, tuple):
        world, ref = run_or_world
        return road_drawables(world, ref)
    return road_drawables(run_or_world, ref)


def frame_drawables(frame: Any, config: Any = None) -> dict[str, list[Drawable]]:
    """Every per-step layer of one Frame. `config` (a SimConfig) gives the ego size and the
    sensor range; defaults apply without it. Labels of all layers are laid out together,
    so that none prints over another."""
    ego_params = getattr(config, "ego", None)
    sensor = getattr(getattr(config, "perception", None), "sensor", None)
    radius = getattr(sensor, "radius", None)
    fov = getattr(sensor, "fov", 360.0)
    layers = {
        "visibility": visibility_drawables(frame.visibility, radius, fov),
        "conflict_zones": conflict_drawables(getattr(frame, "zones", None)),
        "memory": memory_drawables(frame),
        "spawn_points": spawn_drawables(frame.spawn),
        "phantoms": phantom_drawables(frame.predictions),
        "trajectories": trajectory_drawables(
            frame.candidates, frame.feasible, frame.collision_free, frame.valid, frame.chosen
        ),
        "obstacles": obstacle_drawables(frame.obstacles, frame.detected),
        "ego": ego_drawables(frame.ego, ego_params, frame.events, frame.candidates, frame.chosen),
    }
    where = [(layer, i) for layer, ds in layers.items() for i, d in enumerate(ds)]
    where = [(layer, i) for layer, i in where if isinstance(layers[layer][i], Labels)]
    placed = layout([layers[layer][i] for layer, i in where])
    for (layer, i), d in zip(where, placed, strict=True):
        layers[layer][i] = d
    return layers


def all_frame_drawables(frame: Any, config: Any = None) -> list[Drawable]:
    """frame_drawables flattened in layer order."""
    return [d for ds in frame_drawables(frame, config).values() for d in ds]


__all__ = [
    "LAYERS",
    "FRAME_LAYERS",
    "static_drawables",
    "frame_drawables",
    "all_frame_drawables",
    "Drawable",
]
