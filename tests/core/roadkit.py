"""Hand-built road networks for the perception tests (built with core.roads).

Every road is laid out on round numbers so that the expected answers in the tests can be
worked out by hand; the geometry is described next to each builder. Lanes are 3.5 m wide
(LANE). conftest.py turns these into fixtures; tests import the builders and helpers from
here (a module name of its own, so it never clashes with another directory's conftest).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from occluscope.core.roads import arc, connect, make_lanelet, road_map, straight
from occluscope.core.route import ReferencePath, reference_path_for
from occluscope.core.types import AgentType, ObstacleSet
from occluscope.core.world import Goal, RoadMap

LANE = 3.5
CAR_L, CAR_W = 4.5, 1.8


@dataclass(frozen=True)
class Fixture:
    """A road, a reference path for the ego and the poses/obstacles the tests use."""

    road: RoadMap
    ref: ReferencePath
    ego_xy: np.ndarray
    ego_heading: float
    obstacles: ObstacleSet


def obstacles(rows: list[tuple]) -> ObstacleSet:
    """Rectangular obstacles from rows (id, x, y, heading, v, length, width[, static])."""
    if not rows:
        return ObstacleSet.empty()
    a = np.array([r[:7] for r in rows], dtype=float)
    static = np.array([r[7] if len(r) > 7 else r[4] == 0 for r in rows], dtype=bool)
    kind = np.where(static, int(AgentType.STATIC), int(AgentType.CAR))
    return ObstacleSet.from_arrays(
        a[:, 0].astype(int), a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], a[:, 6], kind, static
    )


def hand_polygon(points) -> shapely.Polygon:
    return shapely.Polygon(np.asarray(points, dtype=float))


def true_circle(center, radius: float) -> shapely.Polygon:
    """A practically exact disc (the sensor's own range arc is a 2-degree polygon)."""
    return shapely.Point(*center).buffer(radius, quad_segs=1024)


# --------------------------------------------------------------------------- street
#
# A straight street along +x, x in [0, 100]:
#   lanelet 1  eastbound driving lane, centre y = 0,     y in [-1.75, 1.75]
#   lanelet 2  westbound driving lane, centre y = 3.5,   y in [ 1.75, 5.25]
#   lanelet 3  eastbound parking lane, centre y = -2.75, y in [-3.75, -1.75] (2 m wide)
# Drivable area: the rectangle x in [0, 100], y in [-3.75, 5.25].
# Parked car 100 (4.5 x 1.8 m) at (20, -2.75): x in [17.75, 22.25], y in [-3.65, -1.85].
# Ego at (5, 0) heading east; reference path = centre line of lanelet 1 (s = x).


def build_street() -> RoadMap:
    lls = {
        1: make_lanelet(1, straight((0.0, 0.0), 0.0, 100.0), LANE),
        2: make_lanelet(2, straight((100.0, 3.5), np.pi, 100.0), LANE),
        3: make_lanelet(3, straight((0.0, -2.75), 0.0, 100.0), 2.0, types=("parking",)),
    }
    return road_map(lls)


# --------------------------------------------------------------------------- corner
#
# L-shaped streets meeting at a right-angle corner, both 7 m wide:
#   street A along x: y in [-3.5, 3.5], x in [-60, 3.5]
#     lanelet 1 eastbound (centre y = -1.75), lanelet 2 westbound (y = 1.75)
#   street B along y: x in [-3.5, 3.5], y in [3.5, 60]
#     lanelet 3 northbound (centre x = 1.75), lanelet 4 southbound (x = -1.75)
#   lanelet 5: the left turn 1 -> 3, an arc of radius 5.25 about the inner corner
#     (-3.5, 3.5), lying inside the corner square (it adds no area).
# The drivable area is the exact L: its inner (reflex) corner is C = (-3.5, 3.5).
# Ego at E = (-30, -1.75) heading east. Reference path: along y = -1.75 to x = -3.5, the
# arc to (1.75, 3.5), then north along x = 1.75.


def build_corner() -> RoadMap:
    lls = {
        1: make_lanelet(1, straight((-60.0, -1.75), 0.0, 63.5), LANE),
        2: make_lanelet(2, straight((3.5, 1.75), np.pi, 63.5), LANE),
        3: make_lanelet(3, straight((1.75, 3.5), np.pi / 2, 56.5), LANE),
        4: make_lanelet(4, straight((-1.75, 60.0), -np.pi / 2, 56.5), LANE),
        5: make_lanelet(5, arc((-3.5, -1.75), 0.0, 5.25, np.pi / 2), LANE),
    }
    connect(lls, [(5, 3)])
    return road_map(lls)


CORNER_C = np.array([-3.5, 3.5])
CORNER_E = np.array([-30.0, -1.75])


# --------------------------------------------------------------------------- crossing
#
# A 4-way intersection of two 7 m wide roads (two lanes each) with a 14 m x 14 m box
# x, y in [-7, 7] and kerb radii of 3.5 m. Built for the west arm and rotated by k * 90
# degrees (k = 0 west, 1 south, 2 east, 3 north):
#   10k+1  approach lane, centre y = -1.75, from x = -60 to x = -7, heading east
#   10k+2  exit lane,     centre y = +1.75, from x = -7 to x = -60, heading west
#   10k+3  straight across the box to the exit lane of arm k+2
#   10k+4  right turn (radius 5.25 about (-7, -7)) to the exit lane of arm k+1
#   10k+5  left turn (radius 8.75 about (-7, 7)) to the exit lane of arm k+3
# Ego on the west approach at (-15, -1.75) heading east. A car (id 200, 4.5 x 1.8 m)
# crosses the box northbound on the south arm's straight connector (x = 1.75) at
# (1.75, 0), 8 m/s.


def _rot(xy: np.ndarray, k: int) -> np.ndarray:
    c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
    out = np.asarray(xy) @ np.array([[c, s], [-s, c]])
    return np.round(out, 12)


def build_crossing() -> RoadMap:
    lls = {}
    for k in range(4):
        b = 10 * k
        pieces = {
            b + 1: straight((-60.0, -1.75), 0.0, 53.0),
            b + 2: straight((-7.0, 1.75), np.pi, 53.0),
            b + 3: straight((-7.0, -1.75), 0.0, 14.0),
            b + 4: arc((-7.0, -1.75), 0.0, 5.25, -np.pi / 2),
            b + 5: arc((-7.0, -1.75), 0.0, 8.75, np.pi / 2),
        }
        for lid, c in pieces.items():
            lls[lid] = make_lanelet(lid, _rot(c, k), LANE)
    pairs = []
    for k in range(4):
        b = 10 * k
        pairs += [(b + 1, b + 3), (b + 1, b + 4), (b + 1, b + 5)]
        pairs += [(b + 3, 10 * ((k + 2) % 4) + 2)]
        pairs += [(b + 4, 10 * ((k + 1) % 4) + 2)]
        pairs += [(b + 5, 10 * ((k + 3) % 4) + 2)]
    connect(lls, pairs)
    return road_map(lls)


# --------------------------------------------------------------------------- right turn
#
# A tight right turn: eastbound lanelet 1 (centre y = -1.75, x in [-40, 0]), lanelet 2 an
# arc of radius 3.5 m turning right by 90 degrees about (0, -5.25) to (3.5, -5.25), then
# lanelet 3 southbound along x = 3.5. The other direction: 4 northbound (x = 7) -> 5 left
# arc of radius 7 about (0, -5.25) -> 6 westbound (y = 1.75). The inner kerb is the arc of
# radius 1.75 about (0, -5.25).


def build_right_turn() -> RoadMap:
    lls = {
        1: make_lanelet(1, straight((-40.0, -1.75), 0.0, 40.0), LANE),
        2: make_lanelet(2, arc((0.0, -1.75), 0.0, 3.5, -np.pi / 2), LANE),
        3: make_lanelet(3, straight((3.5, -5.25), -np.pi / 2, 40.0), LANE),
        4: make_lanelet(4, straight((7.0, -45.25), np.pi / 2, 40.0), LANE),
        5: make_lanelet(5, arc((7.0, -5.25), np.pi / 2, 7.0, np.pi / 2), LANE),
        6: make_lanelet(6, straight((0.0, 1.75), np.pi, 40.0), LANE),
    }
    connect(lls, [(1, 2), (2, 3), (4, 5), (5, 6)])
    return road_map(lls)


# --------------------------------------------------------------------------- scenes


def make_street() -> Fixture:
    road = build_street()
    ref = ReferencePath.from_polyline(road.lanelets[1].center)
    obs = obstacles([(100, 20.0, -2.75, 0.0, 0.0, CAR_L, CAR_W)])
    return Fixture(road, ref, np.array([5.0, 0.0]), 0.0, obs)


def make_corner() -> Fixture:
    road = build_corner()
    poly = np.vstack(
        [
            straight((-60.0, -1.75), 0.0, 56.5),
            arc((-3.5, -1.75), 0.0, 5.25, np.pi / 2)[1:],
            straight((1.75, 3.5), np.pi / 2, 56.5)[1:],
        ]
    )
    ref = ReferencePath.from_polyline(poly)
    return Fixture(road, ref, CORNER_E.copy(), 0.0, ObstacleSet.empty())


def make_crossing() -> Fixture:
    road = build_crossing()
    lls = road.lanelets
    poly = np.vstack([lls[1].center, lls[3].center[1:], lls[22].center[1:]])
    ref = ReferencePath.from_polyline(poly)
    obs = obstacles([(200, 1.75, 0.0, np.pi / 2, 8.0, CAR_L, CAR_W)])
    return Fixture(road, ref, np.array([-15.0, -1.75]), 0.0, obs)


def make_right_turn() -> Fixture:
    road = build_right_turn()
    ego = np.array([-20.0, -1.75])
    _, ref = reference_path_for(road, ego, 0.0, Goal(lanelets=(3,)))
    return Fixture(road, ref, ego, 0.0, ObstacleSet.empty())
