"""Conflict zones: where the ego must not come to rest.

A conflict zone is the area that some predicted footprint crosses: a detected obstacle's
(over a look-ahead longer than the planning horizon, since traffic that is still far away
reaches a standing ego later) or a phantom's. Standing in one means being hit if that road
user comes as predicted; recorded traffic cannot react, and neither does the worst case
the phantoms stand for.

The zones are kept as the predicted rectangles themselves (predictions x steps), so that
testing many poses against them is one vectorised separating-axis test; `area()` builds
the polygon for drawing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from .metrics.geometry import circumradius, rect_overlap
from .shapes import EMPTY, rectangles
from .types import EgoParams, EgoState, PhantomPredictions

REST_SPEED = 0.1  # m/s: at or below this the ego counts as standing


@dataclass(frozen=True)
class ConflictZones:
    """The predicted rectangles of the road users that may cross where the ego stands.

    x, y, heading, length, width: (R,) one rectangle per finite (prediction, step) of
    every prediction given (occupancy footprints: the inflated ones); agent: (R,) the
    agent id (obstacle id, or the phantom's spawn-point id offset to stay apart);
    phantom: (R,) True for phantoms.
    """

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    width: np.ndarray
    agent: np.ndarray
    phantom: np.ndarray

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @staticmethod
    def of(known: PhantomPredictions | None, phantoms: PhantomPredictions | None) -> ConflictZones:
        """The zones of the detected obstacles' predictions (`known`) and the phantoms'."""
        parts = []
        for preds, is_phantom in ((known, False), (phantoms, True)):
            if preds is None or preds.n == 0:
                continue
            ok = np.isfinite(preds.x) & np.isfinite(preds.y) & np.isfinite(preds.heading)
            p, _ = np.nonzero(ok)
            parts.append(
                (
                    preds.x[ok],
                    preds.y[ok],
                    preds.heading[ok],
                    np.maximum(preds.occ_length[ok], preds.length[p]),
                    np.maximum(preds.occ_width[ok], preds.width[p]),
                    preds.agent[p],
                    np.full(p.size, is_phantom),
                )
            )
        if not parts:
            z = np.zeros(0)
            return ConflictZones(z, z, z, z, z, np.zeros(0, int), np.zeros(0, bool))
        cols = [np.concatenate([part[j] for part in parts]) for j in range(7)]
        return ConflictZones(*cols)

    def hits(self, x, y, heading, ego: EgoParams, margin: float = 0.0) -> np.ndarray:
        """(M,) True where the ego rectangle (grown by `margin` m on every side) at the poses
        (x, y, heading, each (M,)) touches any zone rectangle."""
        x, y, heading = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (x, y, heading))
        out = np.zeros(x.shape[0], dtype=bool)
        if self.n == 0 or x.size == 0:
            return out
        a, b = 0.5 * ego.length + margin, 0.5 * ego.width + margin
        za, zb = 0.5 * self.length, 0.5 * self.width
        dx = self.x[None, :] - x[:, None]
        dy = self.y[None, :] - y[:, None]
        reach = circumradius(a, b) + circumradius(za, zb)[None, :]
        m, r = np.nonzero(dx * dx + dy * dy <= reach * reach)
        if m.size:
            hit = rect_overlap(
                dx[m, r],
                dy[m, r],
                np.cos(heading[m]),
                np.sin(heading[m]),
                a,
                b,
                np.cos(self.heading[r]),
                np.sin(self.heading[r]),
                za[r],
                zb[r],
            )
            out[m[hit]] = True
        return out

    def area(self, phantom: bool | None = None) -> BaseGeometry:
        """The zones as one polygon (for drawing): all of them, or only the phantoms'
        (phantom=True) or only the detected obstacles' (phantom=False)."""
        sel = np.ones(self.n, bool) if phantom is None else self.phantom == phantom
        if not sel.any():
            return EMPTY
        i = np.flatnonzero(sel)
        rects = rectangles(self.x[i], self.y[i], self.heading[i], self.length[i], self.width[i])
        return shapely.union_all(rects)


COLLISION_KINDS = (
    "ego_moving",
    "rear_ended",
    "ego_stopped_in_conflict_zone",
    "hit_while_stopped_outside",
)
AT_FAULT = ("ego_moving", "ego_stopped_in_conflict_zone")


def collision_kind(
    ego: EgoState,
    params: EgoParams,
    other_xy: np.ndarray,
    other_heading: float,
    other_speed: float,
    zones: ConflictZones | None,
) -> str:
    """Who ran into whom, from the ego's point of view, at the moment of contact:

    - ego_moving: the ego drove into the other road user (or into its path);
    - rear_ended: the ego was moving and a faster road user came from behind into it
      (recorded traffic cannot react to the ego; not the ego's fault);
    - ego_stopped_in_conflict_zone: the ego stood where a road user it knew of was
      predicted to pass (it should not have stopped there);
    - hit_while_stopped_outside: the ego stood outside every conflict zone it knew of and
      was hit anyway.
    The ego is at fault in the first and the third (`AT_FAULT`).
    """
    c, s = np.cos(ego.heading), np.sin(ego.heading)
    if ego.v <= REST_SPEED:
        inside = zones is not None and bool(zones.hits(ego.x, ego.y, ego.heading, params)[0])
        return "ego_stopped_in_conflict_zone" if inside else "hit_while_stopped_outside"
    dx, dy = float(other_xy[0] - ego.x), float(other_xy[1] - ego.y)
    behind = dx * c + dy * s < -0.25 * params.length
    closing = other_speed * np.cos(other_heading - ego.heading) > ego.v
    return "rear_ended" if behind and closing else "ego_moving"
