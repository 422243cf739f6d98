"""What the CommonRoad reader, writer and pre-checks share: format constants, the type
tables between CommonRoad obstacle types and the project's agent types, the errors, and
small helpers (silencing commonroad-io, one-line messages)."""

from __future__ import annotations

import contextlib
import io
import logging
import math
import warnings
from collections.abc import Iterator
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from ..types import AgentType

SUPPORTED_VERSIONS = ("2018b", "2020a")
OPEN_END_STEP = 2**31 - 1  # goal time interval end that stands for "no time limit"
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


def commonroad_angle(angle: float) -> float:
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


def _fail(path: Path, msg: str) -> ScenarioError:
    return ScenarioError(f"{path}: {msg}")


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
