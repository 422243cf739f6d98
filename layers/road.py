"""The road layer: lanelet fills, lanelet boundaries, the reference path and the goal.

Static for a run: drawn once, from the World and the ReferencePath.
"""

from __future__ import annotations

import numpy as np
import shapely

from occluscope.core.route import ReferencePath
from occluscope.core.world import World

from .drawables import GOAL, REFERENCE, ROAD, ROAD_EDGE, Drawable, Lines, Polygons

Z_ROAD = 0.0
Z_BOUNDARY = 0.01
Z_GOAL = 0.005
Z_REFERENCE = 0.08


def lanelet_boundaries(world: World) -> tuple[np.ndarray, ...]:
    """Left and right boundary polylines of every lanelet (shared edges drawn twice is
    harmless and keeps this a pure read of the map)."""
    strips: list[np.ndarray] = []
    for lid in sorted(world.road.lanelets):
        ll = world.road.lanelets[lid]
        strips.append(np.asarray(ll.left))
        strips.append(np.asarray(ll.right))
    return tuple(strips)


def goal_area(world: World):
    """The goal region: its area, else the union of its goal lanelets (may be empty)."""
    g = world.problem.goal
    if g.area is not None and not g.area.is_empty:
        return g.area
    polys = [world.road.lanelets[i].polygon for i in g.lanelets if i in world.road.lanelets]
    return shapely.union_all(polys) if polys else shapely.Polygon()


def road_drawables(world: World, ref: ReferencePath | None) -> list[Drawable]:
    out: list[Drawable] = [
        Polygons("road/lanelets", world.road.drivable, ROAD, opacity=1.0, z=Z_ROAD),
        Lines("road/boundaries", lanelet_boundaries(world), ROAD_EDGE, width=1.0, z=Z_BOUNDARY),
        Polygons("road/goal", goal_area(world), GOAL, opacity=0.45, z=Z_GOAL, outline=GOAL),
    ]
    strips = (np.asarray(ref.xy),) if ref is not None else ()
    out.append(Lines("road/reference", strips, REFERENCE, width=2.0, z=Z_REFERENCE))
    return out
