"""Conflict zones and who ran into whom (core.conflict), on hand-built cases."""

from __future__ import annotations

import numpy as np
import pytest

from occluscope.core.conflict import AT_FAULT, COLLISION_KINDS, ConflictZones, collision_kind
from occluscope.core.types import EgoParams, EgoState, PhantomPredictions

EGO = EgoParams()


def crossing(t: np.ndarray, phantom: bool = False) -> PhantomPredictions:
    """A car driving north along x = 20 at 5 m/s from y = -20."""
    n = t.size
    y = -20.0 + 5.0 * t
    return PhantomPredictions(
        t=t, agent=np.array([7]), spawn=np.array([0 if phantom else -1]), kind=np.array([2]),
        length=np.array([4.5]), width=np.array([1.8]), x=np.full((1, n), 20.0), y=y[None],
        heading=np.full((1, n), np.pi / 2), v=np.full((1, n), 5.0), cov=np.zeros((1, n, 2, 2)),
        occ_length=np.full((1, n), 4.5), occ_width=np.full((1, n), 1.8),
    )  # fmt: skip


def test_zones_are_where_a_predicted_footprint_passes():
    t = np.arange(0.0, 6.01, 0.2)
    zones = ConflictZones.of(crossing(t), None)
    assert zones.n == t.size and not zones.phantom.any()
    # standing across its path at x = 20 (within the 6 s it covers y up to 10): in it
    hit = zones.hits([20.0, 20.0, 10.0, 20.0], [0.0, -10.0, 0.0, 30.0], [0.0] * 4, EGO)
    assert hit.tolist() == [True, True, False, False]
    # a margin grows the ego: 0.1 m beside the car's path touches with 0.2 m of margin
    assert not zones.hits(21.9, 0.0, np.pi / 2, EGO)[0]
    assert zones.hits(21.9, 0.0, np.pi / 2, EGO, margin=0.2)[0]
    assert ConflictZones.of(None, crossing(t, phantom=True)).phantom.all()
    empty = ConflictZones.of(None, None)
    assert empty.n == 0 and not empty.hits([0.0], [0.0], [0.0], EGO).any()
    assert zones.area().area > 4.5 * 1.8


@pytest.mark.parametrize(
    "ego, other, kind",
    [
        (EgoState(0, 0, 0, 5.0), ((6.0, 0.0), 0.0, 0.0), "ego_moving"),  # into a car ahead
        (EgoState(0, 0, 0, 5.0), ((-4.0, 0.3), 0.0, 12.0), "rear_ended"),  # faster, behind
        (EgoState(0, 0, 0, 5.0), ((-4.0, 0.3), 0.0, 3.0), "ego_moving"),  # slower: ego backed?
        (EgoState(0, 0, 0, 5.0), ((0.0, 2.0), -np.pi / 2, 5.0), "ego_moving"),  # from the side
        (EgoState(20.0, 0, 0, 0.0), ((20.0, -3.0), np.pi / 2, 5.0), "ego_stopped_in_conflict_zone"),
        (EgoState(10.0, 0, 0, 0.0), ((7.0, 0.0), 0.0, 5.0), "hit_while_stopped_outside"),
    ],
)
def test_collision_kinds(ego, other, kind):
    zones = ConflictZones.of(crossing(np.arange(0.0, 6.01, 0.2)), None)
    xy, heading, speed = other
    assert collision_kind(ego, EGO, np.array(xy), heading, speed, zones) == kind
    assert kind in COLLISION_KINDS
    assert (kind in AT_FAULT) == (kind in ("ego_moving", "ego_stopped_in_conflict_zone"))
