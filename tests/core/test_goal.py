"""The goal as the loop checks it and the planner aims for it (core.goal)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from occluscope.core.goal import GoalTarget, goal_reached, goal_reached_between
from occluscope.core.roads import make_lanelet, road_map, straight
from occluscope.core.route import ReferencePath
from occluscope.core.types import EgoState
from occluscope.core.world import Goal

ROAD = road_map({1: make_lanelet(1, straight((0.0, 0.0), 0.0, 200.0), 3.5)})
REF = ReferencePath.from_polyline(np.array([[0.0, 0.0], [200.0, 0.0]]))
AREA = shapely.box(100.0, -1.75, 110.0, 1.75)


def at(x: float, t: float, v: float = 10.0) -> EgoState:
    return EgoState(x, 0.0, 0.0, v, 0.0, t)


def test_every_part_of_the_goal_must_hold():
    g = Goal(area=AREA, time=(5.0, 8.0), velocity=(2.0, 6.0))
    assert goal_reached(g, ROAD, at(105.0, 6.0, 4.0), set())
    assert not goal_reached(g, ROAD, at(105.0, 4.9, 4.0), set())  # too early
    assert not goal_reached(g, ROAD, at(105.0, 8.1, 4.0), set())  # too late
    assert not goal_reached(g, ROAD, at(105.0, 6.0, 7.0), set())  # too fast
    assert not goal_reached(g, ROAD, at(95.0, 6.0, 4.0), set())  # not there
    assert goal_reached(Goal(time=(1.0, 2.0)), ROAD, at(0.0, 1.5), set())  # time only


def test_a_short_goal_region_is_not_jumped_over():
    g = Goal(area=shapely.box(100.0, -1.75, 100.5, 1.75))
    a, b = at(99.0, 1.0, 16.0), at(100.6, 1.1, 16.0)  # 1.6 m in one step
    assert not goal_reached(g, ROAD, b, set()) and goal_reached_between(g, ROAD, a, b, set())


def test_the_planner_aims_to_be_in_the_goal_inside_its_window():
    target = GoalTarget.of(Goal(area=AREA, time=(20.0, 24.0)), REF)
    assert target.s_range == pytest.approx((100.0, 110.0))
    # at cruise (10 m/s) the ego would pass the region by t = 11 s: slower, so as to be
    # in its middle (105 m) a quarter into the window (21 s)
    assert target.speed(0.0, 0.0, 10.0, 10.0, 15.0) == pytest.approx(105.0 / 21.0)
    # far enough away, cruise
    assert GoalTarget.of(Goal(area=AREA, time=(5.0, 24.0)), REF).speed(
        0.0, 0.0, 10.0, 10.0, 15.0
    ) == pytest.approx(10.0)
    # at cruise it would be there too late: hurry, up to the top speed
    late = GoalTarget.of(Goal(area=AREA, time=(0.0, 8.0)), REF)
    assert late.speed(0.0, 0.0, 10.0, 10.0, 15.0) == pytest.approx(100.0 / 7.9)
    assert late.speed(0.0, 0.0, 10.0, 10.0, 11.0) == pytest.approx(11.0)
    # the goal velocity near the goal, not from the start
    slow = GoalTarget.of(Goal(area=AREA, velocity=(0.0, 3.0)), REF)
    assert slow.speed(0.0, 0.0, 10.0, 10.0, 15.0) == pytest.approx(10.0)
    assert slow.speed(90.0, 5.0, 10.0, 10.0, 15.0) == pytest.approx(2.5)  # inside, by 0.5
    assert GoalTarget.of(Goal(time=(0.0, 9.0)), REF).speed(0.0, 0.0, 5.0, 10.0, 15.0) == 10.0
