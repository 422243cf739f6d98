"""The scenario edge: CommonRoad XML in and out, the project's only importer of commonroad.

`load_world` reads a CommonRoad scenario (formats 2018b and 2020a) into a `World`;
`write_world` writes a `World` back as a schema-valid CommonRoad 2020a XML file. Every bad
input raises `ScenarioError` with one line naming the file and the problem.

Conventions beyond CommonRoad's own (so that a write/load round trip is exact):

- lanelet type "unknown" is dropped on load (no types = unknown); the centre line is the
  midpoint of the boundaries (CommonRoad stores no centre line).
- a goal without a time interval is written with the interval [0, OPEN_END_STEP], which
  loads back as `time=None`.
- obstacle `role` is the CommonRoad type name ("car", "parkedVehicle", "building", ...).
- environment obstacles (building, pillar, median_strip) load with their footprint
  centroid as position and the long side of their oriented bounding box as heading;
  `World.source` is the path the world was loaded from.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from ..shapes import (
    close_slivers,
    lanelet_polygon,
    oriented_box,
    place,
    polygonal,
    rectangle,
    repair_polygon,
)
from ..types import AgentType
from ..world import Goal, Lanelet, Obstacle, PlanningProblem, RoadMap, World
from .checks import _prepare, _Prepared, _read_root
from .common import (
    _KIND,
    EGO_OFF_ROAD_TOL,
    OPEN_END_STEP,
    ScenarioError,
    ScenarioWarning,
    _fail,
    _one_line,
    _quiet,
)


def _num(value: Any) -> float:
    """A float from an exact value or the middle of an interval; NaN if missing."""
    if value is None:
        return math.nan
    if hasattr(value, "start") and hasattr(value, "end"):
        return 0.5 * (float(value.start) + float(value.end))
    return float(value)


def _interval(value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    if hasattr(value, "start") and hasattr(value, "end"):
        return float(value.start), float(value.end)
    return float(value), float(value)


def _occ_geom(occ: Any) -> BaseGeometry:
    """Shapely geometry of a commonroad occupancy (circles done right: commonroad-io
    2026.1 buffers circles by half their radius)."""
    from commonroad.geometry.occupancy.circle_occupancy import CircleOccupancy
    from commonroad.geometry.occupancy.occupancy_group import OccupancyGroup

    if isinstance(occ, CircleOccupancy):
        return occ.circle_center.buffer(float(occ.radius))
    if isinstance(occ, OccupancyGroup):
        return polygonal(shapely.union_all([_occ_geom(o) for o in occ.occupancies]))
    return polygonal(occ.shapely_object)


def _position(value: Any) -> tuple[float, float]:
    if value is None:
        return math.nan, math.nan
    if isinstance(value, np.ndarray | list | tuple):
        return float(value[0]), float(value[1])
    c = _occ_geom(value).centroid
    return float(c.x), float(c.y)


def _fill_motion(st: np.ndarray, dt: float) -> np.ndarray:
    """Fill NaN heading, v, a of (K, 5) states from the positions (or with 0)."""
    st = st.copy()
    k = st.shape[0]
    xy = st[:, :2]
    if np.isnan(st[:, 2]).any():
        hd = np.full(k, np.nan)
        if k >= 2:
            d = np.diff(xy, axis=0)
            seg = np.where(np.hypot(d[:, 0], d[:, 1]) > 1e-6, np.arctan2(d[:, 1], d[:, 0]), np.nan)
            hd[:-1] = seg
            hd[-1] = seg[-1]
        known = ~np.isnan(st[:, 2])
        hd[known] = st[known, 2]
        hd = _ffill_bfill(hd)
        st[:, 2] = np.where(np.isnan(st[:, 2]), hd, st[:, 2])
    if np.isnan(st[:, 3]).any():
        if k >= 2:
            vel = np.gradient(xy, dt, axis=0)
            speed = np.hypot(vel[:, 0], vel[:, 1])
        else:
            speed = np.zeros(k)
        st[:, 3] = np.where(np.isnan(st[:, 3]), speed, st[:, 3])
    if np.isnan(st[:, 4]).any():
        acc = np.gradient(st[:, 3], dt) if k >= 2 else np.zeros(k)
        st[:, 4] = np.where(np.isnan(st[:, 4]), acc, st[:, 4])
    return st


def _ffill_bfill(a: np.ndarray) -> np.ndarray:
    """Forward- then backward-fill NaNs; all-NaN gives zeros."""
    ok = ~np.isnan(a)
    if not ok.any():
        return np.zeros_like(a)
    idx = np.where(ok, np.arange(a.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = a[idx]
    first = int(np.argmax(ok))
    out[:first] = a[first]
    return out


def load_world(path: str | Path, problem_id: int | None = None) -> World:
    """Load a CommonRoad XML scenario (2018b or 2020a) with its planning problem
    (`problem_id`, default: the lowest id) into a World."""
    path = Path(path)
    data, root = _read_root(path)
    prep = _prepare(path, root)
    if prep.modified:
        data = ET.tostring(root, encoding="utf-8")

    from commonroad.common.file_reader import CommonRoadFileReader

    try:
        with _quiet():
            scenario, problems = CommonRoadFileReader(filename_2020a=data).open()
    except ScenarioError:
        raise
    except Exception as e:  # commonroad-io raises anything from asserts to KeyErrors
        raise _fail(path, f"commonroad-io could not read the scenario ({_one_line(e)})") from None

    for note in prep.notes:
        warnings.warn(f"{path}: {note}", ScenarioWarning, stacklevel=2)
    try:
        road = _road_map(path, scenario, prep)
        obstacles = _obstacles(path, scenario, prep)
        problem = _planning_problem(path, problems, road, prep, problem_id)
        return World(
            scenario_id=prep.benchmark_id,
            source=str(path),
            dt=prep.dt,
            road=road,
            obstacles=obstacles,
            problem=problem,
        )
    except ScenarioError:
        raise
    except Exception as e:
        raise _fail(path, f"invalid scenario content ({_one_line(e)})") from None


def _speed_limits(network: Any) -> dict[int, float]:
    """Lanelet id -> the lowest max-speed sign value referenced by the lanelet (m/s)."""
    sign_speed: dict[int, float] = {}
    for sign in network.traffic_signs:
        values = []
        for elem in sign.traffic_sign_elements:
            if getattr(elem.traffic_sign_element_id, "name", "") != "MAX_SPEED":
                continue
            try:
                v = float(elem.additional_values[0])
            except (IndexError, TypeError, ValueError):
                continue
            if math.isfinite(v) and v > 0:
                values.append(v)
        if values:
            sign_speed[sign.traffic_sign_id] = min(values)
    out: dict[int, float] = {}
    for ll in network.lanelets:
        vals = [sign_speed[s] for s in ll.traffic_signs if s in sign_speed]
        if vals:
            out[ll.lanelet_id] = min(vals)
    return out


def _road_map(path: Path, scenario: Any, prep: _Prepared) -> RoadMap:
    network = scenario.lanelet_network
    limits = _speed_limits(network)
    cr = sorted(network.lanelets, key=lambda la: la.lanelet_id)
    polys: dict[int, BaseGeometry] = {}
    for la in cr:
        left = np.asarray(la.left_vertices, dtype=np.float64)[:, :2]
        right = np.asarray(la.right_vertices, dtype=np.float64)[:, :2]
        poly, what = repair_polygon(lanelet_polygon(left, right))
        if poly is None:
            warnings.warn(
                f"{path}: lanelet {la.lanelet_id} skipped: degenerate lanelet ({what})",
                ScenarioWarning,
                stacklevel=3,
            )
            continue
        if what:
            warnings.warn(f"{path}: lanelet {la.lanelet_id}: {what}", ScenarioWarning, stacklevel=3)
        polys[la.lanelet_id] = poly
    if not polys:
        raise _fail(path, "no usable lanelet: nothing drivable remains (all degenerate)")

    def ok(i: int | None) -> bool:
        return i is not None and i in polys

    lanelets: dict[int, Lanelet] = {}
    for la in cr:
        if la.lanelet_id not in polys:
            continue
        left = np.asarray(la.left_vertices, dtype=np.float64)[:, :2]
        right = np.asarray(la.right_vertices, dtype=np.float64)[:, :2]
        types = prep.lanelet_types.get(la.lanelet_id) or tuple(
            sorted(t.value for t in la.lanelet_type if t.value != "unknown")
        )
        lanelets[la.lanelet_id] = Lanelet(
            id=int(la.lanelet_id),
            left=left,
            right=right,
            center=0.5 * (left + right),
            polygon=polys[la.lanelet_id],
            successors=tuple(int(i) for i in la.successor if ok(i)),
            predecessors=tuple(int(i) for i in la.predecessor if ok(i)),
            left_neighbor=int(la.adj_left)
            if la.adj_left_same_direction and ok(la.adj_left)
            else None,
            right_neighbor=int(la.adj_right)
            if la.adj_right_same_direction and ok(la.adj_right)
            else None,
            types=types,
            speed_limit=limits.get(la.lanelet_id),
        )
    drivable = close_slivers(shapely.union_all(np.array(list(polys.values()), dtype=object)))
    return RoadMap(lanelets=lanelets, drivable=drivable)


def _local_shape(
    shape: Any, custom: BaseGeometry | None
) -> tuple[BaseGeometry | None, float, float, float]:
    """(local geometry or None for a plain rectangle, length, width, origin x shift)."""
    from commonroad.geometry.obstacle_shapes.circle_obstacle_shape import CircleObstacleShape
    from commonroad.geometry.obstacle_shapes.polygon_obstacle_shape import PolygonObstacleShape
    from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape
    from commonroad.scenario.state import InitialState

    if custom is not None:
        geom = custom
    elif isinstance(shape, RectObstacleShape):
        return None, float(shape.length), float(shape.width), float(shape.origin_x_shift)
    elif isinstance(shape, CircleObstacleShape):
        r = float(shape.radius)
        return shapely.Point(0.0, 0.0).buffer(r), 2.0 * r, 2.0 * r, 0.0
    elif isinstance(shape, PolygonObstacleShape):
        geom = shapely.Polygon(shape.vertices)
    else:  # truck shapes and whatever comes next
        state = InitialState(position=np.zeros(2), orientation=0.0, time_step=0)
        geom = _occ_geom(shape.compute_occupancy_for_state(state))
    _, length, width = oriented_box(geom)
    return geom, length, width, 0.0


def _state_row(state: Any) -> list[float]:
    x, y = _position(getattr(state, "position", None))
    heading = _num(getattr(state, "orientation", None))
    v = _num(getattr(state, "velocity", None))
    vy = getattr(state, "velocity_y", None)
    if vy is not None and "velocity_y" in state.attributes and not math.isnan(v):
        vy = _num(vy)  # point-mass state: velocity is the x component
        if math.isnan(heading):
            heading = math.atan2(vy, v)
        v = math.hypot(v, vy)
    a = _num(getattr(state, "acceleration", None))
    return [x, y, heading, v, a]


def _initial_row(state: Any, tags: set[str]) -> list[float]:
    """State row of an initial state; fields the file did not give (commonroad fills them
    with 0) become NaN so that they are derived."""
    row = _state_row(state)
    for i, tag in ((2, "orientation"), (3, "velocity"), (4, "acceleration")):
        if tag not in tags:
            row[i] = math.nan
    return row


def _steps(path: Path, oid: int, rows: dict[int, list[float]]) -> tuple[int, np.ndarray]:
    """(first step, (K, 5) states of every step from there to the last). Missing steps
    inside the trajectory (recorded data has dropouts) are interpolated linearly, the
    heading along the shorter turn, with a warning naming the obstacle and the gaps."""
    steps = np.array(sorted(rows))
    t0 = int(steps[0])
    known = np.array([rows[s] for s in steps], dtype=np.float64)
    if steps[-1] - t0 + 1 == len(steps):
        return t0, known
    full = np.arange(t0, int(steps[-1]) + 1)
    st = np.empty((full.size, known.shape[1]))
    for j in range(known.shape[1]):
        col = known[:, j]
        if j == 2:  # heading: interpolate the unwrapped angle (NaN stay NaN: filled later)
            ok = np.isfinite(col)
            col = col.copy()
            col[ok] = np.unwrap(col[ok])
        st[:, j] = np.interp(full, steps, col)
    missing = np.setdiff1d(full, steps)
    starts = missing[np.r_[True, np.diff(missing) > 1]]
    ends = missing[np.r_[np.diff(missing) > 1, True]]
    gaps = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in zip(starts, ends, strict=True))
    warnings.warn(
        f"{path}: obstacle {oid}: {missing.size} missing trajectory time steps ({gaps}) "
        "interpolated",
        ScenarioWarning,
        stacklevel=4,
    )
    return t0, st


def _obstacles(path: Path, scenario: Any, prep: _Prepared) -> tuple[Obstacle, ...]:
    from commonroad.prediction.prediction import SetBasedPrediction, TrajectoryPrediction

    out: list[Obstacle] = []
    dt = prep.dt
    for ob in list(scenario.static_obstacles) + list(scenario.dynamic_obstacles):
        oid = int(ob.obstacle_id)
        role = ob.obstacle_type.value
        kind = _KIND.get(role, AgentType.STATIC)
        static = ob.obstacle_role.value == "static"
        local, length, width, shift = _local_shape(ob.obstacle_shape, prep.custom_shapes.get(oid))
        init = ob.initial_state
        t_init = int(_num(init.time_step))
        rows = {t_init: _initial_row(init, prep.initial_tags.get(oid, set()))}
        set_based: dict[int, BaseGeometry] = {}
        pred = None if static else ob.prediction
        if isinstance(pred, TrajectoryPrediction):
            for s in pred.trajectory.state_list:
                rows.setdefault(int(_num(s.time_step)), _state_row(s))
        elif isinstance(pred, SetBasedPrediction):
            for t, occ in pred.occupancies.items():
                geom = _occ_geom(occ)
                if hasattr(t, "start"):
                    ts = range(int(t.start), int(t.end) + 1)
                else:
                    ts = range(int(t), int(t) + 1)
                for step in ts:
                    prev = set_based.get(step)
                    set_based[step] = geom if prev is None else prev.union(geom)
            for step, geom in set_based.items():
                if step not in rows:
                    c = geom.centroid
                    rows[step] = [c.x, c.y, math.nan, math.nan, math.nan]
        t0, st = _steps(path, oid, rows)
        st = _fill_motion(st, dt)
        if shift:  # the state refers to the shifted origin: move it to the rectangle centre
            st[:, 0] -= shift * np.cos(st[:, 2])
            st[:, 1] -= shift * np.sin(st[:, 2])
        footprints = None
        if local is not None or set_based:
            fps = []
            for i in range(st.shape[0]):
                step = t0 + i
                if step in set_based:
                    fps.append(set_based[step])
                elif local is not None:
                    fps.append(place(local, st[i, 0], st[i, 1], st[i, 2]))
                else:
                    fps.append(rectangle(st[i, 0], st[i, 1], st[i, 2], length, width))
            footprints = tuple(fps)
        out.append(_obstacle(path, oid, kind, role, static, length, width, t0, st, footprints))

    for ob in scenario.environment_obstacle:
        oid = int(ob.obstacle_id)
        role = ob.obstacle_type.value
        geom = _occ_geom(ob.occupancy)
        heading, length, width = oriented_box(geom)
        c = geom.centroid
        st = np.array([[c.x, c.y, heading, 0.0, 0.0]])
        kind = _KIND.get(role, AgentType.STATIC)
        out.append(_obstacle(path, oid, kind, role, True, length, width, 0, st, (geom,)))
    out.sort(key=lambda o: o.id)
    return tuple(out)


def _obstacle(
    path: Path,
    oid: int,
    kind: AgentType,
    role: str,
    static: bool,
    length: float,
    width: float,
    t0: int,
    st: np.ndarray,
    footprints: tuple | None,
) -> Obstacle:
    if not (length > 0 and width > 0):
        raise _fail(path, f"obstacle {oid} has zero or negative size ({length} x {width} m)")
    try:
        return Obstacle(
            id=oid,
            kind=kind,
            role=role,
            static=static,
            length=float(length),
            width=float(width),
            t0=int(t0),
            states=st,
            footprints=footprints,
        )
    except ValueError as e:
        raise _fail(path, str(e)) from None


def _planning_problem(
    path: Path, problems: Any, road: RoadMap, prep: _Prepared, problem_id: int | None
) -> PlanningProblem:
    table = problems.planning_problem_dict
    ids = sorted(table)
    if not ids:
        raise _fail(path, "no planning problem in the scenario")
    if problem_id is None:
        problem_id = ids[0]
    if problem_id not in table:
        raise _fail(
            path,
            f"no planning problem with id {problem_id} (available ids: "
            f"{', '.join(str(i) for i in ids)})",
        )
    pp = table[problem_id]
    dt = prep.dt
    init = pp.initial_state
    x, y, heading, v, _ = _state_row(init)
    heading = 0.0 if math.isnan(heading) else heading
    v = 0.0 if math.isnan(v) else v
    if not (math.isfinite(x) and math.isfinite(y)):
        raise _fail(path, f"planning problem {problem_id}: initial position missing")
    dist = road.drivable.distance(shapely.Point(x, y))
    if dist > EGO_OFF_ROAD_TOL:
        raise _fail(
            path,
            f"planning problem {problem_id}: ego initial position ({x:.2f}, {y:.2f}) is off "
            f"the drivable area ({dist:.2f} m away)",
        )
    goal = _goal(pp.goal, road, dt)
    return PlanningProblem(
        id=int(problem_id),
        x=x,
        y=y,
        heading=heading,
        v=v,
        time=int(_num(init.time_step)) * dt,
        goal=goal,
    )


def _goal(region: Any, road: RoadMap, dt: float) -> Goal:
    areas: list[BaseGeometry] = []
    lanelets: list[int] = []
    times: list[tuple[float, float]] = []
    vels: list[tuple[float, float]] = []
    by_lanelets = region.lanelets_of_goal_position or {}
    for i, gs in enumerate(region.state_list):
        ids = [int(j) for j in by_lanelets.get(i, [])]
        if ids:
            for j in ids:
                if j in road.lanelets and j not in lanelets:  # skipped ones are gone
                    lanelets.append(j)
                    areas.append(road.lanelets[j].polygon)
        else:
            pos = getattr(gs, "position", None)
            if pos is not None and not isinstance(pos, np.ndarray | list | tuple):
                areas.append(_occ_geom(pos))
        t = _interval(getattr(gs, "time_step", None))
        if t is not None:
            times.append(t)
        vel = _interval(getattr(gs, "velocity", None))
        if vel is not None:
            vels.append(vel)
    time = None
    if times:
        lo, hi = min(t[0] for t in times), max(t[1] for t in times)
        if not (lo == 0 and hi >= OPEN_END_STEP):
            time = (lo * dt, hi * dt)
    velocity = (min(v[0] for v in vels), max(v[1] for v in vels)) if vels else None
    area = polygonal(shapely.union_all(areas)) if areas else None
    return Goal(area=area, lanelets=tuple(lanelets), time=time, velocity=velocity)
