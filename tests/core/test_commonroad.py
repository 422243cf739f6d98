"""core.commonroad against the real commonroad-io: loading, writing, round trips, bad input."""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely

from occluscope.core.commonroad import (
    OPEN_END_STEP,
    ScenarioError,
    ScenarioWarning,
    load_world,
    write_world,
)
from occluscope.core.shapes import lanelet_polygon
from occluscope.core.types import AgentType
from occluscope.core.world import Goal, Lanelet, Obstacle, PlanningProblem, RoadMap, World

# --------------------------------------------------------------------------- XML builders


def pt(x: float, y: float) -> str:
    return f"<point><x>{x}</x><y>{y}</y></point>"


def ctr(x: float, y: float) -> str:
    return f"<center><x>{x}</x><y>{y}</y></center>"


def exact(tag: str, value: float) -> str:
    return f"<{tag}><exact>{value}</exact></{tag}>"


def interval(tag: str, lo: float, hi: float) -> str:
    return f"<{tag}><intervalStart>{lo}</intervalStart><intervalEnd>{hi}</intervalEnd></{tag}>"


def lanelet_xml(
    lid: int,
    x0: float,
    y0: float = 0.0,
    *,
    length: float = 20.0,
    width: float = 3.5,
    n: int = 3,
    links: str = "",
    types: tuple[str, ...] = ("urban",),
    left: list[tuple[float, float]] | None = None,
    right: list[tuple[float, float]] | None = None,
) -> str:
    xs = np.linspace(x0, x0 + length, n)
    left = left if left is not None else [(x, y0 + width / 2) for x in xs]
    right = right if right is not None else [(x, y0 - width / 2) for x in xs]
    lb = "".join(pt(*p) for p in left)
    rb = "".join(pt(*p) for p in right)
    ty = "".join(f"<laneletType>{t}</laneletType>" for t in types)
    return (
        f'<lanelet id="{lid}"><leftBound>{lb}</leftBound><rightBound>{rb}</rightBound>'
        f"{links}{ty}</lanelet>"
    )


def road_xml(extra_1: str = "") -> str:
    """Lanelet 1 (x 0..20) -> 2 (x 20..40); lanelet 3 runs left of 1 in the same direction;
    lanelet 4 runs left of 3 in the opposite direction."""
    return (
        lanelet_xml(
            1,
            0,
            links='<successor ref="2"/><adjacentLeft ref="3" drivingDir="same"/>',
            types=("urban", "mainCarriageWay"),
        )
        + extra_1
        + lanelet_xml(2, 20, links='<predecessor ref="1"/>')
        + lanelet_xml(
            3,
            0,
            3.5,
            links='<adjacentRight ref="1" drivingDir="same"/>'
            '<adjacentLeft ref="4" drivingDir="opposite"/>',
        )
        + lanelet_xml(
            4,
            20,
            7.0,
            length=-20,
            links='<adjacentLeft ref="3" drivingDir="opposite"/>',
            types=("unknown",),
        )
    )


def init_xml(
    x: float, y: float, h: float | None = 0.0, v: float | None = 5.0, tag: str = "initialState"
) -> str:
    s = f"<{tag}><position>{pt(x, y)}</position>"
    if h is not None:
        s += exact("orientation", h)
    s += exact("time", 0)
    if v is not None:
        s += exact("velocity", v)
    s += exact("yawRate", 0.0) + exact("slipAngle", 0.0)
    return s + f"</{tag}>"


TIME_GOAL = "<goalState>" + interval("time", 10, 50) + "</goalState>"


def problem_xml(pid: int = 100, x: float = 2.0, y: float = 0.0, goal: str = TIME_GOAL) -> str:
    return f'<planningProblem id="{pid}">{init_xml(x, y)}{goal}</planningProblem>'


def rect(length: float = 4.5, width: float = 1.8) -> str:
    return f"<rectangle><length>{length}</length><width>{width}</width></rectangle>"


def state_xml(
    t: int, x: float, y: float, h: float | None = 0.0, v: float | None = 10.0, a: float = 0.0
) -> str:
    s = f"<state><position>{pt(x, y)}</position>"
    if h is not None:
        s += exact("orientation", h)
    s += exact("time", t)
    if v is not None:
        s += exact("velocity", v) + exact("acceleration", a)
    return s + "</state>"


def car_xml(oid: int = 10, otype: str = "car", steps: int = 5, shape: str = "") -> str:
    traj = "".join(state_xml(k, 5 + k, 0.0) for k in range(1, steps))
    return (
        f'<dynamicObstacle id="{oid}"><type>{otype}</type><shape>{shape or rect()}</shape>'
        f"{init_xml(5, 0.0, 0.0, 10.0)}<trajectory>{traj}</trajectory></dynamicObstacle>"
    )


def parked_xml(oid: int = 11, shape: str = "", otype: str = "parkedVehicle") -> str:
    return (
        f'<staticObstacle id="{oid}"><type>{otype}</type><shape>{shape or rect()}</shape>'
        f"{init_xml(30, -1.0, 0.0, 0.0)}</staticObstacle>"
    )


def scenario_xml(
    body: str = "",
    *,
    road: str | None = None,
    problems: str | None = None,
    version: str = "2020a",
    dt: str = "0.1",
    bid: str = "ZAM_Test-1_1_T-1",
) -> str:
    head = (
        f'<?xml version="1.0" encoding="UTF-8"?>\n<commonRoad timeStepSize="{dt}" '
        f'commonRoadVersion="{version}" author="t" affiliation="t" source="hand" '
        f'benchmarkID="{bid}" date="2026-01-01">'
        "<location><geoNameId>-999</geoNameId><gpsLatitude>999</gpsLatitude>"
        "<gpsLongitude>999</gpsLongitude></location><scenarioTags><urban/></scenarioTags>"
    )
    road = road_xml() if road is None else road
    problems = problem_xml() if problems is None else problems
    return head + road + body + problems + "</commonRoad>"


def put(tmp_path: Path, text: str | bytes, name: str = "scenario.xml") -> Path:
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


# --------------------------------------------------------------------------- World builders


def straight(lid: int, x0: float, y0: float, n: int = 4, **kw) -> Lanelet:
    xs = np.linspace(x0, x0 + 25.0, n)
    left = np.column_stack([xs, np.full(n, y0 + 1.75)])
    right = np.column_stack([xs, np.full(n, y0 - 1.75)])
    return Lanelet(
        id=lid,
        left=left,
        right=right,
        center=0.5 * (left + right),
        polygon=lanelet_polygon(left, right),
        **kw,
    )


def grid_road(nx: int, ny: int, speed: float | None = 13.89) -> RoadMap:
    """ny parallel lanes of nx lanelets each; ids 1.. row by row."""
    lanelets = {}
    for j in range(ny):
        for i in range(nx):
            lid = 1 + j * nx + i
            lanelets[lid] = straight(
                lid,
                25.0 * i,
                3.5 * j,
                successors=(lid + 1,) if i < nx - 1 else (),
                predecessors=(lid - 1,) if i > 0 else (),
                left_neighbor=lid + nx if j < ny - 1 else None,
                right_neighbor=lid - nx if j > 0 else None,
                types=("urban",) if j else ("urban", "mainCarriageWay", "busLane"),
                speed_limit=speed if j == 0 else None,
            )
    drivable = shapely.union_all([ll.polygon for ll in lanelets.values()])
    return RoadMap(lanelets=lanelets, drivable=drivable)


def sample_world(goal: Goal | None = None, obstacles: tuple[Obstacle, ...] | None = None) -> World:
    road = grid_road(3, 2)
    k = 30
    t = np.arange(k) * 0.1
    car = np.column_stack(
        [5 + 8 * t + 0.5 * t**2, np.zeros(k), np.full(k, 0.01), 8 + t, np.ones(k)]
    )
    ped = np.array([[40.0, 5.5, 1.2, 0.0, 0.0]])
    bld = shapely.Polygon([(10, 8), (30, 8), (30, 20), (10, 20)])
    if obstacles is None:
        obstacles = (
            Obstacle(10001, AgentType.CAR, "car", False, 4.5, 1.8, 0, car),
            Obstacle(
                10002,
                AgentType.STATIC,
                "parkedVehicle",
                True,
                4.2,
                1.7,
                0,
                np.array([[60.0, -1.0, 0.1, 0.0, 0.0]]),
            ),
            Obstacle(10003, AgentType.PEDESTRIAN, "pedestrian", False, 0.6, 0.6, 0, ped),
            Obstacle(
                10004,
                AgentType.STATIC,
                "building",
                True,
                20.0,
                12.0,
                0,
                np.array([[20.0, 14.0, 0.0, 0.0, 0.0]]),
                footprints=(bld,),
            ),
        )
    goal = goal or Goal(lanelets=(3,), time=(1.0, 6.0), velocity=(0.0, 12.0))
    problem = PlanningProblem(id=20000, x=2.0, y=0.0, heading=0.0, v=6.0, time=0.0, goal=goal)
    return World("ZAM_Occluscope-1_1_T-1", "test", 0.1, road, obstacles, problem)


def same_geom(a, b, tol: float = 1e-4) -> bool:
    return a.symmetric_difference(b).area <= tol * max(a.area, 1.0)


# --------------------------------------------------------------------------- loading


def test_load_2020a_hand_written(tmp_path: Path) -> None:
    body = car_xml() + parked_xml()
    w = load_world(put(tmp_path, scenario_xml(body)))
    assert w.dt == pytest.approx(0.1)
    assert w.scenario_id == "ZAM_Test-1_1_T-1"
    assert sorted(w.road.lanelets) == [1, 2, 3, 4]
    l1 = w.road.lanelets[1]
    assert l1.successors == (2,) and w.road.lanelets[2].predecessors == (1,)
    assert l1.left_neighbor == 3 and w.road.lanelets[3].right_neighbor == 1
    assert w.road.lanelets[3].left_neighbor is None  # opposite direction is dropped
    assert l1.types == ("urban", "mainCarriageWay") and w.road.lanelets[4].types == ()
    assert l1.polygon.area == pytest.approx(70.0)
    np.testing.assert_allclose(l1.center[:, 1], 0.0)
    assert w.road.drivable.area == pytest.approx(4 * 70.0, rel=1e-3)
    car, parked = w.obstacles
    assert (car.id, car.kind, car.role, car.static) == (10, AgentType.CAR, "car", False)
    assert car.t0 == 0 and car.states.shape == (5, 5) and car.footprints is None
    np.testing.assert_allclose(car.states[:, 0], [5, 6, 7, 8, 9])
    np.testing.assert_allclose(car.states[:, 3], 10.0)
    assert (car.length, car.width) == (4.5, 1.8)
    assert parked.kind == AgentType.STATIC and parked.role == "parkedVehicle" and parked.static
    assert parked.state_at(100) is not None
    pp = w.problem
    assert (pp.id, pp.x, pp.y, pp.v, pp.time) == (100, 2.0, 0.0, 5.0, 0.0)
    assert pp.goal.time == pytest.approx((1.0, 5.0)) and pp.goal.area is None
    assert pp.goal.lanelets == () and pp.goal.velocity is None


def test_load_2018b_with_speed_limit(tmp_path: Path) -> None:
    def ll18(lid: int, x0: float, links: str) -> str:
        lb = pt(x0, 1.75) + pt(x0 + 20, 1.75) + "<lineMarking>solid</lineMarking>"
        rb = pt(x0, -1.75) + pt(x0 + 20, -1.75)
        return (
            f'<lanelet id="{lid}"><leftBound>{lb}</leftBound><rightBound>{rb}</rightBound>'
            f"{links}<speedLimit>13.9</speedLimit></lanelet>"
        )

    traj = "".join(state_xml(k, 5 + 2 * k, 0.0, 0.0, 10.0) for k in range(1, 4))
    xml = (
        '<?xml version="1.0" encoding="UTF-8"?>\n<commonRoad commonRoadVersion="2018b" '
        'benchmarkID="ZAM_Old-1_1_T-1" timeStepSize="0.2" author="a" affiliation="b" '
        'source="c" date="2018-01-01" tags="urban">'
        + ll18(1, 0, '<successor ref="2"/>')
        + ll18(2, 20, '<predecessor ref="1"/>')
        + '<obstacle id="10"><role>dynamic</role><type>car</type><shape>'
        + rect(4.0, 2.0)
        + "</shape>"
        + init_xml(5, 0, 0, 10)
        + f"<trajectory>{traj}</trajectory></obstacle>"
        + '<obstacle id="11"><role>static</role><type>parkedVehicle</type><shape>'
        + rect(4.0, 2.0)
        + "</shape>"
        + init_xml(30, -1, 0, 0)
        + "</obstacle>"
        + problem_xml(goal="<goalState>" + interval("time", 5, 20) + "</goalState>")
        + "</commonRoad>"
    )
    w = load_world(put(tmp_path, xml))
    assert w.dt == 0.2
    assert w.road.lanelets[1].speed_limit == pytest.approx(13.9)
    assert w.road.lanelets[1].successors == (2,)
    car, parked = w.obstacles
    assert car.kind == AgentType.CAR and car.states.shape == (4, 5)
    np.testing.assert_allclose(car.states[:, 0], [5, 7, 9, 11])
    assert parked.static and parked.role == "parkedVehicle"
    assert w.problem.goal.time == pytest.approx((1.0, 4.0))


def test_traffic_sign_and_light(tmp_path: Path) -> None:
    sign = (
        '<trafficSign id="500"><trafficSignElement><trafficSignID>274</trafficSignID>'
        f"<additionalValue>8.33</additionalValue></trafficSignElement><position>{pt(0, -2)}"
        "</position></trafficSign>"
        '<trafficSign id="501" virtual="false"><trafficSignElement>'
        "<trafficSignID>206</trafficSignID>"
        f"</trafficSignElement><position>{pt(40, -2)}</position></trafficSign>"
        '<trafficSign id="502"><trafficSignElement><trafficSignID>274</trafficSignID>'
        f"<additionalValue>5</additionalValue></trafficSignElement><position>{pt(9, 9)}"
        "</position></trafficSign>"  # referenced by no lanelet
        '<trafficLight id="600"><cycle><cycleElement><duration>10</duration><color>red</color>'
        "</cycleElement><cycleElement><duration>10</duration><color>green</color>"
        f"</cycleElement></cycle><position>{pt(40, -2)}</position></trafficLight>"
    )
    road = (
        lanelet_xml(1, 0, links='<successor ref="2"/>').replace(
            "</lanelet>", '<trafficSignRef ref="500"/></lanelet>'
        )
        + lanelet_xml(2, 20, links='<predecessor ref="1"/>').replace(
            "</lanelet>",
            '<trafficSignRef ref="501"/><trafficLightRef ref="600"/></lanelet>',
        )
        + sign
    )
    w = load_world(put(tmp_path, scenario_xml(road=road, bid="DEU_Signs-1_1_T-1")))
    assert w.road.lanelets[1].speed_limit == pytest.approx(8.33)
    assert w.road.lanelets[2].speed_limit is None


def test_trajectory_without_velocity_or_orientation(tmp_path: Path) -> None:
    traj = "".join(state_xml(k, 5 + 2 * k, 0.5 * k, h=None, v=None) for k in range(1, 6))
    body = (
        f'<dynamicObstacle id="10"><type>bicycle</type><shape>{rect(1.8, 0.6)}</shape>'
        f"{init_xml(5, 0, h=None, v=None)}<trajectory>{traj}</trajectory></dynamicObstacle>"
    )
    (ob,) = load_world(put(tmp_path, scenario_xml(body))).obstacles
    assert ob.kind == AgentType.BICYCLE
    np.testing.assert_allclose(ob.states[:, 2], math.atan2(0.5, 2.0))
    np.testing.assert_allclose(ob.states[:, 3], math.hypot(2.0, 0.5) / 0.1)
    np.testing.assert_allclose(ob.states[:, 4], 0.0, atol=1e-6)


def test_set_based_prediction_gives_footprints(tmp_path: Path) -> None:
    occ = (
        "<occupancy><shape><circle><radius>0.5</radius>"
        + ctr(10, 1)
        + "</circle></shape>"
        + exact("time", 1)
        + "</occupancy><occupancy><shape><polygon>"
        + pt(10, 1.5)
        + pt(11, 1.5)
        + pt(11, 2.5)
        + pt(10, 2.5)
        + "</polygon></shape>"
        + interval("time", 2, 3)
        + "</occupancy>"
    )
    body = (
        '<dynamicObstacle id="12"><type>pedestrian</type><shape><circle><radius>0.3</radius>'
        f"</circle></shape>{init_xml(10, 0.5, 1.57, 1.0)}<occupancySet>{occ}</occupancySet>"
        "</dynamicObstacle>"
    )
    (ob,) = load_world(put(tmp_path, scenario_xml(body))).obstacles
    assert ob.kind == AgentType.PEDESTRIAN and not ob.static
    assert ob.states.shape == (4, 5) and len(ob.footprints) == 4
    assert ob.length == pytest.approx(0.6) and ob.width == pytest.approx(0.6)
    assert ob.footprints[0].area == pytest.approx(math.pi * 0.09, rel=0.02)
    assert ob.footprints[1].area == pytest.approx(math.pi * 0.25, rel=0.02)
    np.testing.assert_allclose(ob.states[1, :2], [10, 1], atol=1e-9)
    np.testing.assert_allclose(ob.states[2, :2], [10.5, 2.0])
    np.testing.assert_allclose(ob.states[3, :2], [10.5, 2.0])
    assert ob.states[0, 2] == pytest.approx(1.57)
    assert np.all(np.isfinite(ob.states))


def test_obstacle_without_prediction_and_moving_unknown(tmp_path: Path) -> None:
    body = (
        f'<dynamicObstacle id="10"><type>truck</type><shape>{rect(10, 2.5)}</shape>'
        f"{init_xml(15, 0, 0, 0)}</dynamicObstacle>" + car_xml(11, otype="unknown")
    )
    truck, thing = load_world(put(tmp_path, scenario_xml(body))).obstacles
    assert truck.kind == AgentType.TRUCK and truck.states.shape == (1, 5) and not truck.static
    assert truck.state_at(50) is not None  # a single state stays
    assert thing.kind == AgentType.STATIC and thing.role == "unknown" and not thing.static


def test_building_polygon_circle_and_shape_group_obstacles(tmp_path: Path) -> None:
    building = (
        '<environmentObstacle id="13"><type>building</type><shape><polygon>'
        + pt(0, 10)
        + pt(20, 10)
        + pt(20, 16)
        + pt(0, 16)
        + "</polygon></shape></environmentObstacle>"
    )
    tri = "<polygon>" + pt(-1, -1) + pt(2, 0) + pt(-1, 1) + "</polygon>"
    group = rect(2, 1).replace("</rectangle>", f"{ctr(1, 0)}</rectangle>")
    group += rect(2, 1).replace("</rectangle>", f"{ctr(-1, 0)}</rectangle>")
    body = (
        parked_xml(11, shape=tri, otype="constructionZone")
        + parked_xml(12, shape="<circle><radius>0.5</radius></circle>", otype="roadBoundary")
        + parked_xml(14, shape=group)
        + building
    )
    tri_ob, circ, bld, grp = load_world(put(tmp_path, scenario_xml(body))).obstacles
    assert tri_ob.role == "constructionZone" and tri_ob.kind == AgentType.STATIC
    assert tri_ob.footprints[0].area == pytest.approx(3.0)
    assert tri_ob.footprints[0].centroid.x == pytest.approx(30.0)
    assert circ.length == circ.width == pytest.approx(1.0)
    assert circ.footprints[0].area == pytest.approx(math.pi * 0.25, rel=0.02)
    assert grp.footprints[0].area == pytest.approx(4.0) and grp.length == pytest.approx(4.0)
    assert bld.role == "building" and bld.static and bld.kind == AgentType.STATIC
    assert (bld.length, bld.width) == (pytest.approx(20.0), pytest.approx(6.0))
    np.testing.assert_allclose(bld.states[0, :2], [10, 13])
    assert bld.footprint_at(0).area == pytest.approx(120.0)


def test_goal_by_lanelets(tmp_path: Path) -> None:
    goal = (
        "<goalState>"
        + interval("time", 10, 40)
        + '<position><lanelet ref="2"/><lanelet ref="3"/></position>'
        + interval("velocity", 2, 9)
        + "</goalState>"
    )
    w = load_world(put(tmp_path, scenario_xml(problems=problem_xml(goal=goal))))
    g = w.problem.goal
    assert g.lanelets == (2, 3)
    assert same_geom(g.area, w.road.lanelets[2].polygon.union(w.road.lanelets[3].polygon))
    assert g.time == pytest.approx((1.0, 4.0)) and g.velocity == (2.0, 9.0)


@pytest.mark.parametrize(
    ("shape", "area"),
    [
        (
            "<rectangle><length>4</length><width>2</width><orientation>0.5</orientation>"
            f"{ctr(30, 0)}</rectangle>",
            8.0,
        ),
        (f"<circle><radius>2</radius>{ctr(30, 0)}</circle>", math.pi * 4),
        ("<polygon>" + pt(28, -1) + pt(32, -1) + pt(32, 1) + pt(28, 1) + "</polygon>", 8.0),
    ],
    ids=["rectangle", "circle", "polygon"],
)
def test_goal_by_shape(tmp_path: Path, shape: str, area: float) -> None:
    goal = "<goalState>" + interval("time", 0, 40) + f"<position>{shape}</position></goalState>"
    g = load_world(put(tmp_path, scenario_xml(problems=problem_xml(goal=goal)))).problem.goal
    assert g.lanelets == ()
    assert g.area.area == pytest.approx(area, rel=0.02)
    assert g.area.centroid.x == pytest.approx(30.0)
    assert g.time == pytest.approx((0.0, 4.0))


def test_several_goal_states_union_and_envelope(tmp_path: Path) -> None:
    goal = (
        "<goalState>"
        + interval("time", 10, 20)
        + f"<position><circle><radius>1</radius>{ctr(10, 0)}</circle>"
        + "</position>"
        + interval("velocity", 1, 3)
        + "</goalState><goalState>"
        + interval("time", 30, 60)
        + '<position><lanelet ref="2"/></position>'
        + interval("velocity", 2, 8)
        + "</goalState>"
    )
    w = load_world(put(tmp_path, scenario_xml(problems=problem_xml(goal=goal))))
    g = w.problem.goal
    assert g.lanelets == (2,)
    assert g.area.area == pytest.approx(70.0 + math.pi, rel=0.01)
    assert g.time == pytest.approx((1.0, 6.0)) and g.velocity == (1.0, 8.0)


def test_multiple_planning_problems(tmp_path: Path) -> None:
    goal2 = "<goalState>" + interval("time", 1, 2) + "</goalState>"
    problems = problem_xml(200, x=25.0, goal=goal2) + problem_xml(100, x=2.0)
    p = put(tmp_path, scenario_xml(problems=problems))
    assert load_world(p).problem.id == 100
    w = load_world(p, problem_id=200)
    assert (w.problem.id, w.problem.x) == (200, 25.0)
    assert w.problem.goal.time == pytest.approx((0.1, 0.2))
    with pytest.raises(ScenarioError, match=r"scenario\.xml.*7.*available.*100, 200"):
        load_world(p, problem_id=7)


def test_commonroad_noise_is_silenced(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    inter = (
        '<intersection id="700"><incoming id="701"><incomingLanelet ref="1"/>'
        '<successorsStraight ref="2"/></incoming></intersection>'
    )
    p = put(tmp_path, scenario_xml(inter, bid="my own id"))
    caplog.set_level(logging.DEBUG)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w = load_world(p)
    assert w.scenario_id == "my own id"
    assert not [r for r in caplog.records if r.name.startswith("commonroad")]


def test_points_with_z_coordinates(tmp_path: Path) -> None:
    road = road_xml().replace("</y></point>", "</y><z>1.5</z></point>")
    w = load_world(put(tmp_path, scenario_xml(road=road)))
    assert w.road.lanelets[1].left.shape == (3, 2)
    assert w.road.lanelets[1].polygon.area == pytest.approx(70.0)


def test_500_lanelets_write_and_load(tmp_path: Path) -> None:
    """A large network round-trips (how long it takes is `occluscope bench`'s business)."""
    w = sample_world()
    road = grid_road(26, 20)
    assert len(road.lanelets) >= 500
    w = replace(w, road=road)
    p = tmp_path / "big.xml"
    write_world(w, p)
    back = load_world(p)
    assert len(back.road.lanelets) == len(road.lanelets)
    assert back.road.drivable.area == pytest.approx(road.drivable.area, rel=1e-4)


# --------------------------------------------------------------------------- degenerate lanelets


def test_lanelet_with_one_point_is_skipped(tmp_path: Path) -> None:
    bad = lanelet_xml(9, 40, links='<predecessor ref="2"/>', n=2).replace(pt(60.0, 1.75), "")
    road = road_xml().replace(
        '<predecessor ref="1"/>', '<predecessor ref="1"/><successor ref="9"/>'
    )
    with pytest.warns(ScenarioWarning, match=r"scenario\.xml.*lanelet 9.*fewer than 2 points"):
        w = load_world(put(tmp_path, scenario_xml(road=road + bad)))
    assert 9 not in w.road.lanelets and w.road.lanelets[2].successors == ()


def test_zero_area_lanelet_is_skipped(tmp_path: Path) -> None:
    line = [(40.0, 0.0), (50.0, 0.0), (60.0, 0.0)]
    bad = lanelet_xml(9, 40, links='<predecessor ref="2"/>', left=line, right=line)
    with pytest.warns(ScenarioWarning, match=r"lanelet 9.*zero area"):
        w = load_world(put(tmp_path, scenario_xml(road=road_xml() + bad)))
    assert 9 not in w.road.lanelets and len(w.road.lanelets) == 4


def test_self_intersecting_lanelet_is_repaired(tmp_path: Path) -> None:
    bad = lanelet_xml(9, 40, left=[(40, 1.75), (60, -1.75)], right=[(40, -1.75), (60, 1.75)])
    with pytest.warns(ScenarioWarning, match=r"lanelet 9.*repaired"):
        w = load_world(put(tmp_path, scenario_xml(road=road_xml() + bad)))
    poly = w.road.lanelets[9].polygon
    assert poly.is_valid and poly.area == pytest.approx(35.0)


def test_boundaries_of_different_point_count_are_resampled(tmp_path: Path) -> None:
    bad = lanelet_xml(
        9, 40, left=[(40, 1.75), (60, 1.75)], right=[(40, -1.75), (45, -1.75), (60, -1.75)]
    )
    with pytest.warns(ScenarioWarning, match=r"lanelet 9.*resampled"):
        w = load_world(put(tmp_path, scenario_xml(road=road_xml() + bad)))
    ll = w.road.lanelets[9]
    assert ll.left.shape == ll.right.shape == (3, 2)
    assert ll.polygon.area == pytest.approx(70.0)


def test_only_degenerate_lanelets_is_an_error(tmp_path: Path) -> None:
    line = [(0.0, 0.0), (20.0, 0.0)]
    road = lanelet_xml(1, 0, left=line, right=line)
    with pytest.raises(ScenarioError, match=r"scenario\.xml.*nothing drivable"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            load_world(put(tmp_path, scenario_xml(road=road)))


def test_sliver_holes_are_closed(tmp_path: Path) -> None:
    # two lanelets leave a 5 mm gap between them over most of their length
    a = lanelet_xml(
        1,
        0,
        left=[(0, 1.75), (1, 1.75), (19, 1.75), (20, 1.75)],
        right=[(0, -1.75), (1, -1.75), (19, -1.75), (20, -1.75)],
    )
    b = lanelet_xml(
        2,
        0,
        left=[(0, 5.25), (1, 5.25), (19, 5.25), (20, 5.25)],
        right=[(0, 1.74), (1, 1.755), (19, 1.755), (20, 1.74)],
    )
    w = load_world(put(tmp_path, scenario_xml(road=a + b)))
    raw = shapely.union_all([ll.polygon for ll in w.road.lanelets.values()])
    assert len(raw.interiors) == 1  # the sliver is there ...
    assert w.road.drivable.geom_type == "Polygon"  # ... and closed in the drivable area
    assert len(w.road.drivable.interiors) == 0


# --------------------------------------------------------------------------- bad input


def expect_error(path: Path, *words: str, problem_id: int | None = None) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_world(path, problem_id)
    msg = str(info.value)
    assert path.name in msg, msg
    assert "\n" not in msg, msg
    for word in words:
        assert word.lower() in msg.lower(), msg
    assert info.value.__cause__ is None
    return info.value


def test_error_missing_file(tmp_path: Path) -> None:
    expect_error(tmp_path / "nope.xml", "not found")


def test_error_empty_file(tmp_path: Path) -> None:
    expect_error(put(tmp_path, "  \n"), "empty")


def test_error_not_xml(tmp_path: Path) -> None:
    expect_error(put(tmp_path, "lanelet 1: (0, 0) -> (20, 0)\n"), "not an XML")


def test_error_truncated_xml(tmp_path: Path) -> None:
    text = scenario_xml(car_xml())
    expect_error(put(tmp_path, text[: len(text) // 2]), "truncated")


def test_error_malformed_xml(tmp_path: Path) -> None:
    expect_error(put(tmp_path, "<commonRoad><lanelet id='1'></commonRoad>"), "malformed")


def test_error_not_commonroad(tmp_path: Path) -> None:
    expect_error(put(tmp_path, "<html><body>hello</body></html>"), "not a CommonRoad")


def test_error_unsupported_version(tmp_path: Path) -> None:
    expect_error(put(tmp_path, scenario_xml(version="2017a")), "unsupported", "2017a")


def test_error_no_planning_problem(tmp_path: Path) -> None:
    expect_error(put(tmp_path, scenario_xml(problems="")), "no planning problem")


def test_error_ego_off_drivable_area(tmp_path: Path) -> None:
    expect_error(
        put(tmp_path, scenario_xml(problems=problem_xml(x=2.0, y=50.0))), "off the drivable"
    )


def test_error_unknown_obstacle_type(tmp_path: Path) -> None:
    expect_error(
        put(tmp_path, scenario_xml(car_xml(otype="spaceship"))),
        "unknown obstacle type",
        "spaceship",
    )


@pytest.mark.parametrize("size", [(0.0, 1.8), (4.5, -1.0)], ids=["zero", "negative"])
def test_error_obstacle_size(tmp_path: Path, size: tuple[float, float]) -> None:
    expect_error(put(tmp_path, scenario_xml(car_xml(shape=rect(*size)))), "size", "10")


def test_error_zero_radius_obstacle(tmp_path: Path) -> None:
    shape = "<circle><radius>0</radius></circle>"
    expect_error(put(tmp_path, scenario_xml(parked_xml(shape=shape))), "size")


@pytest.mark.parametrize("value", ["NaN", "inf", "-INF"])
def test_error_non_finite_coordinates(tmp_path: Path, value: str) -> None:
    text = scenario_xml(car_xml()).replace("<x>7</x>", f"<x>{value}</x>", 1)
    assert value in text
    expect_error(put(tmp_path, text), "NaN or infinite")


def test_error_non_finite_lanelet_point(tmp_path: Path) -> None:
    road = road_xml().replace("<x>10.0</x>", "<x>nan</x>", 1)
    expect_error(put(tmp_path, scenario_xml(road=road)), "NaN or infinite", "lanelet")


def test_error_malformed_number(tmp_path: Path) -> None:
    road = road_xml().replace("<x>10.0</x>", "<x>ten</x>", 1)
    expect_error(put(tmp_path, scenario_xml(road=road)), "malformed number")


def test_error_goal_on_unknown_lanelet(tmp_path: Path) -> None:
    goal = "<goalState>" + interval("time", 1, 9) + '<position><lanelet ref="77"/></position>'
    goal += "</goalState>"
    expect_error(put(tmp_path, scenario_xml(problems=problem_xml(goal=goal))), "unknown lanelet 77")


def test_error_from_inside_commonroad_is_one_line(tmp_path: Path) -> None:
    # an obstacle reusing a lanelet id: commonroad-io's own ValueError, wrapped
    expect_error(put(tmp_path, scenario_xml(car_xml(oid=2))), "could not read", "already used")


# --------------------------------------------------------------------------- writing


def assert_same_world(a: World, b: World) -> None:
    assert b.dt == a.dt and b.scenario_id == a.scenario_id
    assert sorted(a.road.lanelets) == sorted(b.road.lanelets)
    for lid, la in a.road.lanelets.items():
        lb = b.road.lanelets[lid]
        np.testing.assert_allclose(lb.left, la.left, atol=1e-5)
        np.testing.assert_allclose(lb.right, la.right, atol=1e-5)
        np.testing.assert_allclose(lb.center, la.center, atol=1e-5)
        assert same_geom(la.polygon, lb.polygon)
        assert (lb.successors, lb.predecessors) == (la.successors, la.predecessors)
        assert (lb.left_neighbor, lb.right_neighbor) == (la.left_neighbor, la.right_neighbor)
        assert lb.types == la.types
        assert lb.speed_limit == la.speed_limit
    assert same_geom(a.road.drivable, b.road.drivable)
    assert [o.id for o in a.obstacles] == [o.id for o in b.obstacles]
    for oa, ob in zip(a.obstacles, b.obstacles, strict=True):
        assert (ob.kind, ob.role, ob.static, ob.t0) == (oa.kind, oa.role, oa.static, oa.t0)
        assert (ob.length, ob.width) == (pytest.approx(oa.length), pytest.approx(oa.width))
        k = oa.states.shape[0]
        np.testing.assert_allclose(ob.states[:k], oa.states, atol=1e-5)
        assert (oa.footprints is None) == (ob.footprints is None)
        for fa, fb in zip(oa.footprints or (), ob.footprints or (), strict=False):
            assert same_geom(fa, fb)
    pa, pb = a.problem, b.problem
    assert (pb.id, pb.x, pb.y, pb.heading, pb.v, pb.time) == (
        pa.id,
        pa.x,
        pa.y,
        pa.heading,
        pa.v,
        pa.time,
    )
    ga, gb = pa.goal, pb.goal
    assert gb.lanelets == ga.lanelets and gb.velocity == ga.velocity
    assert (ga.time is None) == (gb.time is None)
    if ga.time is not None:
        assert gb.time == pytest.approx(ga.time)
    assert (ga.area is None) == (gb.area is None)
    if ga.area is not None:
        assert same_geom(ga.area, gb.area)


def test_round_trip(tmp_path: Path) -> None:
    w = sample_world()
    # the goal area is what loading a lanelet goal gives: the lanelet's polygon
    goal = replace(w.problem.goal, area=w.road.lanelets[3].polygon)
    w = replace(w, problem=replace(w.problem, goal=goal))
    p = tmp_path / "rt.xml"
    write_world(w, p)
    back = load_world(p)
    assert back.source == str(p)
    assert_same_world(w, back)
    ped = back.obstacle_by_id[10003]
    assert ped.states.shape[0] == 61  # held up to the goal's end (6 s)
    np.testing.assert_allclose(ped.states, np.repeat(w.obstacle_by_id[10003].states, 61, axis=0))
    assert back.road.lanelets[1].speed_limit == 13.89
    # and again: load(write(load(write(w)))) is stable
    p2 = tmp_path / "rt2.xml"
    write_world(back, p2)
    assert_same_world(back, load_world(p2))


def test_round_trip_area_goal_open_time_and_odd_geometry(tmp_path: Path) -> None:
    goal = Goal(area=shapely.Polygon([(60, -1), (70, -1), (70, 1), (60, 1)]))
    k = 12
    xs = 5 + np.arange(k) * 0.5
    states = np.column_stack([xs, np.full(k, 3.5), np.zeros(k), np.full(k, 5.0), np.zeros(k)])
    arrow = shapely.Polygon([(-1, -0.5), (0.5, -0.5), (1, 0), (0.5, 0.5), (-1, 0.5)])
    rigid = tuple(shapely.affinity.translate(arrow, x, 3.5) for x in xs)
    growing = tuple(shapely.Point(40, 5).buffer(0.3 + 0.1 * i) for i in range(k))
    grow_states = np.column_stack(
        [np.full(k, 40.0), np.full(k, 5.0), np.zeros(k), np.zeros(k), np.zeros(k)]
    )
    pillar = shapely.Polygon([(50, 8), (51, 8), (51, 9), (50, 9)])
    obstacles = (
        Obstacle(1001, AgentType.BICYCLE, "bicycle", False, 2.0, 1.0, 0, states, rigid),
        Obstacle(
            1002, AgentType.PEDESTRIAN, "pedestrian", False, 0.6, 0.6, 0, grow_states, growing
        ),
        Obstacle(
            1003,
            AgentType.STATIC,
            "pillar",
            True,
            1.0,
            1.0,
            0,
            np.array([[50.5, 8.5, 0, 0, 0]]),
            (pillar,),
        ),
    )
    w = sample_world(goal=goal, obstacles=obstacles)
    p = tmp_path / "odd.xml"
    write_world(w, p)
    back = load_world(p)
    assert back.problem.goal.time is None and back.problem.goal.lanelets == ()
    assert same_geom(back.problem.goal.area, goal.area)
    bike, ped, pil = back.obstacles
    np.testing.assert_allclose(bike.states, states, atol=1e-5)
    assert all(same_geom(a, b) for a, b in zip(rigid, bike.footprints, strict=True))
    assert bike.length == pytest.approx(2.0) and bike.width == pytest.approx(1.0)
    assert len(ped.footprints) == k
    assert all(same_geom(a, b, 1e-3) for a, b in zip(growing, ped.footprints, strict=True))
    np.testing.assert_allclose(ped.states[:, :2], grow_states[:, :2], atol=1e-4)
    assert pil.role == "pillar" and same_geom(pil.footprints[0], pillar)


def test_write_boundaries_of_different_point_count(tmp_path: Path) -> None:
    w = sample_world()
    left = np.array([[0.0, 1.75], [10.0, 1.75], [25.0, 1.75]])
    right = np.array([[0.0, -1.75], [5.0, -1.75], [20.0, -1.75], [25.0, -1.75]])
    odd = replace(
        w.road.lanelets[1],
        left=left,
        right=right,
        center=np.array([[0.0, 0.0], [25.0, 0.0]]),
        polygon=lanelet_polygon(left, right),
    )
    road = RoadMap({**w.road.lanelets, 1: odd}, w.road.drivable)
    p = tmp_path / "odd.xml"
    write_world(replace(w, road=road), p)
    ll = load_world(p).road.lanelets[1]
    assert ll.left.shape == ll.right.shape == (5, 2)
    assert same_geom(ll.polygon, odd.polygon)
    assert ll.successors == (2,) and ll.left_neighbor == 4


def test_written_files_are_reproducible(tmp_path: Path) -> None:
    w = sample_world()
    a, b = tmp_path / "a.xml", tmp_path / "b.xml"
    write_world(w, a, tags=("urban", "simulated", "turn_left"))
    write_world(w, b, tags=("turn_left", "urban", "simulated"))
    assert a.read_bytes() == b.read_bytes()
    assert load_world(a).road.lanelets[1].types == ("urban", "mainCarriageWay", "busLane")


def test_write_replaces_atomically(tmp_path: Path) -> None:
    p = tmp_path / "out.xml"
    p.write_text("old content")
    write_world(sample_world(), p)
    assert load_world(p).problem.id == 20000
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out.xml"]
    text = p.read_text()
    assert 'commonRoadVersion="2020a"' in text and 'author="occluscope"' in text


def test_write_errors_leave_the_old_file(tmp_path: Path) -> None:
    p = tmp_path / "out.xml"
    p.write_text("old content")
    w = sample_world()
    clash = Obstacle(3, AgentType.CAR, "car", False, 4.5, 1.8, 0, np.array([[5.0, 0, 0, 0, 0]]))
    bad = replace(w, obstacles=(clash,))
    with pytest.raises(ScenarioError, match=r"out\.xml.*id 3.*unique"):
        write_world(bad, p)
    late = Obstacle(99, AgentType.CAR, "car", False, 4.5, 1.8, 5, np.array([[5.0, 0, 0, 0, 0]]))
    bad = replace(w, obstacles=(late,))
    with pytest.raises(ScenarioError, match=r"out\.xml.*time step 5"):
        write_world(bad, p)
    with pytest.raises(ScenarioError, match=r"unknown scenario tag"):
        write_world(w, p, tags=("nonsense",))
    assert p.read_text() == "old content"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out.xml"]


def test_open_end_constant() -> None:
    assert OPEN_END_STEP > 10**6


def test_trajectory_gaps_are_interpolated_with_a_warning(tmp_path: Path) -> None:
    """Recorded data drops states now and then: the missing steps are filled in linearly
    (heading along the shorter turn), and a warning names the obstacle and the gaps."""
    states = [(1, 6.0, 3.1), (2, 7.0, -3.1), (5, 10.0, -3.1), (6, 11.0, -3.1), (9, 14.0, -3.1)]
    traj = "".join(state_xml(k, x, 0.0, h) for k, x, h in states)
    obst = (
        f'<dynamicObstacle id="10"><type>car</type><shape>{rect()}</shape>'
        f"{init_xml(5, 0.0, 3.1, 10.0)}<trajectory>{traj}</trajectory></dynamicObstacle>"
    )
    with pytest.warns(
        ScenarioWarning, match=r"obstacle 10: 4 missing .* \(3-4, 7-8\) interpolated"
    ):
        w = load_world(put(tmp_path, scenario_xml(obst)))
    o = w.obstacle_by_id[10]
    assert o.t0 == 0 and o.states.shape[0] == 10
    np.testing.assert_allclose(o.states[:, 0], 5.0 + np.arange(10))
    # between -3.1 and 3.1 rad the short way round passes pi, not 0
    assert np.all(np.abs(np.cos(o.states[:, 2]) + 1.0) < 2e-3)
