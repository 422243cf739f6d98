"""The ego layer: its box, a heading marker, and a collision marker on the step whose
events report a collision."""

from __future__ import annotations

import numpy as np

from occluscope.core.events import Event, EventKind
from occluscope.core.types import EgoParams, EgoState, TrajectoryBatch

from .drawables import COLLISION, EGO, Boxes, Drawable, Lines, Points, hex_color

Z_EGO = 0.2
HEADING = hex_color("FFFFFF")


def heading_marker(ego: EgoState, params: EgoParams) -> np.ndarray:
    """A chevron at the ego's front, pointing along its heading."""
    c, s = np.cos(ego.heading), np.sin(ego.heading)
    f, b = np.array([c, s]), np.array([-s, c])
    tip = ego.xy + f * params.length * 0.45
    back = ego.xy + f * params.length * 0.15
    return np.array([back + b * params.width * 0.35, tip, back - b * params.width * 0.35])


def has_collision(events: tuple[Event, ...]) -> bool:
    return any(e.kind == EventKind.COLLISION for e in events)


def collision_point(ego: EgoState, traj: TrajectoryBatch | None, chosen: int | None) -> np.ndarray:
    """Where the collision happens: the pose the ego moved to (the chosen trajectory's next
    point), or its position when that is unknown."""
    if traj is not None and chosen is not None and 0 <= chosen < traj.n and traj.steps > 1:
        p = np.array([traj.x[chosen, 1], traj.y[chosen, 1]])
        if np.all(np.isfinite(p)):
            return p
    return ego.xy


def ego_drawables(
    ego: EgoState,
    params: EgoParams | None = None,
    events: tuple[Event, ...] = (),
    traj: TrajectoryBatch | None = None,
    chosen: int | None = None,
) -> list[Drawable]:
    params = params or EgoParams()
    hit = np.zeros((0, 2))
    if has_collision(events):
        hit = collision_point(ego, traj, chosen)[None, :]
    return [
        Boxes(
            "ego/body",
            ego.xy[None, :],
            np.array([ego.heading]),
            np.array([params.length]),
            np.array([params.width]),
            EGO,
            opacity=1.0,
            z=Z_EGO,
            height=0.6,
        ),
        Lines("ego/heading", (heading_marker(ego, params),), HEADING, width=3.0, z=Z_EGO + 0.62),
        Points("ego/collision", hit, COLLISION, size=2.0, z=Z_EGO + 0.7),
    ]
