"""Generate the bundled scenarios: the paper's four situations, each with and without the
hidden road user, written as CommonRoad 2020a XML.

    python -m occluscope.scenarios.generate [--out DIR]

Each scenario is built from a few named parameters (speeds, positions, timings) in
`SPECS`, so variants are one edit away. Right-hand traffic; lanes 3.5 m wide.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import shapely

from occluscope.core import roads
from occluscope.core.types import AgentType
from occluscope.core.world import Goal, Obstacle, PlanningProblem, RoadMap, World

from . import DIR

LANE = 3.5
BIKE = 1.8  # bicycle lane width
BOX = 5.25  # half size of the intersection box: right turns of 3.5 m, left turns of 7 m
ARM = 60.0
DT = 0.1


# ---------------------------------------------------------------------------------------
# Road networks


def intersection(filter_lane: bool = False) -> RoadMap:
    """A four-way intersection at the origin, one lane per direction on each arm.

    Ids: arms 1 (south, northbound in), 2 (south, southbound out), 3 (north, northbound
    out), 4 (north, southbound in), 5 (east, eastbound out), 6 (east, westbound in),
    7 (west, eastbound in), 8 (west, westbound out); connectors 11..22 inside the box;
    a southbound bicycle lane 31 (north arm), 32 (box), 33 (south arm) beside 4/14/2.
    """
    h = LANE / 2
    e, n, w, s = 0.0, np.pi / 2, np.pi, -np.pi / 2
    L: dict[int, object] = {}
    L[1] = roads.make_lanelet(1, roads.straight((h, -BOX - ARM), n, ARM), LANE)
    L[2] = roads.make_lanelet(2, roads.straight((-h, -BOX), s, ARM), LANE)
    L[3] = roads.make_lanelet(3, roads.straight((h, BOX), n, ARM), LANE)
    L[4] = roads.make_lanelet(4, roads.straight((-h, BOX + ARM), s, ARM), LANE)
    L[5] = roads.make_lanelet(5, roads.straight((BOX, -h), e, ARM), LANE)
    L[6] = roads.make_lanelet(6, roads.straight((BOX + ARM, h), w, ARM), LANE)
    L[7] = roads.make_lanelet(7, roads.straight((-BOX - ARM, -h), e, ARM), LANE)
    L[8] = roads.make_lanelet(8, roads.straight((-BOX, h), w, ARM), LANE)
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
        L[cid] = roads.make_lanelet(cid, c, LANE, types=("urban", "intersection"))
        links += [(a, cid), (cid, b)]
    # A southbound bicycle lane on the right of the north arm's and south arm's
    # southbound lanes, straight through the box.
    xb = -LANE - BIKE / 2
    L[31] = roads.make_lanelet(
        31, roads.straight((xb, BOX + ARM), s, ARM), BIKE, types=("bicycleLane",)
    )
    L[32] = roads.make_lanelet(
        32, roads.straight((xb, BOX), s, 2 * BOX, 0.5), BIKE, types=("bicycleLane", "intersection")
    )
    L[33] = roads.make_lanelet(33, roads.straight((xb, -BOX), s, ARM), BIKE, types=("bicycleLane",))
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


def parked_street(length: float = 160.0) -> RoadMap:
    """A straight street along +x: driving lane 1 (eastbound, y = 0), oncoming lane 2
    (westbound, y = 3.5) and a parking lane 3 on the right (y = -3.0, 2.5 m wide)."""
    L = {
        1: roads.make_lanelet(1, roads.straight((0.0, 0.0), 0.0, length, 2.0), LANE),
        2: roads.make_lanelet(2, roads.straight((length, LANE), np.pi, length, 2.0), LANE),
        3: roads.make_lanelet(
            3, roads.straight((0.0, -3.0), 0.0, length, 2.0), 2.5, types=("urban", "parking")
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
    """The parameters of one scenario family (times in s, speeds in m/s, distances in m).

    The hidden road user reaches its conflict point with the ego's route (documented per
    builder) at `hidden_time`, after waiting `hidden_delay` s at its start, or, with
    `hidden_start` (m along its line), after waiting there for as long as it takes to
    arrive on time at `hidden_speed`; the occluder (a vehicle waiting at the
    intersection) creeps at `occluder_speed`.
    """

    ego_start: float  # distance of the ego before the intersection box / street start
    ego_speed: float
    duration: float  # goal time window end
    hidden_speed: float
    hidden_time: float
    hidden_delay: float = 0.0
    hidden_start: float | None = None
    occluder_speed: float = 0.0


SPECS: dict[str, Spec] = {
    # Hidden road users move as fast as the phantoms that stand for them (the paper's
    # cyclist at 5.0 m/s, pedestrian at 1.4 m/s): a faster one is a road user the method
    # does not claim to cover. Each reaches its conflict point when the ego does, driving
    # as it does in the clear variant. The pedestrians wait at the kerb (the start of
    # their line) until they set off.
    "left-turn-cyclist": Spec(
        45.0, 7.6, 20.0, hidden_speed=5.0, hidden_time=6.6, occluder_speed=0.4
    ),
    "left-turn-truck": Spec(45.0, 7.6, 20.0, hidden_speed=5.0, hidden_time=7.5, occluder_speed=0.5),
    "right-turn-pedestrian": Spec(
        45.0, 7.6, 20.0, hidden_speed=1.4, hidden_time=8.4, hidden_start=0.0
    ),
    "parked-cars-pedestrian": Spec(
        10.0, 8.0, 20.0, hidden_speed=1.4, hidden_time=4.8, hidden_start=0.0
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


def _arc_length_at(line: np.ndarray, xy: tuple[float, float]) -> float:
    """Arc length of the point of `line` nearest to xy (its projection)."""
    return float(shapely.LineString(line).project(shapely.Point(xy)))


def _hidden_user(line, conflict, spec: Spec, k: int, kind, role, length, width) -> Obstacle:
    """The hidden road user (id 201) on `line`, passing `conflict` at spec.hidden_time."""
    s_conf = _arc_length_at(line, conflict)
    delay = spec.hidden_delay
    if spec.hidden_start is not None:
        delay = spec.hidden_time - (s_conf - spec.hidden_start) / spec.hidden_speed
    states = timed(line, s_conf, spec.hidden_time, spec.hidden_speed, delay, k)
    return mover(201, kind, role, length, width, states)


def _from_south(name: str, road: RoadMap, spec: Spec, goal, obstacles) -> World:
    """A World whose ego approaches the intersection from the south."""
    prob = _problem(
        road, (LANE / 2, -BOX - spec.ego_start), np.pi / 2, spec.ego_speed, goal, spec.duration
    )
    return World(name, "", DT, road, tuple(obstacles), prob)


WEST_GOAL = shapely.box(-BOX - 40, 0.0, -BOX - 30, LANE)
FILTER_Y = -0.35  # the filter lane's centre line


def left_turn_cyclist(spec: Spec, hidden: bool) -> World:
    """Ego from the south turns left (west). On the crossing road a car creeps towards the
    intersection from the west (it waits to turn); a cyclist filters past it on its left,
    hidden from the ego by the car until it clears the car's front, and crosses the ego's
    turning path (conflict point x = -0.2, y = FILTER_Y). The car's centre is at
    x = -7.5 at t = 0."""
    road = intersection(filter_lane=True)
    k = _steps(spec.duration)
    car_line = route_line(road, [7, 20, 5])
    # Creeps on from x = -7.5 (its front at the box edge), pulls away at t = 7.5 s.
    s0 = _arc_length_at(car_line, (-BOX - 2.25, -LANE / 2))
    car = waiting(car_line, s0, spec.occluder_speed, np.inf, 7.5, 6.0, k)
    obstacles = [mover(101, AgentType.CAR, "car", 4.5, 1.8, car)]
    if hidden:
        # Where the ego's turn (radius BOX + LANE / 2 about (-BOX, -BOX)) crosses the lane.
        x_conf = -BOX + float(np.sqrt((BOX + LANE / 2) ** 2 - (FILTER_Y + BOX) ** 2))
        line = route_line(road, [34, 35, 36])
        obstacles.append(
            _hidden_user(line, (x_conf, FILTER_Y), spec, k, AgentType.BICYCLE, "bicycle", 2.0, 0.9)
        )
    return _from_south("left-turn-cyclist", road, spec, WEST_GOAL, obstacles)


def left_turn_truck(spec: Spec, hidden: bool) -> World:
    """Ego from the south turns left (west). An oncoming truck creeps towards the
    intersection (it waits to turn left and yields to the ego); a cyclist on the bicycle
    lane beside it rides straight on, hidden from the ego by the truck until it passes
    the truck's front, and crosses the ego's turning path (conflict point x = -4.4,
    y = 1.7)."""
    road = intersection()
    k = _steps(spec.duration)
    line = route_line(road, [4, 14, 2])
    # Creeps up to the box edge (front 0.15 m short of it), waits, pulls away at t = 10 s.
    s_front = _arc_length_at(line, (-LANE / 2, BOX + 0.15)) - 4.5
    truck = waiting(
        line, s_front - spec.occluder_speed * 3.5, spec.occluder_speed, s_front, 10.0, 6.0, k
    )
    obstacles = [mover(101, AgentType.TRUCK, "truck", 9.0, 2.5, truck)]
    if hidden:
        line = route_line(road, [31, 32, 33])
        obstacles.append(
            _hidden_user(
                line, (-LANE - BIKE / 2, 1.7), spec, k, AgentType.BICYCLE, "bicycle", 2.0, 0.9
            )
        )
    return _from_south("left-turn-truck", road, spec, WEST_GOAL, obstacles)


def right_turn_pedestrian(spec: Spec, hidden: bool) -> World:
    """Ego from the south turns right (east) around the building corner; a pedestrian
    waits on the sidewalk just past the corner, then crosses the east arm and reaches the
    ego's lane centre (x = 10.25, y = -1.75) at hidden_time."""
    road = intersection()
    k = _steps(spec.duration)
    obstacles: list[Obstacle] = []
    if hidden:
        line = np.array([[BOX + 5.0, -LANE - 1.5], [BOX + 5.0, LANE + 3.0]])
        obstacles.append(
            _hidden_user(
                line, (BOX + 5.0, -LANE / 2), spec, k, AgentType.PEDESTRIAN, "pedestrian", 0.3, 0.5
            )
        )
    goal = shapely.box(BOX + 30, -LANE, BOX + 40, 0.0)
    return _from_south("right-turn-pedestrian", road, spec, goal, obstacles)


def parked_cars_pedestrian(spec: Spec, hidden: bool) -> World:
    """A street lined with parked cars on the right; a pedestrian waits in a gap between
    two of them, then steps out and reaches the ego's lane centre (x = 52.5, y = 0) at
    hidden_time."""
    road = parked_street()
    k = _steps(spec.duration)
    xs = [30.0, 36.0, 42.0, 48.0, 57.0, 63.0, 69.0, 75.0, 81.0]
    obstacles: list[Obstacle] = [parked(301 + i, x, -3.0) for i, x in enumerate(xs)]
    if hidden:
        line = np.array([[52.5, -3.5], [52.5, 6.0]])
        obstacles.append(
            _hidden_user(line, (52.5, 0.0), spec, k, AgentType.PEDESTRIAN, "pedestrian", 0.3, 0.5)
        )
    goal = shapely.box(120.0, -LANE / 2, 130.0, LANE / 2)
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
