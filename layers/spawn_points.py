"""The spawn-points layer: where phantom agents may hide, coloured by kind, labelled with
the agent type (spawn_label, the full description with the occluding obstacle, is for
text views such as the inspector's Step tab)."""

from __future__ import annotations

import numpy as np

from occluscope.core.spawn import SpawnKind, SpawnPoints
from occluscope.core.types import AgentType

from .drawables import Drawable, Labels, Points, hex_color

Z_SPAWN = 0.3
KIND_COLORS = {
    SpawnKind.STATIC: hex_color("8C000F"),  # behind static obstacles
    SpawnKind.TURN: hex_color("F1B514"),  # behind the road's geometry
    SpawnKind.DYNAMIC: hex_color("8B4513"),  # behind moving obstacles (brown)
}
MAX_LABELS = 24
LABEL_OFFSET = np.array([0.0, 1.5])  # m


def kind_colors(kind: np.ndarray) -> np.ndarray:
    """(S, 3) sRGB colours for spawn kind codes."""
    table = np.array([KIND_COLORS[SpawnKind(k)] for k in sorted(KIND_COLORS)])
    return table[np.asarray(kind, dtype=int)].reshape(-1, 3)


def spawn_label(kind: int, agent: int, cause: int) -> str:
    """Full description: agent, kind of blind spot and what casts it."""
    where = SpawnKind(int(kind)).label
    who = AgentType(int(agent)).label
    src = "road boundary" if int(cause) < 0 else f"obstacle {int(cause)}"
    return f"{who}, {where} ({src})"


def spawn_tag(kind: int, agent: int) -> str:
    """Short scene label (spawn points sit beside the obstacles' own labels; the full
    description, spawn_label, is in the inspector's Step tab)."""
    who = AgentType(int(agent)).label
    return f"phantom {who}" + (" (turn)" if SpawnKind(int(kind)) == SpawnKind.TURN else "")


def spawn_drawables(spawn: SpawnPoints) -> list[Drawable]:
    xy = np.column_stack([spawn.x, spawn.y]).reshape(-1, 2)
    n = min(spawn.n, MAX_LABELS)
    texts = tuple(spawn_tag(spawn.kind[i], spawn.agent[i]) for i in range(n))
    return [
        Points("spawn_points/points", xy, kind_colors(spawn.kind), size=0.8, z=Z_SPAWN),
        # set off above the point (map +y) so they do not sit on the occluder's own label
        Labels("spawn_points/labels", xy[:n] + LABEL_OFFSET, texts, z=Z_SPAWN + 0.05),
    ]
