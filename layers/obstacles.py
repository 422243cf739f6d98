"""The obstacles layer: ground-truth obstacles as oriented boxes; the detected ones solid,
the ones the sensor has not (yet) seen ghosted under their own name so they can be toggled.
"""

from __future__ import annotations

import numpy as np

from occluscope.core.types import AgentType, ObstacleSet

from .drawables import HIDDEN, OBSTACLE, Boxes, Drawable, Labels

Z_OBSTACLE = 0.15
Z_HIDDEN = 1.0  # above every other layer: what the car cannot see must not hide either
MAX_LABELS = 24
STATIC_HEIGHT = 1.0


def _boxes(
    name: str, obs: ObstacleSet, idx: np.ndarray, color, opacity: float, z: float = Z_OBSTACLE
) -> Boxes:
    return Boxes(
        name,
        np.column_stack([obs.x[idx], obs.y[idx]]).reshape(-1, 2),
        obs.heading[idx],
        obs.length[idx],
        obs.width[idx],
        color,
        opacity=opacity,
        z=z,
        height=0.5,
    )


def obstacle_label(kind: int, oid: int) -> str:
    """Scene label: the id, with the kind for road users (parked cars stand close
    together; their kind is in the colour key and the Step tab)."""
    if AgentType(int(kind)) == AgentType.STATIC:
        return str(int(oid))
    return f"{AgentType(int(kind)).label} {int(oid)}"


def obstacle_drawables(obs: ObstacleSet, detected: tuple[int, ...]) -> list[Drawable]:
    det = np.isin(obs.ids, np.asarray(detected, dtype=np.int64))
    di, hi = np.flatnonzero(det), np.flatnonzero(~det)
    li = di[:MAX_LABELS]
    hl = hi[:MAX_LABELS]
    return [
        _boxes("obstacles/detected", obs, di, OBSTACLE, 0.95),
        _boxes("obstacles/hidden", obs, hi, HIDDEN, 0.85, Z_HIDDEN),
        Labels(
            "obstacles/labels",
            np.column_stack([obs.x[li], obs.y[li]]).reshape(-1, 2),
            tuple(obstacle_label(obs.kind[i], obs.ids[i]) for i in li),
            z=Z_OBSTACLE + 0.6,
        ),
        Labels(
            "obstacles/hidden_labels",
            np.column_stack([obs.x[hl], obs.y[hl]]).reshape(-1, 2),
            tuple(f"hidden {obstacle_label(obs.kind[i], obs.ids[i])}" for i in hl),
            z=Z_HIDDEN + 0.6,
        ),
    ]
