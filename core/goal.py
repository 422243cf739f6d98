"""The goal of a planning problem, as the loop checks it and the planner aims for it.

A CommonRoad goal is reached when the ego is in the goal region (area or lanelets) during
the goal's time window at a speed within its velocity interval; any part may be missing.
Benchmark problems made from recorded traffic often ask for exactly that: be in a short
stretch of road between 8.9 and 9.9 s at most 5 m/s. A planner that cruises at the speed
limit arrives too early or too fast, so `GoalTarget` turns the goal into a target along
the reference path and `GoalTarget.speed` into the speed to aim for at each step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from .route import ReferencePath
from .types import EgoState
from .world import Goal, RoadMap

SPEED_TOL = 1e-6  # m/s: a goal velocity interval is closed, up to rounding
SPEED_MARGIN = 0.5  # m/s: how far inside a goal velocity interval the planner aims
COMFORT_DECEL = 2.0  # m/s^2: how gently the planner adjusts its speed for the goal
TIME_MARGIN = 0.1  # s: how far inside the goal's time window the planner aims to be
SUBSTEPS = 8  # poses checked along each loop step, so that a fast ego cannot skip a goal


def goal_reached(goal: Goal, road: RoadMap, ego: EgoState, lanelet_ids: set[int]) -> bool:
    """The ego is in the goal region (or on a goal lanelet) inside the time window at a
    speed within the velocity interval; a time-only goal is reached once its window opens
    (at a goal speed, if one is given)."""
    if goal.time is not None and not (goal.time[0] - 1e-9 <= ego.time <= goal.time[1] + 1e-9):
        return False
    if goal.velocity is not None and not (
        goal.velocity[0] - SPEED_TOL <= ego.v <= goal.velocity[1] + SPEED_TOL
    ):
        return False
    pt = shapely.Point(ego.x, ego.y)
    if goal.area is not None and not goal.area.is_empty:
        return bool(goal.area.contains(pt))
    if lanelet_ids:
        return any(road.lanelets[i].polygon.contains(pt) for i in lanelet_ids)
    return goal.time is not None or goal.velocity is not None


def goal_reached_between(
    goal: Goal, road: RoadMap, a: EgoState, b: EgoState, lanelet_ids: set[int]
) -> bool:
    """The goal is reached at some moment of the step from state a to state b (positions,
    time and speed interpolated linearly): a goal region shorter than one step's travel
    cannot be jumped over."""
    for f in np.linspace(1.0 / SUBSTEPS, 1.0, SUBSTEPS):
        mid = EgoState(
            a.x + f * (b.x - a.x),
            a.y + f * (b.y - a.y),
            b.heading,
            a.v + f * (b.v - a.v),
            b.a,
            a.time + f * (b.time - a.time),
        )
        if goal_reached(goal, road, mid, lanelet_ids):
            return True
    return False


@dataclass(frozen=True)
class GoalTarget:
    """The goal along the reference path: s_range (m) where the path runs through the goal
    region (None: no region on the path), time (absolute s) and velocity (m/s) windows."""

    s_range: tuple[float, float] | None
    time: tuple[float, float] | None
    velocity: tuple[float, float] | None

    @staticmethod
    def of(goal: Goal, ref: ReferencePath) -> GoalTarget:
        s_range = None
        if goal.area is not None and not goal.area.is_empty:
            hit = shapely.get_coordinates(ref.linestring.intersection(goal.area))
            if not len(hit):  # the region lies beside the path (a neighbouring lane)
                hit = shapely.get_coordinates(goal.area.boundary)
            s, _, _ = ref.to_frenet(hit)
            s_range = (float(np.min(s)), float(np.max(s)))
        return GoalTarget(s_range, goal.time, goal.velocity)

    def speed(self, s: float, t: float, v: float, cruise: float, top: float) -> float:
        """The speed to aim for at arc length s and time t (ego speed v): `cruise`, unless
        at cruise the ego would pass the whole goal region before its time window opens
        (then slower, so as to be in its middle a quarter into the window) or reach it
        only after the window closes (then faster, up to `top`); and the goal velocity
        once it is time to adjust to it (within the distance a comfortable change of
        speed takes)."""
        target = cruise
        if self.s_range is None:
            if self.velocity is not None and self.time is not None and t >= self.time[0] - 3.0:
                target = _clamp(target, self.velocity)
            return target
        s_in, s_out = self.s_range
        ahead = s_in - s
        if self.time is not None and s < s_out:
            lo, hi = self.time
            c = max(cruise, 1e-3)
            if t + (s_out - s) / c < lo + TIME_MARGIN:  # through it before it opens
                t_mid = lo + 0.25 * (hi - lo)
                s_mid = max(0.5 * (s_in + s_out), s)
                target = min(cruise, (s_mid - s) / max(t_mid - t, 1e-3))
            elif ahead > 0.0 and t + ahead / c > hi - TIME_MARGIN:  # there after it closes
                target = max(cruise, min(top, ahead / max(hi - TIME_MARGIN - t, 1e-3)))
        if self.velocity is not None:
            v_goal = _clamp(target, self.velocity)
            adjust = abs(v * v - v_goal * v_goal) / (2.0 * COMFORT_DECEL) + v * 1.0
            if ahead <= adjust or s >= s_in:
                target = v_goal
        return max(target, 0.0)


def _clamp(v: float, window: tuple[float, float]) -> float:
    """v clamped into a speed window, a little inside it: a receding-horizon planner
    approaches a target speed only asymptotically, so aiming at the edge never gets in."""
    lo, hi = max(window[0], 0.0), window[1]
    if not math.isfinite(hi):
        return max(v, lo + SPEED_MARGIN)
    m = min(SPEED_MARGIN, 0.25 * max(hi - lo, 0.0))
    return min(max(v, lo + m), hi - m) if lo <= hi else hi
