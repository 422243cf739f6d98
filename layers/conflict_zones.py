"""The conflict-zones layer: where the ego must not come to rest, because a road user it
knows of (a detected obstacle, over the planner's look-ahead) or a phantom is predicted to
pass there. Drawn as the union of the predicted footprints, known road users and phantoms
apart (the phantoms' fainter)."""

from __future__ import annotations

from occluscope.core.conflict import ConflictZones
from occluscope.core.shapes import EMPTY

from .drawables import CONFLICT, Drawable, Polygons

Z_CONFLICT = 0.035
OPACITY = 0.3


def conflict_drawables(zones: ConflictZones | None) -> list[Drawable]:
    known = EMPTY if zones is None else zones.area(phantom=False)
    phantoms = EMPTY if zones is None else zones.area(phantom=True)
    return [
        Polygons("conflict_zones/known", known, CONFLICT, opacity=OPACITY, z=Z_CONFLICT),
        Polygons(
            "conflict_zones/phantoms", phantoms, CONFLICT, opacity=0.5 * OPACITY, z=Z_CONFLICT
        ),
    ]
