"""The occlusion memory on the bundled scenarios at the paper's limit (risk <= 0.01): it
never claims a hidden road user's place empty, never turns an avoided collision into one,
and never makes a clear variant slower."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
import shapely

from occluscope import scenarios
from occluscope.app.common import load_scenario
from occluscope.core.assess import Thresholds
from occluscope.core.memory import MemoryMap
from occluscope.core.shapes import wrap_angle
from occluscope.core.simulation import SimConfig, simulate
from occluscope.core.spawn import SpawnKind
from occluscope.core.types import AgentType

HIDDEN = [n for n in scenarios.names() if not n.endswith("-clear")]
CLEAR = [n for n in scenarios.names() if n.endswith("-clear")]


@cache
def _run(name: str, memory: bool):
    cfg = SimConfig(thresholds=Thresholds(risk=0.01), memory=memory)
    return simulate(load_scenario(name), cfg)


def _lanelet_of(road, mm: MemoryMap, agent, x: float, y: float, heading: float):
    """The lanelet a road user travels along: of those its type may use that cover its
    centre and run its way, the one whose centre line is nearest."""
    pt = shapely.Point(x, y)
    best, best_d = None, np.inf
    for lid in road.lanelets_at(np.array([x, y])):
        if lid not in mm.lanelets[agent]:
            continue
        line = shapely.LineString(road.lanelets[lid].center)
        s = line.project(pt)
        a = line.interpolate(max(s - 0.5, 0.0))
        b = line.interpolate(min(s + 0.5, line.length))
        if abs(wrap_angle(np.arctan2(b.y - a.y, b.x - a.x) - heading)) > np.pi / 4:
            continue
        if line.distance(pt) < best_d:
            best, best_d = (lid, s), line.distance(pt)
    return best


@pytest.mark.slow
@pytest.mark.parametrize("name", HIDDEN)
def test_memory_never_claims_the_hidden_road_users_place(name: str) -> None:
    run = _run(name, True)
    road = run.world.road
    mm = MemoryMap.of(road)
    checked = 0
    for f in run.frames:
        for oid in f.hidden:
            i = int(np.flatnonzero(f.obstacles.ids == oid)[0])
            kind = AgentType(int(f.obstacles.kind[i]))
            x, y, h = (float(getattr(f.obstacles, a)[i]) for a in ("x", "y", "heading"))
            if kind == AgentType.PEDESTRIAN:
                fp = f.obstacles.footprints[i]
                assert shapely.intersection(fp, f.recall.pedestrian_clear).area < 1e-9, f.step
                checked += 1
            elif kind in (AgentType.BICYCLE, AgentType.CAR):
                on = _lanelet_of(road, mm, kind, x, y, h)
                if on is None:
                    continue
                assert f.recall.memory.may_hold(kind, [on[0]], [on[1]])[0], (f.step, on)
                checked += 1
    assert checked > 10  # the hidden road user was hidden for a while


@pytest.mark.slow
@pytest.mark.parametrize("name", HIDDEN)
def test_memory_keeps_every_avoided_collision_avoided(name: str) -> None:
    if _run(name, False).collision:
        pytest.skip("the memoryless run collides too")
    assert not _run(name, True).collision


@pytest.mark.slow
@pytest.mark.parametrize("name", CLEAR)
def test_memory_never_makes_a_clear_variant_slower(name: str) -> None:
    off, on = _run(name, False), _run(name, True)
    if off.goal_reached:
        assert on.goal_reached
        assert on.time_to_goal <= off.time_to_goal + 1e-9
    assert not on.collision


@pytest.mark.slow
@pytest.mark.parametrize("name", ["left-turn-truck", "left-turn-truck-clear"])
def test_phantoms_behind_moving_obstacles_stand_where_one_could_be(name: str) -> None:
    run = _run(name, True)
    seen = 0
    for f in run.frames:
        sp = f.spawn
        for i in np.flatnonzero(sp.kind == SpawnKind.DYNAMIC):
            lid = int(sp.lanelet[i])
            s = shapely.LineString(run.world.road.lanelets[lid].center).project(
                shapely.Point(sp.x[i], sp.y[i])
            )
            assert f.recall.memory.may_hold(AgentType(int(sp.agent[i])), [lid], [s])[0]
            seen += 1
    assert seen > 0
