"""The occlusion-memory layer: inside the occluded area, what could hold a hidden road user
now and what the memory knows was seen empty (no road user of any type can have reached it
since). Empty when the run has no memory."""

from __future__ import annotations

import shapely

from occluscope.core.shapes import EMPTY, overlay_polygons

from .drawables import COULD_HOLD, SEEN_EMPTY, Drawable, Polygons

Z_MEMORY = 0.04  # above the occluded areas, below phantoms and trajectories


def memory_drawables(frame) -> list[Drawable]:
    """`memory/seen_empty` and `memory/could_hold` of one Frame (empty without memory)."""
    recall = getattr(frame, "recall", None)
    empty, hold = EMPTY, EMPTY
    if recall is not None:
        vis = frame.visibility
        occluded = vis.occluded
        empty = recall.seen_empty(occluded, vis.visible)
        hold = occluded if empty.is_empty else overlay_polygons(shapely.difference(occluded, empty))
    return [
        Polygons("memory/could_hold", hold, COULD_HOLD, 0.2, Z_MEMORY, outline=COULD_HOLD),
        Polygons("memory/seen_empty", empty, SEEN_EMPTY, 0.85, Z_MEMORY + 0.005),
    ]
