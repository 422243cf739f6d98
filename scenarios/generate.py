"""Generate the bundled scenarios: the paper's four situations, each with and without the
hidden road user, written as CommonRoad 2020a XML.

    python -m occluscope.scenarios.generate [--out DIR]

Each scenario is built from a few named parameters (speeds, positions, timings) in
`SPECS`, so variants are one edit away. Right-hand traffic; lanes 3.5 m wide at the
left turns' intersection, narrower in the residential streets of the right turn and the
parked cars (see there why).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import shapely

from occluscope.core import roads
from occluscope.core.types import AgentType, EgoParams
from occluscope.core.world import Goal, Obstacle, PlanningProblem, RoadMap, World

from . import DIR

LANE = 3.5
BIKE = 1.8  # bicycle lane width
BOX = 5.25  # half size of the intersection box: right turns of 3.5 m, left turns of 7 m
ARM = 60.0
DT = 0.1
EGO = EgoParams()  # the ego the scenarios are laid out for (its length, width, braking)


# ---------------------------------------------------------------------------------------
# Road networks


def intersection(
    filter_lane: bool = False,
    lane: float = LANE,
    box: float = BOX,
    bike_lane: bool = True,
    speed_limit: float | None = None,
) -> RoadMap:
    """A four-way intersection at the origin, one lane of width `lane` per direction on each
    arm, the box 2 x `box` square (right turns of radius box - lane / 2, left turns of
    box + lane / 2), every lanelet with `speed_limit` (m/s; None: none).

    Ids: arms 1 (south, northbound in), 2 (south, southbound out), 3 (north, northbound
    out), 4 (north, southbound in), 5 (east, eastbound out), 6 (east, westbound in),
    7 (west, eastbound in), 8 (west, westbound out); connectors 11..22 inside the box;
    a southbound bicycle lane 31 (north arm), 32 (box), 33 (south arm) beside 4/14/2.
    """
    LANE, BOX = lane, box  # the module's names stand for this network's sizes here
    h = LANE / 2
    e, n, w, s = 0.0, np.pi / 2, np.pi, -np.pi / 2
    L: dict[int, object] = {}

    def make(lid, center, width, types=("urban",)):
        return roads.make_lanelet(lid, center, width, types=types, speed_limit=speed_limit)

    L[1] = make(1, roads.straight((h, -BOX - ARM), n, ARM), LANE)
    L[2] = make(2, roads.straight((-h, -BOX), s, ARM), LANE)
    L[3] = make(3, roads.straight((h, BOX), n, ARM), LANE)
    L[4] = make(4, roads.straight((-h, BOX + ARM), s, ARM), LANE)
    L[5] = make(5, roads.straight((BOX, -h), e, ARM), LANE)
    L[6] = make(6, roads.straight((BOX + ARM, h), w, ARM), LANE)
    L[7] = make(7, roads.straight((-BOX - ARM, -h), e, ARM), LANE)
    L[8] = make(8, roads.straight((-BOX, h), w, ARM), LANE)
    small, big = BOX - h, BOX + h
    conn = {
        # from south (heading north at (h, -BOX))
        11: ((1, 3), roads.straight((h, -BOX), n, 2 * BOX, 0.5)),
        12: ((1, 5), roads.arc((h, -BOX), n, small, -np.pi / 2)),
        13: ((1, 8), roads.arc((h, -BOX), n, big, np.pi / 2)),
        # from north (heading south at (-h, BOX))
        14: ((4, 2), roads.straight((-h, BOX), s, 2 * BOX, 0.5)),
        15: ((4, 8), roads.arc((-h, BOX), s, small, -np.pi / 2)),
        16: ((4, 5), roads.arc((-h, BOX), s, big, np.pi / 2)),
        # from east (heading west at (BOX, h))
        17: ((6, 8), roads.straight((BOX, h), w, 2 * BOX, 0.5)),
        18: ((6, 3), roads.arc((BOX, h), w, small, -np.pi / 2)),
        19: ((6, 2), roads.arc((BOX, h), w, big, np.pi / 2)),
        # from west (heading east at (-BOX, -h))
        20: ((7, 5), roads.straight((-BOX, -h), e, 2 * BOX, 0.5)),
        21: ((7, 2), roads.arc((-BOX, -h), e, small, -np.pi / 2)),
        22: ((7, 3), roads.arc((-BOX, -h), e, big, np.pi / 2)),
    }
    links = []
    for cid, ((a, b), c) in conn.items():
        L[cid] = make(cid, c, LANE, types=("urban", "intersection"))
        links += [(a, cid), (cid, b)]
    if bike_lane:
        # A southbound bicycle lane on the right of the north arm's and south arm's
        # southbound lanes, straight through the box.
        xb = -LANE - BIKE / 2
        L[31] = make(31, roads.straight((xb, BOX + ARM), s, ARM), BIKE, types=("bicycleLane",))
        L[32] = make(
            32,
            roads.straight((xb, BOX), s, 2 * BOX, 0.5),
            BIKE,
            types=("bicycleLane", "intersection"),
        )
        L[33] = make(33, roads.straight((xb, -BOX), s, ARM), BIKE, types=("bicycleLane",))
        links += [(31, 32), (32, 33)]
    if filter_lane:
        # Eastbound, along the left edge of the west arm's lane and straight on: where
        # cyclists filter past cars queueing at the intersection.
        yf = FILTER_Y
        L[34] = roads.make_lanelet(
            34, roads.straight((-BOX - ARM, yf), e, ARM), 0.9, types=("bicycleLane",)
        )
        L[35] = roads.make_lanelet(
            35,
            roads.straight((-BOX, yf), e, 2 * BOX, 0.5),
            0.9,
            types=("bicycleLane", "intersection"),
        )
        L[36] = roads.make_lanelet(
            36, roads.straight((BOX, yf), e, ARM), 0.9, types=("bicycleLane",)
        )
        links += [(34, 35), (35, 36)]
    roads.connect(L, links)
    return roads.road_map(L)


# A narrow residential street, 5 m between the kerb lines, in a 20 km/h zone. Narrow, so
# that a pedestrian stepping out at the lane edge is 0.4 m from the ego's side; slow, so
# that the ego's 4.5 m take longer to pass its path than it needs to get there (at 25
# km/h the timings at which the ego can neither stop first nor be past first shrink to
# about 0.3 s).
STREET_LANE = 2.5
STREET_LIMIT = 20 / 3.6  # m/s
BAY = 5.0  # depth of the nose-in parking bays on its right
BAY_PITCH = 3.0  # one bay: a 1.8 m wide car and a 1.2 m gap to the next
BAY_GAP = 0.05  # the parked cars' rears stand this far behind the lane edge


def parked_street(length: float = 160.0) -> RoadMap:
    """A narrow straight street along +x: driving lane 1 (eastbound, y = 0), oncoming lane 2
    (westbound, y = STREET_LANE), both STREET_LANE wide and limited to STREET_LIMIT, and a
    row of nose-in parking bays 3 on the right (BAY deep, their edge at the lane edge)."""
    w = STREET_LANE
    L = {
        1: roads.make_lanelet(
            1, roads.straight((0.0, 0.0), 0.0, length, 2.0), w, speed_limit=STREET_LIMIT
        ),
        2: roads.make_lanelet(
            2, roads.straight((length, w), np.pi, length, 2.0), w, speed_limit=STREET_LIMIT
        ),
        3: roads.make_lanelet(
            3,
            roads.straight((0.0, -(w + BAY) / 2), 0.0, length, 2.0),
            BAY,
            types=("urban", "parking"),
        ),
    }
    return roads.road_map(L)


# ---------------------------------------------------------------------------------------
# Obstacles


def along(polyline: np.ndarray, s0: float, speeds: np.ndarray) -> np.ndarray:
    """(K, 5) states moving along a polyline from arc length s0 with per-step speeds
    (K,), integrated with DT; beyond the end the polyline's last direction continues."""
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    s_pl = np.concatenate([[0.0], np.cumsum(seg)])
    st = s0 + np.concatenate([[0.0], np.cumsum((speeds[:-1] + speeds[1:]) / 2 * DT)])
    hseg = np.unwrap(np.arctan2(np.diff(polyline[:, 1]), np.diff(polyline[:, 0])))
    sc = np.clip(st, 0, s_pl[-1])
    x = np.interp(sc, s_pl, polyline[:, 0]) + (st - sc) * np.cos(hseg[-1])
    y = np.interp(sc, s_pl, polyline[:, 1]) + (st - sc) * np.sin(hseg[-1])
    h = np.interp(sc, (s_pl[:-1] + s_pl[1:]) / 2, hseg)
    a = np.gradient(speeds, DT)
    return np.column_stack([x, y, (h + np.pi) % (2 * np.pi) - np.pi, speeds, a])


def route_line(road: RoadMap, ids: list[int]) -> np.ndarray:
    pts = [road.lanelets[ids[0]].center] + [road.lanelets[i].center[1:] for i in ids[1:]]
    return np.vstack(pts)


def mover(oid, kind, role, length, width, states) -> Obstacle:
    return Obstacle(oid, kind, role, False, length, width, 0, states)


def parked(oid: int, x: float, y: float, heading: float = 0.0) -> Obstacle:
    return Obstacle(
        oid,
        AgentType.STATIC,
        "parkedVehicle",
        True,
        4.5,
        1.8,
        0,
        np.array([[x, y, heading, 0.0, 0.0]]),
    )


# ---------------------------------------------------------------------------------------
# Scenario specifications


@dataclass(frozen=True)
class Spec:
    """The parameters of one scenario (times in s, speeds in m/s, distances in m).

    ego_start: the ego's distance before the intersection box, or its x on the street;
    ego_speed: its approach speed; duration: the end of the goal's time window;
    hidden_speed: the hidden road user's speed (that of the phantom standing for it);
    ego_passes: when the ego's centre passes the hidden road user's path, driving as it does
    in the clear variant (the baseline drives the same until it first sees the hidden user,
    so it gets there then in the hidden variant too); shift: the hidden road user's whole
    motion later by this (0 in the bundled files; the tests shift it both ways to show that
    the collision does not hinge on a tenth of a second); occluder_speed: how fast the
    waiting vehicle creeps up to where it waits.

    Every hidden road user is timed by one rule (`hidden_user`): it reaches the line of the
    ego's near side (where its path meets the side of an ego centred on its path) `lag` s
    after ego_passes. The ego's body covers its path for about (length + its width) / speed
    around that moment, and the geometry of its hiding place (documented per builder) lets
    it come into view only when the ego can no longer stop short of its path: the baseline
    can neither stop before it nor clear its path before it gets there (the critical
    occlusion, which tests/scenarios checks at the first detection). lag puts the timing in
    the middle of that window: it is where, shifting the hidden user's timing, the baseline
    goes from stopping in time to clearing the path first (each window is wider than
    +-0.25 s; the tests keep +-0.2 s of it).
    """

    ego_start: float
    ego_speed: float
    duration: float
    hidden_speed: float
    ego_passes: float
    lag: float = 0.0
    shift: float = 0.0
    occluder_speed: float = 0.0


STREET_X0 = 10.0  # where the ego starts on the street
PED_BAY = 8  # the pedestrian walks out beside the ninth parked car
CAR_XS = 30.0 + BAY_PITCH * np.arange(16)  # the parked cars' centres along the street
# Right beside the ego's side of that car: in the shadow it casts, as far from the ego as
# the bay leaves room for (0.05 m from the car, half the pedestrian's 0.5 m width).
PED_X = float(CAR_XS[PED_BAY]) + 0.9 + 0.05 + 0.25

# The right turn's crossroads: two narrow residential streets in a 30 km/h zone. With
# 3.5 m lanes the ego, running a little wide out of the tight corner, passed 1.2 m from
# the kerb, and a pedestrian stepping off it reached the ego's side only after the ego was
# past; with these lanes it passes about 0.6 m from it.
SIDE_LANE = 2.75
SIDE_LIMIT = 30 / 3.6  # m/s
CROSSING = 1.0  # the pedestrian crosses the street turned into this far behind the corner

TRUCK_IN = 2.0  # the truck waits with its front this far inside the box
CYCLIST_LEFT = 0.35  # the cyclist beside the truck rides this far left of its lane's centre

SPECS: dict[str, Spec] = {
    # Hidden road users move as fast as the phantoms that stand for them (the paper's
    # cyclist at 5.0 m/s, pedestrian at 1.4 m/s): a faster one is a road user the method
    # does not claim to cover. ego_passes of the intersections: the clear variants'
    # baseline (test_the_clear_baseline_passes_the_hidden_path_when_the_timing_says keeps
    # these true); on the street the ego cruises at the limit from the start.
    "left-turn-cyclist": Spec(
        45.0, 7.6, 20.0, hidden_speed=5.0, ego_passes=6.6, lag=0.2, occluder_speed=0.4
    ),
    "left-turn-truck": Spec(
        45.0, 7.6, 20.0, hidden_speed=5.0, ego_passes=7.3, lag=0.2, occluder_speed=0.5
    ),
    "right-turn-pedestrian": Spec(
        45.0, SIDE_LIMIT, 20.0, hidden_speed=1.4, ego_passes=7.8, lag=-0.05
    ),
    "parked-cars-pedestrian": Spec(
        STREET_X0,
        STREET_LIMIT,
        20.0,
        hidden_speed=1.4,
        ego_passes=(PED_X - STREET_X0) / STREET_LIMIT,
        lag=0.15,
    ),
}


def _problem(road: RoadMap, start_xy, heading, v, goal_poly, duration) -> PlanningProblem:
    return PlanningProblem(
        id=1000,  # ids are unique across lanelets, obstacles and problems
        x=float(start_xy[0]),
        y=float(start_xy[1]),
        heading=float(heading),
        v=float(v),
        time=0.0,
        goal=Goal(area=goal_poly, time=(0.0, duration)),
    )


def _steps(duration: float) -> int:
    return int(round(duration / DT)) + 1


def timed(
    line: np.ndarray, s_ref: float, t_ref: float, speed: float, delay: float, k: int
) -> np.ndarray:
    """States along `line` that wait `delay` s, then move at `speed` so as to pass the
    arc length s_ref at time t_ref."""
    t = np.arange(k) * DT
    speeds = np.where(t < delay, 0.0, speed)
    s0 = s_ref - speed * max(t_ref - delay, 0.0)
    return along(line, s0, speeds)


def waiting(
    line: np.ndarray,
    s_start: float,
    creep: float,
    s_stop: float,
    t_go: float,
    v_go: float,
    k: int,
    accel: float = 1.5,
) -> np.ndarray:
    """States of a vehicle that creeps at `creep` m/s from arc length s_start up to
    s_stop, waits there until t_go, then pulls away at `accel` up to v_go."""
    t = np.arange(k) * DT
    t_stop = max(s_stop - s_start, 0.0) / creep if creep > 0 else 0.0
    speeds = np.where(t < t_stop, creep, 0.0)
    speeds = np.where(t >= t_go, np.minimum(v_go, accel * (t - t_go)), speeds)
    return along(line, s_start, speeds)


def _arc_length_at(line: np.ndarray, xy) -> float:
    """Arc length of the point of `line` nearest to xy (its projection)."""
    return float(shapely.LineString(line).project(shapely.Point(xy)))


def _heading_at(line: np.ndarray, s: float) -> float:
    a = shapely.LineString(line)
    p, q = a.interpolate(max(s - 0.05, 0.0)), a.interpolate(min(s + 0.05, a.length))
    return float(np.arctan2(q.y - p.y, q.x - p.x))


def crossing(ego_line: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Where a road user's `line` crosses the ego's path `ego_line` (the first crossing
    along `line`): the point, and the arc length there along each line."""
    a, b = shapely.LineString(ego_line), shapely.LineString(line)
    pts = shapely.get_coordinates(a.intersection(b))
    if not len(pts):
        raise ValueError("the road user's path does not cross the ego's")
    s_user = [b.project(shapely.Point(p)) for p in pts]
    p = pts[int(np.argmin(s_user))]
    return p, float(a.project(shapely.Point(p))), float(min(s_user))


def hidden_user(
    ego_line, line, spec: Spec, k: int, kind, role, length, width, waits: bool
) -> Obstacle:
    """The hidden road user (id 201) on `line`: it reaches the line of the ego's near side
    at spec.ego_passes + spec.shift (see `Spec`). A pedestrian (waits=True) waits at the
    start of its line until it must set off; a cyclist rides from the start."""
    _, s_ego, s_user = crossing(ego_line, line)
    across = _heading_at(line, s_user) - _heading_at(ego_line, s_ego)
    # Where its path meets the side of an ego centred on its path: half the ego's width
    # before the crossing, across the angle between the two paths.
    s_mark = s_user - 0.5 * EGO.width / max(abs(np.sin(across)), 0.2)
    t_mark = spec.ego_passes + spec.lag + spec.shift
    speed = spec.hidden_speed
    delay = t_mark - s_mark / speed if waits else 0.0
    states = timed(line, s_mark, t_mark, speed, delay, k)
    return mover(201, kind, role, length, width, states)


def _from_south(name: str, road: RoadMap, spec: Spec, goal, obstacles) -> World:
    """A World whose ego approaches the intersection from the south, on the centre line of
    the south arm's northbound lane."""
    x = float(road.lanelets[1].center[0, 0])
    prob = _problem(
        road, (x, -BOX - spec.ego_start), np.pi / 2, spec.ego_speed, goal, spec.duration
    )
    return World(name, "", DT, road, tuple(obstacles), prob)


WEST_GOAL = shapely.box(-BOX - 40, 0.0, -BOX - 30, LANE)
FILTER_Y = -0.35  # the filter lane's centre line


def left_turn_cyclist(spec: Spec, hidden: bool) -> World:
    """Ego from the south turns left (west). On the crossing road a car creeps towards the
    intersection from the west (it waits to turn); a cyclist filters past it on its left
    and crosses the ego's turning path (at x = -0.25, y = FILTER_Y). The car hides it from
    the ego until it is past the car's front at the box edge, 4 to 5 m before the crossing:
    it comes into view as the turning ego reaches the filter lane, too close to stop short
    of it, and at 5 m/s it is at the ego's side before the ego is across. The car's centre
    is at x = -7.5 at t = 0."""
    road = intersection(filter_lane=True)
    k = _steps(spec.duration)
    car_line = route_line(road, [7, 20, 5])
    # Creeps on from x = -7.5 (its front at the box edge), pulls away at t = 7.5 s.
    s0 = _arc_length_at(car_line, (-BOX - 2.25, -LANE / 2))
    car = waiting(car_line, s0, spec.occluder_speed, np.inf, 7.5, 6.0, k)
    obstacles = [mover(101, AgentType.CAR, "car", 4.5, 1.8, car)]
    if hidden:
        line = route_line(road, [34, 35, 36])
        obstacles.append(
            hidden_user(
                route_line(road, [1, 13, 8]),
                line,
                spec,
                k,
                AgentType.BICYCLE,
                "bicycle",
                2.0,
                0.9,
                waits=False,
            )
        )
    return _from_south("left-turn-cyclist", road, spec, WEST_GOAL, obstacles)


def left_turn_truck(spec: Spec, hidden: bool) -> World:
    """Ego from the south turns left (west). An oncoming truck has pulled TRUCK_IN m into
    the box to turn left and waits there (it yields to the ego, which passes its front
    corner 0.6 m clear); a cyclist on the bicycle lane beside it rides
    straight on, on the left of that lane next to the truck (x = -4.4 + CYCLIST_LEFT), and
    crosses the ego's path at y = 1.65. The truck hides it from the ego until it is about
    2 m past the truck's front: it comes into view when the turning ego is about to reach
    the bicycle lane, too close to stop short of it, and at 5 m/s it reaches the ego's side
    before the ego is across."""
    road = intersection()
    k = _steps(spec.duration)
    line = route_line(road, [4, 14, 2])
    # Creeps up to TRUCK_IN m inside the box edge, waits, pulls away at t = 10 s.
    s_front = _arc_length_at(line, (-LANE / 2, BOX - TRUCK_IN)) - 4.5
    truck = waiting(
        line, s_front - spec.occluder_speed * 3.5, spec.occluder_speed, s_front, 10.0, 6.0, k
    )
    obstacles = [mover(101, AgentType.TRUCK, "truck", 9.0, 2.5, truck)]
    if hidden:
        obstacles.append(
            hidden_user(
                route_line(road, [1, 13, 8]),
                route_line(road, [31, 32, 33]) + np.array([CYCLIST_LEFT, 0.0]),
                spec,
                k,
                AgentType.BICYCLE,
                "bicycle",
                2.0,
                0.9,
                waits=False,
            )
        )
    return _from_south("left-turn-truck", road, spec, WEST_GOAL, obstacles)


def right_turn_pedestrian(spec: Spec, hidden: bool) -> World:
    """Ego from the south turns right (east) around the building corner of a crossroads of
    two narrow residential streets (lanes SIDE_LANE wide, 30 km/h). A pedestrian waits on
    the sidewalk CROSSING m behind the corner, where the buildings hide it (the sensor
    sees no further than the road), then crosses the east arm. It comes into view when it
    steps off the kerb, as the ego coming out of the corner at about 4.7 m/s reaches the
    crossing: too late for the ego to stop short of it, and too soon for the ego's 4.5 m to
    be past before the pedestrian, 0.6 m from the ego's side, gets there."""
    lane = SIDE_LANE
    road = intersection(lane=lane, bike_lane=False, speed_limit=SIDE_LIMIT)
    k = _steps(spec.duration)
    obstacles: list[Obstacle] = []
    if hidden:
        x = BOX + CROSSING
        # Its front 5 cm behind the kerb while it waits (0.3 m long, heading north).
        line = np.array([[x, -lane - 0.2], [x, lane + 3.0]])
        obstacles.append(
            hidden_user(
                route_line(road, [1, 12, 5]),
                line,
                spec,
                k,
                AgentType.PEDESTRIAN,
                "pedestrian",
                0.3,
                0.5,
                waits=True,
            )
        )
    goal = shapely.box(BOX + 30, -lane, BOX + 40, 0.0)
    return _from_south("right-turn-pedestrian", road, spec, goal, obstacles)


def parked_cars_pedestrian(spec: Spec, hidden: bool) -> World:
    """A narrow street (20 km/h) lined on the right with cars parked nose-in, their rears
    BAY_GAP behind the lane edge with 1.2 m between two; a pedestrian waits on the
    sidewalk behind the bays, then walks out between two of them (right beside the nearer
    one, x = PED_X) and across the street. The nearer car hides it until it is about at
    the lane edge, 0.4 m from the ego's side: the ego's front is then about at its path,
    far inside the stopping distance, and its 4.5 m cannot clear the path in the 0.3 s
    the pedestrian needs to reach it. (Nose-in bays: the cars' short ends line the lane,
    so the baseline passes them at its lane's own clearance.)"""
    road = parked_street()
    k = _steps(spec.duration)
    y_car = -(STREET_LANE / 2 + BAY_GAP + 2.25)
    obstacles: list[Obstacle] = [
        parked(301 + i, float(x), y_car, -np.pi / 2) for i, x in enumerate(CAR_XS)
    ]
    if hidden:
        line = np.array([[PED_X, -STREET_LANE / 2 - BAY - 0.5], [PED_X, 1.5 * STREET_LANE + 2.0]])
        obstacles.append(
            hidden_user(
                route_line(road, [1]),
                line,
                spec,
                k,
                AgentType.PEDESTRIAN,
                "pedestrian",
                0.3,
                0.5,
                waits=True,
            )
        )
    goal = shapely.box(85.0, -STREET_LANE / 2, 95.0, STREET_LANE / 2)
    prob = _problem(road, (spec.ego_start, 0.0), 0.0, spec.ego_speed, goal, spec.duration)
    return World("parked-cars-pedestrian", "", DT, road, tuple(obstacles), prob)


BUILDERS = {
    "left-turn-cyclist": left_turn_cyclist,
    "left-turn-truck": left_turn_truck,
    "right-turn-pedestrian": right_turn_pedestrian,
    "parked-cars-pedestrian": parked_cars_pedestrian,
}


def build(name: str, spec: Spec | None = None) -> World:
    """The World of a bundled scenario name (with or without the `-clear` suffix)."""
    clear = name.endswith("-clear")
    base = name[: -len("-clear")] if clear else name
    if base not in BUILDERS:
        raise KeyError(f"unknown scenario {name!r}; known: {', '.join(sorted(BUILDERS))}")
    world = BUILDERS[base](spec or SPECS[base], not clear)
    return replace(world, scenario_id=name)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DIR, help="output folder (default: the package's)")
    args = ap.parse_args(argv)
    from occluscope.core.commonroad import write_world

    args.out.mkdir(parents=True, exist_ok=True)
    for base in BUILDERS:
        for name in (base, base + "-clear"):
            path = args.out / f"{name}.xml"
            write_world(build(name), path)
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
