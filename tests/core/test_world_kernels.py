"""World.states_over, the batched compiled interpolation of the obstacles' recorded states,
against Obstacle.states_over one by one (its twin): the same bits for moving and static
obstacles, a single state, steps before the first and after the last state, fractional and
whole steps, headings across +-pi."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from occluscope.core.types import AgentType
from occluscope.core.world import Obstacle, PlanningProblem, RoadMap, World


def _world(seed: int, n: int) -> World:
    rng = np.random.default_rng(seed)
    obs = []
    for i in range(n):
        k = int(rng.choice([1, 2, rng.integers(3, 60)]))
        st_ = np.column_stack(
            [
                np.cumsum(rng.normal(0, 1, k)),
                np.cumsum(rng.normal(0, 1, k)),
                rng.uniform(-np.pi, np.pi, k),  # jumps across +-pi
                rng.uniform(0, 15, k),
                rng.normal(0, 2, k),
            ]
        )
        static = bool(rng.random() < 0.3)
        obs.append(
            Obstacle(i + 1, AgentType.CAR, "car", static, 4.5, 1.8, int(rng.integers(0, 20)), st_)
        )
    road = RoadMap(lanelets={}, drivable=None)
    return World(
        "ZAM_Test-1_1_T-1", "test", 0.1, road, tuple(obs), PlanningProblem(1, 0, 0, 0, 0, 0)
    )


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 12), start=st.floats(-3.0, 90.0))
def test_batched_states_equal_the_per_obstacle_twin(seed, n, start):
    w = _world(seed, n)
    ids = tuple(int(i) for i in np.random.default_rng(seed).permutation(np.arange(1, n + 1)))
    for k in (start + np.arange(31) * 0.37, np.round(start) + np.arange(31.0)):
        kernel = w.states_over(ids, k)
        twin = np.array([w.obstacle_by_id[i].states_over(k) for i in ids])
        assert kernel.shape == (n, 31, 5)
        assert np.array_equal(kernel, twin, equal_nan=True)
