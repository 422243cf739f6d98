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
import io
import logging
import math
import os
import uuid
import warnings
from collections.abc import Iterable, Iterator
from functools import lru_cache
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from .types import AgentType
from .world import Goal, Lanelet, Obstacle, PlanningProblem, RoadMap, World, rectangle

__all__ = [
    "OPEN_END_STEP",
    "ScenarioError",
    "ScenarioWarning",
    "lanelet_polygon",
    "load_world",
    "write_world",
]

SUPPORTED_VERSIONS = ("2018b", "2020a")
OPEN_END_STEP = 2**31 - 1  # goal time interval end that stands for "no time limit"
SLIVER_BUFFER = 0.01  # m: closing buffer of the drivable area
SLIVER_HOLE_AREA = 0.1  # m^2: holes smaller than this are closed too
AREA_EPS = 1e-6  # m^2: polygons below this area count as degenerate
EGO_OFF_ROAD_TOL = 0.1  # m: how far the ego's initial position may lie off the drivable area
DECIMALS = 10  # decimal places written to XML (commonroad-io truncates, not rounds)

_KIND = {
    "car": AgentType.CAR,
    "taxi": AgentType.CAR,
    "priorityVehicle": AgentType.CAR,
    "truck": AgentType.TRUCK,
    "bus": AgentType.BUS,
    "bicycle": AgentType.BICYCLE,
    "pedestrian": AgentType.PEDESTRIAN,
    "motorcycle": AgentType.MOTORCYCLE,
}
_KIND_TO_TYPE = {
    AgentType.CAR: "car",
    AgentType.TRUCK: "truck",
    AgentType.BUS: "bus",
    AgentType.BICYCLE: "bicycle",
    AgentType.PEDESTRIAN: "pedestrian",
    AgentType.MOTORCYCLE: "motorcycle",
    AgentType.STATIC: "unknown",
}
_OBSTACLE_TYPES = (
    "unknown car truck bus bicycle pedestrian priorityVehicle parkedVehicle constructionZone "
    "train roadBoundary motorcycle taxi building pillar median_strip"
).split()
_STATIC_TYPES = ("parkedVehicle", "constructionZone", "roadBoundary", "unknown")
_ENVIRONMENT_TYPES = ("building", "pillar", "median_strip")
_DYNAMIC_TYPES = (
    "car truck bus motorcycle bicycle pedestrian priorityVehicle train taxi unknown".split()
)
_VEHICLES = (AgentType.CAR, AgentType.TRUCK, AgentType.BUS, AgentType.MOTORCYCLE)
_NUMERIC_TAGS = frozenset(
    "x y z exact intervalStart intervalEnd length width radius orientation originXShift".split()
)
_LANELET_LINKS = ("predecessor", "successor", "adjacentLeft", "adjacentRight")
_OBSTACLE_TAGS = ("obstacle", "staticObstacle", "dynamicObstacle", "environmentObstacle")


class ScenarioError(ValueError):
    """A scenario file (or a World to be written) is unusable; the message names file and
    problem in one line."""


class ScenarioWarning(UserWarning):
    """A scenario was loaded, but something in it was repaired or dropped."""


# --------------------------------------------------------------------------- geometry


def lanelet_polygon(left: np.ndarray, right: np.ndarray) -> shapely.Polygon:
    """Polygon of a lanelet from its left and right boundary (K, 2) in driving direction."""
    lft = np.asarray(left, dtype=np.float64)[:, :2]
    rgt = np.asarray(right, dtype=np.float64)[::-1, :2]
    return shapely.Polygon(np.concatenate([lft, rgt]))


def _polygonal(geom: BaseGeometry) -> BaseGeometry:
    """The polygonal part of a geometry (drops points and lines of collections)."""
    if geom.geom_type in ("Polygon", "MultiPolygon"):
        return geom
    parts = [g for g in shapely.get_parts(geom) if g.geom_type in ("Polygon", "MultiPolygon")]
    return shapely.union_all(parts) if parts else shapely.Polygon()


def _repair(poly: BaseGeometry) -> tuple[BaseGeometry | None, str]:
    """A valid polygonal version of poly and what was done ("" if nothing; None if the
    polygon has no area)."""
    if poly.is_valid and poly.area > AREA_EPS:
        return poly, ""
    fixed = _polygonal(shapely.make_valid(poly))
    if fixed.is_empty or fixed.area <= AREA_EPS:
        return None, "zero area"
    return fixed, "self-intersecting polygon repaired"


def _close_slivers(area: BaseGeometry) -> BaseGeometry:
    """Close thin gaps and tiny holes of a union of lanelet polygons."""
    closed = area.buffer(SLIVER_BUFFER, join_style="mitre").buffer(
        -SLIVER_BUFFER, join_style="mitre"
    )
    polys = []
    for p in shapely.get_parts(_polygonal(closed)):
        holes = [r for r in p.interiors if shapely.Polygon(r).area >= SLIVER_HOLE_AREA]
        polys.append(shapely.Polygon(p.exterior, holes))
    if not polys:
        return area
    return polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)


def _place(local: BaseGeometry, x: float, y: float, heading: float) -> BaseGeometry:
    """A shape given in the obstacle frame, rotated by heading and moved to (x, y)."""
    c, s = math.cos(heading), math.sin(heading)
    rot = np.array([[c, s], [-s, c]])  # row vectors: p @ rot == R p
    off = np.array([x, y])
    return shapely.transform(local, lambda p: p @ rot + off)


def _to_local(geom: BaseGeometry, x: float, y: float, heading: float) -> BaseGeometry:
    """Inverse of `_place`."""
    c, s = math.cos(heading), math.sin(heading)
    rot = np.array([[c, -s], [s, c]])
    off = np.array([x, y])
    return shapely.transform(geom, lambda p: (p - off) @ rot)


def _obb(geom: BaseGeometry) -> tuple[float, float, float]:
    """Heading (of the long side, in (-pi/2, pi/2]), length and width of the minimum
    rotated bounding rectangle."""
    env = shapely.oriented_envelope(geom)
    if env.geom_type != "Polygon":
        b = geom.bounds
        return 0.0, float(b[2] - b[0]), float(b[3] - b[1])
    c = np.asarray(env.exterior.coords)
    e1, e2 = c[1] - c[0], c[2] - c[1]
    l1, l2 = float(np.hypot(*e1)), float(np.hypot(*e2))
    edge, length, width = (e1, l1, l2) if l1 >= l2 else (e2, l2, l1)
    h = math.atan2(edge[1], edge[0])
    if h <= -math.pi / 2:
        h += math.pi
    elif h > math.pi / 2:
        h -= math.pi
    return h, length, width


def _wrap(angle: float) -> float:
    """The angle itself if commonroad accepts it (|angle| <= 2 pi), else wrapped to
    [-pi, pi)."""
    if abs(angle) <= 2.0 * math.pi:
        return angle
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


# --------------------------------------------------------------------------- helpers


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence commonroad's logging, warnings and prints."""
    lg = logging.getLogger("commonroad")
    old = lg.level
    lg.setLevel(logging.CRITICAL + 1)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        lg.setLevel(old)


def _one_line(exc: BaseException, limit: int = 200) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    msg = f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__
    return msg if len(msg) <= limit else msg[: limit - 3] + "..."


def _label(el: ET.Element) -> str:
    return f"{el.tag} {el.get('id', '?')}"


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
        return _polygonal(shapely.union_all([_occ_geom(o) for o in occ.occupancies]))
    return _polygonal(occ.shapely_object)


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


# --------------------------------------------------------------------------- XML checks


class _Prepared:
    """What the XML pre-pass learned about the file."""

    def __init__(self) -> None:
        self.version = ""
        self.dt = 0.0
        self.benchmark_id = ""
        self.modified = False
        self.notes: list[str] = []  # warnings to emit after loading
        self.skipped_lanelets: set[int] = set()
        self.initial_tags: dict[int, set[str]] = {}  # obstacle id -> initialState fields
        self.custom_shapes: dict[int, BaseGeometry] = {}  # obstacle id -> local shape
        self.lanelet_types: dict[int, tuple[str, ...]] = {}  # in file order, no "unknown"


def _fail(path: Path, msg: str) -> ScenarioError:
    return ScenarioError(f"{path}: {msg}")


def _read_root(path: Path) -> tuple[bytes, ET.Element]:
    if not path.exists():
        raise _fail(path, "file not found (missing scenario file)")
    if path.is_dir():
        raise _fail(path, "is a directory, not a scenario file")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise _fail(path, f"cannot read the file ({_one_line(e)})") from None
    if not data.strip():
        raise _fail(path, "file is empty")
    head = data.lstrip()[:1]
    if head != b"<" and not data.startswith(b"\xef\xbb\xbf"):
        raise _fail(path, "not an XML file (CommonRoad XML expected)")
    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise _fail(path, f"truncated or malformed XML ({e})") from None
    return data, root


def _float_text(path: Path, el: ET.Element, owner: ET.Element) -> float:
    try:
        value = float((el.text or "").strip())
    except ValueError:
        raise _fail(
            path, f"malformed number {el.text!r} in <{el.tag}> of {_label(owner)}"
        ) from None
    if not math.isfinite(value):
        raise _fail(path, f"NaN or infinite coordinate/value in <{el.tag}> of {_label(owner)}")
    return value


def _points(bound: ET.Element | None) -> int:
    return 0 if bound is None else len(bound.findall("point"))


def _child_float(path: Path, el: ET.Element, tag: str, owner: ET.Element) -> float:
    child = el.find(tag)
    return 0.0 if child is None else _float_text(path, child, owner)


def _shape_geometry(path: Path, shape: ET.Element, owner: ET.Element) -> BaseGeometry:
    """Local (relative) geometry of an XML <shape> element, checking sizes."""
    parts: list[BaseGeometry] = []
    for el in shape:
        center = el.find("center")
        cx, cy = (
            (0.0, 0.0)
            if center is None
            else (_child_float(path, center, "x", owner), _child_float(path, center, "y", owner))
        )
        if el.tag == "rectangle":
            length = _child_float(path, el, "length", owner)
            width = _child_float(path, el, "width", owner)
            if length <= 0 or width <= 0:
                raise _fail(
                    path, f"{_label(owner)} has zero or negative size ({length} x {width} m)"
                )
            o = el.find("orientation")
            h = _float_text(path, o, owner) if o is not None and len(o) == 0 else 0.0
            parts.append(rectangle(cx, cy, h, length, width))
        elif el.tag == "circle":
            r = _child_float(path, el, "radius", owner)
            if r <= 0:
                raise _fail(path, f"{_label(owner)} has zero or negative size (radius {r} m)")
            parts.append(shapely.Point(cx, cy).buffer(r))
        elif el.tag == "polygon":
            pts = [
                (_child_float(path, p, "x", owner), _child_float(path, p, "y", owner))
                for p in el.findall("point")
            ]
            poly, _ = _repair(shapely.Polygon(pts) if len(pts) >= 3 else shapely.Polygon())
            if poly is None:
                raise _fail(path, f"{_label(owner)} has zero size (degenerate polygon)")
            parts.append(poly)
        elif el.tag in ("shapeGroup", "absoluteShapeGroup"):
            for sub in el.findall("shape"):
                parts.append(_shape_geometry(path, sub, owner))
    return _polygonal(shapely.union_all(parts)) if parts else shapely.Polygon()


def _prepare(path: Path, root: ET.Element) -> _Prepared:
    """Check the XML for everything that commonroad-io would crash on or accept silently,
    and patch what can be patched (skipped lanelets, shape groups, stray signs)."""
    prep = _Prepared()
    if root.tag != "commonRoad":
        raise _fail(path, f"not a CommonRoad scenario (root element <{root.tag}>)")
    version = root.get("commonRoadVersion")
    if version not in SUPPORTED_VERSIONS:
        raise _fail(
            path,
            f"unsupported CommonRoad format version {version!r} "
            f"(supported: {', '.join(SUPPORTED_VERSIONS)})",
        )
    prep.version = version
    try:
        dt = float(root.get("timeStepSize", ""))
    except ValueError:
        dt = math.nan
    if not math.isfinite(dt) or dt <= 0:
        raise _fail(path, f"invalid or missing timeStepSize {root.get('timeStepSize')!r}")
    prep.dt = dt
    bid = root.get("benchmarkID")
    if not bid:
        bid = path.stem
        root.set("benchmarkID", bid)
        prep.modified = True
    prep.benchmark_id = bid
    if version == "2018b" and root.get("tags") is None:
        root.set("tags", "")
        prep.modified = True
    if root.find("planningProblem") is None:
        raise _fail(path, "no planning problem in the scenario")

    for child in root:
        for el in child.iter():
            if el.tag in _NUMERIC_TAGS and len(el) == 0:
                _float_text(path, el, child)

    try:
        _prepare_lanelets(path, root, prep)
        _prepare_obstacles(path, root, prep)
        _prepare_signs(root, prep)
        for pp in root.findall("planningProblem"):
            if pp.find("initialState") is None:
                raise _fail(path, f"{_label(pp)} has no initial state")
    except ScenarioError:
        raise
    except (AttributeError, TypeError, ValueError) as e:
        raise _fail(path, f"malformed scenario structure ({_one_line(e)})") from None
    return prep


def _prepare_lanelets(path: Path, root: ET.Element, prep: _Prepared) -> None:
    lanelets = root.findall("lanelet")
    if not lanelets:
        raise _fail(path, "no lanelets: nothing drivable in the scenario")
    keep: set[int] = set()
    for el in lanelets:
        lid = int(el.get("id", ""))
        n_left, n_right = _points(el.find("leftBound")), _points(el.find("rightBound"))
        if n_left < 2 or n_right < 2:
            prep.notes.append(
                f"lanelet {lid} skipped: degenerate lanelet, boundary with fewer than 2 points "
                f"({n_left}/{n_right})"
            )
            prep.skipped_lanelets.add(lid)
            root.remove(el)
            prep.modified = True
            continue
        if n_left != n_right:
            _resample_bounds(path, el)
            prep.notes.append(
                f"lanelet {lid}: boundaries with {n_left}/{n_right} points resampled to a "
                "common point count"
            )
            prep.modified = True
        keep.add(lid)
        types = [(t.text or "").strip() for t in el.findall("laneletType")]
        prep.lanelet_types[lid] = tuple(dict.fromkeys(t for t in types if t and t != "unknown"))
    if not keep:
        raise _fail(path, "no usable lanelet: nothing drivable remains (all degenerate)")
    for el in root.findall("lanelet"):
        for link in [c for c in el if c.tag in _LANELET_LINKS]:
            if int(link.get("ref", "0")) not in keep:
                el.remove(link)
                prep.modified = True
    for pp in root.findall("planningProblem"):
        for gs in pp.findall("goalState"):
            pos = gs.find("position")
            if pos is None:
                continue
            for ref in pos.findall("lanelet"):
                rid = int(ref.get("ref", "0"))
                if rid in prep.skipped_lanelets:
                    pos.remove(ref)
                    prep.modified = True
                elif rid not in keep:
                    raise _fail(path, f"{_label(pp)}: goal refers to unknown lanelet {rid}")
            if len(pos) == 0:
                gs.remove(pos)
                prep.modified = True


def _resample_bounds(path: Path, el: ET.Element) -> None:
    """Give both boundaries of a lanelet element the same number of points."""
    bounds = [el.find("leftBound"), el.find("rightBound")]
    lines = [
        np.array(
            [
                [_float_text(path, p.find("x"), el), _float_text(path, p.find("y"), el)]
                for p in b.findall("point")
            ]
        )
        for b in bounds
    ]
    for b, line in zip(bounds, _same_count(*lines), strict=True):
        for p in b.findall("point"):
            b.remove(p)
        for i, (x, y) in enumerate(line):
            p = ET.Element("point")
            ET.SubElement(p, "x").text = repr(float(x))
            ET.SubElement(p, "y").text = repr(float(y))
            b.insert(i, p)


def _prepare_obstacles(path: Path, root: ET.Element, prep: _Prepared) -> None:
    for tag in _OBSTACLE_TAGS:
        for el in root.findall(tag):
            oid = int(el.get("id", ""))
            type_el = el.find("type")
            otype = (type_el.text or "").strip() if type_el is not None else ""
            if otype not in _OBSTACLE_TYPES:
                raise _fail(path, f"unknown obstacle type {otype!r} ({_label(el)})")
            if tag == "obstacle":
                role = el.find("role")
                if role is None or (role.text or "").strip() not in ("static", "dynamic"):
                    raise _fail(path, f"unknown obstacle role in {_label(el)}")
            shape = el.find("shape")
            if shape is None or len(shape) == 0:
                raise _fail(path, f"{_label(el)} has no shape")
            geom = _shape_geometry(path, shape, el)
            if tag != "environmentObstacle" and (len(shape) > 1 or shape[0].tag == "shapeGroup"):
                # commonroad-io 2026.1 rejects shape groups: give it the convex hull and
                # keep the real shape for the footprints
                prep.custom_shapes[oid] = geom
                hull = geom.convex_hull
                for c in list(shape):
                    shape.remove(c)
                poly_el = ET.SubElement(shape, "polygon")
                for x, y in np.asarray(hull.exterior.coords)[:-1]:
                    pt = ET.SubElement(poly_el, "point")
                    ET.SubElement(pt, "x").text = repr(float(x))
                    ET.SubElement(pt, "y").text = repr(float(y))
                prep.modified = True
            if tag != "environmentObstacle":
                init = el.find("initialState")
                if init is None:
                    raise _fail(path, f"{_label(el)} has no initial state")
                prep.initial_tags[oid] = {c.tag for c in init}


def _prepare_signs(root: ET.Element, prep: _Prepared) -> None:
    """Drop traffic signs and lights that no lanelet references (commonroad-io asserts on
    unreferenced signs and cannot place unreferenced lights without a position)."""
    sign_refs: set[str] = set()
    light_refs: set[str] = set()
    for el in root.findall("lanelet"):
        sign_refs.update(r.get("ref", "") for r in el.findall("trafficSignRef"))
        light_refs.update(r.get("ref", "") for r in el.findall("trafficLightRef"))
    for el in root.findall("trafficSign"):
        if el.get("id") not in sign_refs:
            root.remove(el)
            prep.modified = True
        elif el.get("virtual") is not None:  # commonroad-io 2026.1 crashes on the attribute
            del el.attrib["virtual"]
            prep.modified = True
    for el in root.findall("trafficLight"):
        if el.get("id") not in light_refs and el.find("position") is None:
            root.remove(el)
            prep.modified = True


# --------------------------------------------------------------------------- load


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
        poly, what = _repair(lanelet_polygon(left, right))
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
    drivable = _close_slivers(shapely.union_all(np.array(list(polys.values()), dtype=object)))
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
    _, length, width = _obb(geom)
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
    steps = sorted(rows)
    t0 = steps[0]
    if steps[-1] - t0 + 1 != len(steps):
        gap = next(s for i, s in enumerate(steps) if s != t0 + i)
        raise _fail(path, f"obstacle {oid}: trajectory time steps have a gap (before step {gap})")
    return t0, np.array([rows[s] for s in steps], dtype=np.float64)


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
                    fps.append(_place(local, st[i, 0], st[i, 1], st[i, 2]))
                else:
                    fps.append(rectangle(st[i, 0], st[i, 1], st[i, 2], length, width))
            footprints = tuple(fps)
        out.append(_obstacle(path, oid, kind, role, static, length, width, t0, st, footprints))

    for ob in scenario.environment_obstacle:
        oid = int(ob.obstacle_id)
        role = ob.obstacle_type.value
        geom = _occ_geom(ob.occupancy)
        heading, length, width = _obb(geom)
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
    area = _polygonal(shapely.union_all(areas)) if areas else None
    return Goal(area=area, lanelets=tuple(lanelets), time=time, velocity=velocity)


# --------------------------------------------------------------------------- write


@lru_cache(maxsize=1)
def _schema() -> Any:
    import commonroad
    from lxml import etree

    xsd = Path(commonroad.__file__).parent / "common/xml_definition_files/XML_commonRoad_XSD.xsd"
    return etree.XMLSchema(etree.parse(str(xsd)))


def _same_count(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Resample two polylines onto the union of their normalised arc-length parameters
    (keeps every original vertex)."""
    if left.shape[0] == right.shape[0]:
        return left, right

    def params(p: np.ndarray) -> np.ndarray:
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
        return s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, p.shape[0])

    pl, pr = params(left), params(right)
    u = np.unique(np.concatenate([pl, pr]))

    def at(p: np.ndarray, s: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(u, s, p[:, 0]), np.interp(u, s, p[:, 1])])

    return at(left, pl), at(right, pr)


def _obstacle_type(ob: Obstacle) -> str:
    if ob.static:
        if ob.role in _ENVIRONMENT_TYPES or ob.role in _STATIC_TYPES:
            return ob.role
        return "parkedVehicle" if ob.kind in _VEHICLES else "unknown"
    if ob.role in _DYNAMIC_TYPES and _KIND.get(ob.role, AgentType.STATIC) == ob.kind:
        return ob.role
    return _KIND_TO_TYPE[ob.kind]


def _polygons_of(geom: BaseGeometry) -> list[shapely.Polygon]:
    return [p for p in shapely.get_parts(_polygonal(geom)) if p.area > AREA_EPS]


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
        exp = _place(local, *ob.states[i, :3])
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
            local = _to_local(ob.footprints[0], x, y, h)
        shape = _obstacle_shape(ob, local)
        init = InitialState(
            position=np.array([x, y]),
            orientation=_wrap(h),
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
                    orientation=_wrap(float(r[2])),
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
        orientation=_wrap(float(pr.heading)),
        velocity=float(pr.v),
        acceleration=0.0,
        yaw_rate=0.0,
        slip_angle=0.0,
        time_step=0,
    )
    problem_set = PlanningProblemSet([CrProblem(int(pr.id), init, region)])
    return scenario, problem_set, tag_set
