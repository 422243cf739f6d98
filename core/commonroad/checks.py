"""Pre-checks of CommonRoad XML before commonroad-io sees it.

commonroad-io crashes on some malformed files and silently accepts others; this pass
reads the XML once, rejects what is unusable with one line naming the file and the
problem, and patches what can be patched (lanelets with broken boundaries skipped, shape
groups, stray traffic signs), noting what it did for warnings after loading.
"""

from __future__ import annotations

import math
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from ..shapes import polygonal, rectangle, repair_polygon
from .common import (
    _LANELET_LINKS,
    _NUMERIC_TAGS,
    _OBSTACLE_TAGS,
    _OBSTACLE_TYPES,
    SUPPORTED_VERSIONS,
    ScenarioError,
    _fail,
    _label,
    _one_line,
    _same_count,
)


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
            poly, _ = repair_polygon(shapely.Polygon(pts) if len(pts) >= 3 else shapely.Polygon())
            if poly is None:
                raise _fail(path, f"{_label(owner)} has zero size (degenerate polygon)")
            parts.append(poly)
        elif el.tag in ("shapeGroup", "absoluteShapeGroup"):
            for sub in el.findall("shape"):
                parts.append(_shape_geometry(path, sub, owner))
    return polygonal(shapely.union_all(parts)) if parts else shapely.Polygon()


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
