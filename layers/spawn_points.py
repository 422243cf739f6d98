"""The spawn-points layer: where phantom agents may hide, coloured by kind, labelled with
agent type, kind and the occluding obstacle."""

from __future__ import annotations

import numpy as np

from occluscope.core.spawn import SpawnKind, SpawnPoints
from occluscope.core.types import AgentType

from .drawables import PHANTOM, Drawable, Labels, Points, hex_color

Z_SPAWN = 0.3
KIND_COLORS = {
    SpawnKind.STATIC: hex_color("8C000F"),  # behind static obstacles
    SpawnKind.TURN: hex_color("F1B514"),  # behind the road's geometry
    SpawnKind.DYNAMIC: PHANTOM,  # behind moving obstacles
}
MAX_LABELS = 24


def kind_colors(kind: np.ndarray) -> np.ndarray:
    """(S, 3) sRGB colours for spawn kind codes."""
    table = np.array([KIND_COLORS[SpawnKind(k)] for k in sorted(KIND_COLORS)])
    return table[np.asarray(kind, dtype=int)].reshape(-1, 3)


def spawn_label(kind: int, agent: int, cause: int) -> str:
    where = SpawnKind(int(kind)).label
    who = AgentType(int(agent)).label
    src = "road boundary" if int(cause) < 0 else f"obstacle {int(cause)}"
    return f"{who}, {where} ({src})"


def spawn_drawables(spawn: SpawnPoints) -> list[Drawable]:
    xy = np.column_stack([spawn.x, spawn.y]).reshape(-1, 2)
    n = min(spawn.n, MAX_LABELS)
    texts = tuple(spawn_label(spawn.kind[i], spawn.agent[i], spawn.cause[i]) for i in range(n))
    return [
        Points("spawn_points/points", xy, kind_colors(spawn.kind), size=0.8, z=Z_SPAWN),
        Labels("spawn_points/labels", xy[:n], texts, z=Z_SPAWN + 0.05),
    ]
