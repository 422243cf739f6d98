"""The perception half of the method as one library call.

    observer = Observer(road, reference_path)            # once
    obs = observer.observe(ego_state, detected_obstacles)  # every planning step

With the occlusion memory (`core.memory`) the caller carries the memory from step to step:

    memory = OcclusionMemory()                              # nothing seen yet
    obs = observer.observe(ego_state, detected_obstacles, memory=memory)
    memory = obs.memory                                     # for the next step

`observe` is a pure function of its inputs (the observer only holds the map, the
reference path and memoised map look-ups).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from .memory import MemoryMap, OcclusionMemory, Recall, remember
from .phantoms import PhantomConfig, RouteCache, predict
from .route import ReferencePath
from .sensor import BoundaryView, SensorConfig, SensorModel, Shadows, Visibility
from .spawn import Intention, SpawnConfig, SpawnMap, SpawnPoints, ego_intention, find_spawn_points
from .types import EgoState, ObstacleSet, PhantomPredictions
from .world import RoadMap


@dataclass(frozen=True)
class OcclusionConfig:
    """Configuration of the perception stages."""

    sensor: SensorConfig = field(default_factory=SensorConfig)
    spawn: SpawnConfig = field(default_factory=SpawnConfig)
    phantoms: PhantomConfig = field(default_factory=PhantomConfig)


@dataclass(frozen=True)
class Observation:
    """One step's perception: visible/occluded areas, spawn points, phantom predictions,
    the ego's Frenet position (s, d), its intention (which blind spots were searched) and
    stage timings in ms. With the occlusion memory: `memory`, the memory after this step
    (pass it to the next), and `recall`, what it said at this one; both None without."""

    visibility: Visibility
    spawn: SpawnPoints
    predictions: PhantomPredictions
    ego_s: float
    ego_d: float
    timings: dict[str, float]
    intention: Intention = Intention.STRAIGHT
    memory: OcclusionMemory | None = None
    recall: Recall | None = None


class Observer:
    """Built once from road map and reference path; `observe` per step."""

    def __init__(
        self, road: RoadMap, ref: ReferencePath, config: OcclusionConfig | None = None
    ) -> None:
        self.road = road
        self.ref = ref
        self.config = config or OcclusionConfig()
        self.sensor = SensorModel(road, self.config.sensor)
        self.spawn_map = SpawnMap.of(road, ref, self.config.spawn)
        self.routes = RouteCache(road)
        self._memory_map: MemoryMap | None = None

    @property
    def memory_map(self) -> MemoryMap:
        """The map look-ups of the occlusion memory, built on first use."""
        if self._memory_map is None:
            ph = self.config.phantoms
            self._memory_map = MemoryMap.of(self.road, ph.agents, ph.use_speed_limit)
        return self._memory_map

    def observe(
        self,
        ego: EgoState,
        obstacles: ObstacleSet,
        boundary: BoundaryView | None = None,
        shadows: Shadows | None = None,
        memory: OcclusionMemory | None = None,
    ) -> Observation:
        """Visible and occluded areas with `obstacles` (what the ego has detected) as
        occluders, spawn points and phantom predictions for the ego pose.

        `boundary` reuses a boundary view already computed for this pose; `shadows`
        reuses shadows computed for this pose with these or more occluders (`detect`'s).
        `memory`: the occlusion memory of an earlier step (of at most `ego.time`): phantoms
        only where a road user could be now; the observation carries the memory updated
        with what is seen now. None: the paper's memoryless method.
        """
        cfg = self.config
        mm = self.memory_map if memory is not None else None  # built once, not timed
        t0 = time.perf_counter()
        origin = ego.xy
        vis = self.sensor.view(origin, ego.heading, obstacles, boundary=boundary, shadows=shadows)
        t1 = time.perf_counter()
        recall = None
        if mm is not None and memory is not None:
            memory, recall = remember(mm, memory, vis, obstacles, ego.time, cfg.sensor)
        tm = time.perf_counter()
        s, d, _ = self.ref.to_frenet(origin)
        sc = cfg.spawn
        intention = ego_intention(self.ref, float(s), sc.look_ahead(ego.v), sc.turn_curvature)
        sp = find_spawn_points(
            self.spawn_map,
            origin,
            float(s),
            vis,
            obstacles,
            sc,
            cfg.phantoms.agents,
            speed=ego.v,
            intention=intention,
            recall=recall,
        )
        t2 = time.perf_counter()
        preds = predict(sp, cfg.phantoms, self.routes)
        t3 = time.perf_counter()
        timings = {"sensor": (t1 - t0) * 1e3}
        if recall is not None:
            timings["memory"] = (tm - t1) * 1e3
        timings["spawn"] = (t2 - tm) * 1e3
        timings["phantoms"] = (t3 - t2) * 1e3
        obs = Observation(vis, sp, preds, float(s), float(d), timings, intention)
        return obs if recall is None else replace(obs, memory=memory, recall=recall)

    def detect(
        self, ego: EgoState, ground_truth: ObstacleSet
    ) -> tuple[Shadows, BoundaryView, np.ndarray]:
        """Which ground-truth obstacles the sensor sees from the ego pose: the shadows with
        every obstacle occluding, the boundary view (both reusable by `observe`), and a
        (K,) mask of detected obstacles."""
        bv = self.sensor.boundary_view(ego.xy, ego.heading)
        sh = self.sensor.shadows(ego.xy, ego.heading, ground_truth, boundary=bv)
        mask = np.isin(ground_truth.ids, np.asarray(sh.detected, dtype=np.int64))
        return sh, bv, mask
