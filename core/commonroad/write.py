"""Writing a `World` as a schema-valid CommonRoad 2020a XML file (`write_world`).

What the 2020a schema forces on writing:


- ids are unique across lanelets, obstacles and the planning problem; every obstacle
  and the planning problem start at time step 0 (otherwise: ScenarioError).
- static obstacles with role building/pillar/median_strip become environment obstacles
  (absolute polygon); other static ones StaticObstacles (rectangle, or the footprint as a
  polygon shape). A dynamic obstacle needs a prediction: one with a single state is
  written holding that state up to the scenario horizon (last obstacle step or goal end).
- dynamic obstacles with footprints are written as a polygon shape moving along the
  trajectory if the footprints are rigid copies of the first one, else as a set-based
  prediction (loading then takes the states from the footprint centroids).
- a goal with lanelets is written by lanelet (loading gives the lanelets' union as area);
  goal areas lose their holes. Headings beyond +-2 pi are wrapped.
"""

from __future__ import annotations

import contextlib
import math
import os
import uuid
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from ..shapes import AREA_EPS, place, polygonal, to_local
from ..types import AgentType
from ..world import Obstacle, World
from .common import (
    _DYNAMIC_TYPES,
    _ENVIRONMENT_TYPES,
    _KIND,
    _KIND_TO_TYPE,
    _STATIC_TYPES,
    _VEHICLES,
    DECIMALS,
    OPEN_END_STEP,
    ScenarioError,
    _fail,
    _one_line,
    _quiet,
    _same_count,
    commonroad_angle,
)


@lru_cache(maxsize=1)
def _schema() -> Any:
    import commonroad
    from lxml import etree

    xsd = Path(commonroad.__file__).parent / "common/xml_definition_files/XML_commonRoad_XSD.xsd"
    return etree.XMLSchema(etree.parse(str(xsd)))


def _obstacle_type(ob: Obstacle) -> str:
    if ob.static:
        if ob.role in _ENVIRONMENT_TYPES or ob.role in _STATIC_TYPES:
            return ob.role
        return "parkedVehicle" if ob.kind in _VEHICLES else "unknown"
    if ob.role in _DYNAMIC_TYPES and _KIND.get(ob.role, AgentType.STATIC) == ob.kind:
        return ob.role
    return _KIND_TO_TYPE[ob.kind]


def _polygons_of(geom: BaseGeometry) -> list[shapely.Polygon]:
    return [p for p in shapely.get_parts(polygonal(geom)) if p.area > AREA_EPS]


def _occupancy(geom: BaseGeometry) -> Any:
    """A commonroad occupancy (polygon or group of polygons) of a shapely geometry."""
    from commonroad.geometry.occupancy.occupancy_group import OccupancyGroup
    from commonroad.geometry.occupancy.polygon_occupancy import PolygonOccupancy

    polys = [PolygonOccupancy(polygon=shapely.Polygon(p.exterior)) for p in _polygons_of(geom)]
    if not polys:
        raise ValueError("empty geometry")
    return polys[0] if len(polys) == 1 else OccupancyGroup(occupancies=tuple(polys))


def _obstacle_shape(ob: Obstacle, local: BaseGeometry | None) -> Any:
    from commonroad.geometry.obstacle_shapes.polygon_obstacle_shape import PolygonObstacleShape
    from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape

    if local is None:
        return RectObstacleShape(width=float(ob.width), length=float(ob.length))
    polys = _polygons_of(local)
    poly = polys[0] if len(polys) == 1 else shapely.union_all(polys).convex_hull
    poly = shapely.Polygon(poly.exterior).simplify(0.0)
    return PolygonObstacleShape(vertices=tuple(map(tuple, np.asarray(poly.exterior.coords)[:-1])))


def _horizon(world: World) -> int:
    """Last time step the scenario cares about (for obstacles with a single state)."""
    h = 1
    for ob in world.obstacles:
        if ob.states.shape[0] > 1:
            h = max(h, ob.t0 + ob.states.shape[0] - 1)
    g = world.problem.goal.time
    if g is not None:
        h = max(h, int(round(g[1] / world.dt)))
    return h


def _rigid(ob: Obstacle, local: BaseGeometry) -> bool:
    """Whether every footprint is the first one moved along with the states."""
    for i, fp in enumerate(ob.footprints or ()):
        exp = place(local, *ob.states[i, :3])
        tol = 1e-4 * max(fp.area, 1.0)
        if fp.symmetric_difference(exp).area > tol:
            return False
    return True


def _check_world(world: World, target: Path) -> None:
    dt = world.dt
    if not (math.isfinite(dt) and dt > 0):
        raise _fail(target, f"cannot write: invalid time step size {dt!r}")
    seen: dict[int, str] = {}

    def claim(i: int, what: str) -> None:
        if i <= 0:
            raise _fail(target, f"cannot write: {what} has id {i}; CommonRoad ids are positive")
        if i in seen:
            raise _fail(
                target,
                f"cannot write: id {i} used by {seen[i]} and {what}; CommonRoad ids must be "
                "unique across lanelets, obstacles and planning problems",
            )
        seen[i] = what

    for lid in world.road.lanelets:
        claim(int(lid), f"lanelet {lid}")
    for ob in world.obstacles:
        claim(int(ob.id), f"obstacle {ob.id}")
        if ob.t0 != 0:
            raise _fail(
                target,
                f"cannot write: obstacle {ob.id} starts at time step {ob.t0}; CommonRoad "
                "2020a needs every initial state at time step 0",
            )
    claim(int(world.problem.id), f"planning problem {world.problem.id}")
    if abs(world.problem.time) > 1e-9:
        raise _fail(
            target,
            f"cannot write: planning problem starts at {world.problem.time} s; CommonRoad "
            "2020a needs the initial state at time 0",
        )
    ids = set(world.road.lanelets)
    for ll in world.road.lanelets.values():
        refs = list(ll.successors) + list(ll.predecessors)
        refs += [r for r in (ll.left_neighbor, ll.right_neighbor) if r is not None]
        for r in refs:
            if r not in ids:
                raise _fail(target, f"cannot write: lanelet {ll.id} refers to unknown lanelet {r}")
    for r in world.problem.goal.lanelets:
        if r not in ids:
            raise _fail(target, f"cannot write: goal refers to unknown lanelet {r}")


def write_world(
    world: World,
    path: str | Path,
    *,
    author: str = "occluscope",
    affiliation: str = "",
    source: str = "occluscope scenario generator",
    tags: Iterable[str] = ("simulated",),
) -> None:
    """Write a World as a schema-valid CommonRoad 2020a XML file (atomically)."""
    target = Path(path)
    _check_world(world, target)
    if not target.parent.is_dir():
        raise _fail(target, "cannot write: directory does not exist")
    try:
        with _quiet():
            scenario, problem_set, tag_set = _to_commonroad(world, target, tags)
    except ScenarioError:
        raise
    except Exception as e:
        raise _fail(target, f"cannot write: {_one_line(e)}") from None

    from commonroad.common.file_writer import CommonRoadFileWriter
    from commonroad.common.util import FileFormat
    from commonroad.common.writer.file_writer_interface import OverwriteExistingFile
    from lxml import etree

    tmp = target.with_name(f".{target.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        try:
            with _quiet():
                writer = CommonRoadFileWriter(
                    scenario,
                    problem_set,
                    author=author,
                    affiliation=affiliation,
                    source=source,
                    tags=tag_set,
                    decimal_precision=DECIMALS,
                    file_format=FileFormat.XML,
                )
                writer.write_to_file(
                    str(tmp),
                    overwrite_existing_file=OverwriteExistingFile.ALWAYS,
                    check_validity=True,
                )
        except Exception as e:
            raise _fail(target, f"cannot write: commonroad-io failed ({_one_line(e)})") from None
        doc = etree.parse(str(tmp), etree.XMLParser(remove_blank_text=True))
        _tidy(doc.getroot(), world)
        schema = _schema()
        if not schema.validate(doc):
            err = schema.error_log.last_error
            raise _fail(
                target,
                f"cannot write: result is not valid CommonRoad 2020a (line {err.line}: "
                f"{err.message})",
            )
        doc.write(str(tmp), pretty_print=True, xml_declaration=True, encoding="utf-8")
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _tidy(root: Any, world: World) -> None:
    """Set the benchmark id as given and put commonroad-io's set-ordered elements (lanelet
    types, sign references, tags) into a fixed order, so that files are reproducible and
    lanelet types keep the World's order."""
    root.set("benchmarkID", world.scenario_id)
    for el in root.iterfind("lanelet"):
        lid = int(el.get("id"))
        ll = world.road.lanelets.get(lid)
        types = el.findall("laneletType")
        if ll is not None and types:
            order = {t: i for i, t in enumerate(ll.types)}
            _reorder(el, types, key=lambda e: (order.get(e.text, len(order)), e.text))
        refs = el.findall("trafficSignRef")
        if refs:
            _reorder(el, refs, key=lambda e: int(e.get("ref")))
    tags = root.find("scenarioTags")
    if tags is not None and len(tags):
        _reorder(tags, list(tags), key=lambda e: e.tag)


def _reorder(parent: Any, children: list[Any], key: Any) -> None:
    """Sort a contiguous run of children of parent in place."""
    at = list(parent).index(children[0])
    for c in children:
        parent.remove(c)
    for i, c in enumerate(sorted(children, key=key)):
        parent.insert(at + i, c)


def _to_commonroad(world: World, target: Path, tags: Iterable[str]) -> tuple[Any, Any, set]:
    from commonroad.common.common_lanelet import LaneletType
    from commonroad.common.util import Interval
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem as CrProblem
    from commonroad.planning.planning_problem import PlanningProblemSet
    from commonroad.prediction.prediction import SetBasedPrediction, TrajectoryPrediction
    from commonroad.scenario.lanelet import Lanelet as CrLanelet
    from commonroad.scenario.lanelet import LaneletNetwork
    from commonroad.scenario.obstacle import (
        DynamicObstacle,
        EnvironmentObstacle,
        ObstacleType,
        StaticObstacle,
    )
    from commonroad.scenario.scenario import Scenario, ScenarioID, Tag
    from commonroad.scenario.state import CustomState, ExtendedPMState, InitialState
    from commonroad.scenario.traffic_sign import (
        TrafficSign,
        TrafficSignElement,
        TrafficSignIDGermany,
    )
    from commonroad.scenario.trajectory import Trajectory

    dt = float(world.dt)
    tag_set = set()
    for t in tags:
        try:
            tag_set.add(Tag(t))
        except ValueError:
            raise _fail(target, f"cannot write: unknown scenario tag {t!r}") from None
    scenario = Scenario(dt, ScenarioID.from_benchmark_id(world.scenario_id, "2020a"))

    cr_lanelets = []
    by_limit: dict[float, list[int]] = {}
    for ll in world.road.lanelets.values():
        left, right = _same_count(np.asarray(ll.left)[:, :2], np.asarray(ll.right)[:, :2])
        try:
            types = {LaneletType(t) for t in ll.types} or {LaneletType.UNKNOWN}
        except ValueError:
            raise _fail(
                target, f"cannot write: lanelet {ll.id} has an unknown type in {ll.types}"
            ) from None
        cr_lanelets.append(
            CrLanelet(
                left_vertices=left,
                center_vertices=0.5 * (left + right),
                right_vertices=right,
                lanelet_id=int(ll.id),
                predecessor=[int(i) for i in ll.predecessors],
                successor=[int(i) for i in ll.successors],
                adjacent_left=None if ll.left_neighbor is None else int(ll.left_neighbor),
                adjacent_left_same_direction=True if ll.left_neighbor is not None else None,
                adjacent_right=None if ll.right_neighbor is None else int(ll.right_neighbor),
                adjacent_right_same_direction=True if ll.right_neighbor is not None else None,
                lanelet_type=types,
            )
        )
        if ll.speed_limit is not None:
            by_limit.setdefault(float(ll.speed_limit), []).append(int(ll.id))
    scenario.add_objects(LaneletNetwork.create_from_lanelet_list(cr_lanelets, cleanup_ids=False))

    next_id = max([0, world.problem.id, *world.road.lanelets, *(o.id for o in world.obstacles)])
    for limit, ids in sorted(by_limit.items()):
        next_id += 1
        first = world.road.lanelets[ids[0]]
        sign = TrafficSign(
            traffic_sign_id=next_id,
            traffic_sign_elements=[
                TrafficSignElement(TrafficSignIDGermany.MAX_SPEED, [repr(limit)])
            ],
            first_occurrence=set(ids),
            position=np.asarray(first.right[0], dtype=np.float64),
            virtual=False,
        )
        scenario.add_objects(sign, set(ids))

    horizon = _horizon(world)
    for ob in world.obstacles:
        otype = _obstacle_type(ob)
        x, y, h, v, a = (float(q) for q in ob.states[0])
        if otype in _ENVIRONMENT_TYPES:
            fp = ob.footprints[0] if ob.footprints else ob.footprint_at(ob.t0)
            scenario.add_objects(
                EnvironmentObstacle(int(ob.id), ObstacleType(otype), _occupancy(fp))
            )
            continue
        local = None
        if ob.footprints is not None:
            local = to_local(ob.footprints[0], x, y, h)
        shape = _obstacle_shape(ob, local)
        init = InitialState(
            position=np.array([x, y]),
            orientation=commonroad_angle(h),
            velocity=v,
            acceleration=a,
            yaw_rate=0.0,
            slip_angle=0.0,
            time_step=int(ob.t0),
        )
        if ob.static:
            scenario.add_objects(StaticObstacle(int(ob.id), ObstacleType(otype), shape, init))
            continue
        st = ob.states
        if st.shape[0] == 1:  # holds still: repeat the state up to the scenario horizon
            st = np.repeat(st, max(horizon - ob.t0, 1) + 1, axis=0)
        if ob.footprints is not None and local is not None and not _rigid(ob, local):
            occ = {ob.t0 + i: _occupancy(fp) for i, fp in enumerate(ob.footprints) if i > 0}
            if not occ:
                occ = {ob.t0 + 1: _occupancy(ob.footprints[0])}
            prediction = SetBasedPrediction(ob.t0 + 1, occ)
        else:
            states = [
                ExtendedPMState(
                    time_step=int(ob.t0 + i),
                    position=np.array([float(r[0]), float(r[1])]),
                    velocity=float(r[3]),
                    orientation=commonroad_angle(float(r[2])),
                    acceleration=float(r[4]),
                )
                for i, r in enumerate(st)
                if i > 0
            ]
            prediction = TrajectoryPrediction(Trajectory(ob.t0 + 1, states), shape)
        scenario.add_objects(
            DynamicObstacle(int(ob.id), ObstacleType(otype), shape, init, prediction)
        )

    pr = world.problem
    goal = pr.goal
    gs: dict[str, Any] = {}
    if goal.time is None:
        gs["time_step"] = Interval(0, OPEN_END_STEP)
    else:
        lo, hi = int(round(goal.time[0] / dt)), int(round(goal.time[1] / dt))
        gs["time_step"] = Interval(max(lo, 0), max(hi, 1))
    lanelets_of_goal = None
    if goal.lanelets:
        lanelets_of_goal = {0: [int(i) for i in goal.lanelets]}
        gs["position"] = _occupancy(world.road.lanelets[goal.lanelets[0]].polygon)
    elif goal.area is not None and not goal.area.is_empty:
        gs["position"] = _occupancy(goal.area)
    if goal.velocity is not None:
        gs["velocity"] = Interval(float(goal.velocity[0]), float(goal.velocity[1]))
    region = GoalRegion([CustomState(**gs)], lanelets_of_goal)
    init = InitialState(
        position=np.array([float(pr.x), float(pr.y)]),
        orientation=commonroad_angle(float(pr.heading)),
        velocity=float(pr.v),
        acceleration=0.0,
        yaw_rate=0.0,
        slip_angle=0.0,
        time_step=0,
    )
    problem_set = PlanningProblemSet([CrProblem(int(pr.id), init, region)])
    return scenario, problem_set, tag_set
