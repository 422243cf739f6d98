"""The trajectories layer: every candidate, as one batched drawable per verdict class,
and the chosen trajectory on top.

Classes (each candidate in exactly one, in this order of precedence):
infeasible (fails a kinematic check), colliding (feasible, hits a detected obstacle's
prediction), invalid_occlusion (feasible and collision-free, fails an occlusion limit),
valid (passes everything).
"""

from __future__ import annotations

import numpy as np

from occluscope.core.types import TrajectoryBatch

from .drawables import (
    CHOSEN,
    COLLIDING,
    INFEASIBLE,
    INVALID_OCCLUSION,
    VALID,
    Color,
    Drawable,
    Lines,
)

CLASSES: tuple[str, ...] = ("valid", "invalid_occlusion", "infeasible", "colliding")
CLASS_COLORS: dict[str, Color] = {
    "valid": VALID,
    "invalid_occlusion": INVALID_OCCLUSION,
    "infeasible": INFEASIBLE,
    "colliding": COLLIDING,
}
CLASS_WIDTH = {"valid": 1.5, "invalid_occlusion": 1.2, "infeasible": 0.8, "colliding": 1.2}
CLASS_Z = {"infeasible": 0.05, "colliding": 0.06, "invalid_occlusion": 0.065, "valid": 0.07}
Z_CHOSEN = 0.09
STRIDE = 2


def classify(
    feasible: np.ndarray, collision_free: np.ndarray, valid: np.ndarray
) -> dict[str, np.ndarray]:
    """(N,) boolean masks per class; they partition the candidates."""
    feasible = np.asarray(feasible, dtype=bool)
    free = np.asarray(collision_free, dtype=bool)
    valid = np.asarray(valid, dtype=bool)
    infeasible = ~feasible
    colliding = feasible & ~free
    invalid = feasible & free & ~valid
    ok = feasible & free & valid
    return {
        "valid": ok,
        "invalid_occlusion": invalid,
        "infeasible": infeasible,
        "colliding": colliding,
    }


def thin(T: int, stride: int) -> np.ndarray:
    """Every `stride`-th time index, the last one always included."""
    k = np.arange(0, T, max(int(stride), 1))
    return k if k.size and k[-1] == T - 1 else np.append(k, T - 1)


def strips_of(traj: TrajectoryBatch, index: np.ndarray, stride: int = 1) -> tuple[np.ndarray, ...]:
    """(T, 2) polylines of the given trajectories (non-finite tails dropped), every
    `stride`-th point (the end point kept)."""
    k = thin(traj.steps, stride)
    xy = np.stack([traj.x[index][:, k], traj.y[index][:, k]], axis=-1)
    finite = np.all(np.isfinite(xy), axis=2)
    if finite.all() and xy.shape[1] >= 2:
        return tuple(xy)
    out = []
    for p, ok in zip(xy, finite, strict=True):
        p = p if ok.all() else p[: int(np.argmin(ok))]
        if len(p) >= 2:
            out.append(p)
    return tuple(out)


def trajectory_drawables(
    traj: TrajectoryBatch,
    feasible: np.ndarray,
    collision_free: np.ndarray,
    valid: np.ndarray,
    chosen: int | None,
    stride: int = STRIDE,
) -> list[Drawable]:
    """One Lines per class (every `stride`-th point: smooth polynomials lose nothing
    visible and recordings halve) plus the chosen trajectory at full resolution."""
    masks = classify(feasible, collision_free, valid)
    out: list[Drawable] = []
    for c in CLASSES:
        idx = np.flatnonzero(masks[c])
        out.append(
            Lines(
                f"trajectories/{c}",
                strips_of(traj, idx, stride),
                CLASS_COLORS[c],
                width=CLASS_WIDTH[c],
                z=CLASS_Z[c],
            )
        )
    sel = np.array([chosen]) if chosen is not None and 0 <= chosen < traj.n else np.zeros(0, int)
    out.append(Lines("trajectories/chosen", strips_of(traj, sel), CHOSEN, width=4.0, z=Z_CHOSEN))
    return out
