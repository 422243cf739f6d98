"""01 - the perception half of the method on plain arrays, as a planner author calls it.

Build an Observer once from the road map and the reference path; every planning step,
observe with the ego state and the obstacles your perception detected (and, if you like,
the occlusion memory of the step before); then score your candidates with the metrics and
judge them.

Run: python examples/01_observe.py (from the repository root or anywhere).
"""

import numpy as np

from occluscope import scenarios
from occluscope.core.assess import Thresholds, judge
from occluscope.core.commonroad import load_world
from occluscope.core.memory import OcclusionMemory
from occluscope.core.metrics import evaluate
from occluscope.core.observe import Observer
from occluscope.core.route import reference_path_for
from occluscope.core.types import EgoParams, EgoState, ObstacleSet, TrajectoryBatch

world = load_world(scenarios.path_of("right-turn-pedestrian"))  # or any CommonRoad file
p = world.problem
route, ref = reference_path_for(world.road, np.array([p.x, p.y]), p.heading, p.goal)
observer = Observer(world.road, ref)  # once
memory = OcclusionMemory()  # optional: what was seen empty stays so (None: the paper's way)

# every planning step: the ego state (time in s) and the obstacles your perception detected
ego = EgoState(x=1.75, y=-12.0, heading=np.pi / 2, v=7.0, time=0.0)
detected = ObstacleSet.from_arrays(
    ids=[7], x=[-1.75], y=[20.0], heading=[-np.pi / 2], v=[5.0], length=4.5, width=1.8
)
obs = observer.observe(ego, detected, memory=memory)
memory = obs.memory  # carried on: pass it in with the next step's (later) ego state
vis = obs.visibility  # shapely areas: visible, occluded_obstacles, occluded_boundary
print(f"visible {vis.visible.area:.0f} m^2, occluded {vis.occluded.area:.0f} m^2")
print(obs.spawn.labels(), obs.predictions.x.shape)  # phantoms, (P, T) predicted traces

# score your planner's candidates, (N, T) arrays on the prediction time grid
t = obs.predictions.t
v = np.linspace(0.0, 8.0, 9)[:, None] * np.ones_like(t)  # nine constant-speed candidates
x, y, heading, _, _ = ref.sample(obs.ego_s + v * t)  # along the reference path
trajs = TrajectoryBatch(t=t, x=x, y=y, heading=heading, v=v, a=np.zeros_like(v))
table = evaluate(trajs, obs.predictions, EgoParams())
verdict = judge(table, Thresholds(risk=0.01, dce=1.0))
print(verdict.valid)  # which candidates pass
print([verdict.failed(i) for i in np.flatnonzero(~verdict.valid)])  # and why the others fail
