"""The closed loop over a scenario, as named stages, one scenario time step at a time:

    perceive  which ground-truth obstacles the sensor detects          (`perceive`)
    observe   visible / occluded areas, spawn points, phantoms         (`observe`)
    plan      a `StepPlanner` turns the `Situation` into a `Decision`  (default: `FrenetPlanner`)
    advance   the ego one step along the chosen trajectory             (`advance`)
    check     collision with the ground truth, goal, time limit        (`collision`)

`simulate(world, config, planner=...)` runs it and returns a `Run` (the world, the config,
one `Frame` per step and the outcome). The planner hook is how a planner that is not
occluscope's drives a scenario closed loop (see examples/02_bring_your_own_planner.py).
Frames are the single source for the browser view, the recordings and the JSON output.
Nothing here knows about drawing.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np
import shapely

from . import planner as pl
from .assess import Thresholds, Verdict
from .conflict import ConflictZones, collision_kind
from .events import Event
from .goal import GoalTarget, goal_reached_between
from .memory import OcclusionMemory, Recall
from .metrics import MetricTable
from .observe import Observation, Observer, OcclusionConfig
from .planner import Decision, Reasons
from .route import LaneOffsets, ReferencePath, RouteWarning, reference_path_for
from .sensor import BoundaryView, Shadows, Visibility
from .shapes import rectangle
from .spawn import Intention, SpawnPoints
from .types import EgoParams, EgoState, ObstacleSet, PhantomPredictions, TrajectoryBatch
from .world import World


@dataclass(frozen=True)
class SimConfig:
    """Everything that decides a run besides the world.

    thresholds: occlusion limits (none enabled = no limits); occlusion: False turns the
    occlusion module off entirely (the baseline planner, no phantoms or metrics);
    max_time: s, overrides the goal's time window end; desired_speed: m/s, None = from
    the scenario (goal velocity, speed limit or the initial speed, at least 8 m/s).
    keep_overlapping: keep obstacles whose footprint overlaps the ego's at the start
    (by default they are left out: in files made from recorded traffic, the vehicle the
    planning problem was made from often is still an obstacle, at the ego's own pose).
    memory: the occlusion memory (`core.memory`): blind spots seen empty stay empty until a
    hidden road user could have reached them (off by default, the paper's memoryless
    method; needs the occlusion module).
    """

    ego: EgoParams = field(default_factory=EgoParams)
    planner: pl.PlannerConfig = field(default_factory=pl.PlannerConfig)
    perception: OcclusionConfig = field(default_factory=OcclusionConfig)
    thresholds: Thresholds = field(default_factory=Thresholds)
    occlusion: bool = True
    max_time: float | None = None
    desired_speed: float | None = None
    default_time_limit: float = 30.0
    keep_overlapping: bool = False
    memory: bool = False

    def __post_init__(self) -> None:
        if self.memory and not self.occlusion:
            raise ValueError("the occlusion memory needs the occlusion module")
        if self.max_time is not None and not (np.isfinite(self.max_time) and self.max_time > 0):
            raise ValueError(f"max time must be a positive number of seconds, got {self.max_time}")
        if self.desired_speed is not None and not (0 < self.desired_speed <= self.ego.max_speed):
            raise ValueError("desired speed must be in (0, max speed]")


@dataclass(frozen=True)
class Frame:
    """Everything about one simulation step.

    ego: state at the step's start; ego_s, ego_d: its Frenet position; obstacles: ground
    truth present at this step; detected: ids the sensor saw; visibility: areas as the
    ego knows them (detected obstacles as occluders); spawn, predictions: phantoms;
    candidates: all sampled trajectories (N, T) (plus an emergency stop if one was
    needed, flagged by `emergency`); feasible, collision_free, valid: (N,) masks
    (valid is all True when no limits apply); infeasible_reason[i]: the failed checks;
    cost: (N,); metrics/verdict: None when the occlusion module is off; chosen: index
    into candidates; fallback: no candidate passed, braking was chosen; events: what
    happened at this step (core.events); timings: ms per stage; fallback_kind /
    fallback_reason: which fallback the planner took and why; zones: the conflict zones
    it kept out of (where it must not come to rest), None if it used none; intention: what the
    ego was about to do (straight on, turning left or right), which decides the blind
    spots searched; recall: what the occlusion memory said at this step (where road users
    could be, what was seen empty), None without the memory.
    """

    step: int
    time: float
    ego: EgoState
    ego_s: float
    ego_d: float
    obstacles: ObstacleSet
    detected: tuple[int, ...]
    visibility: Visibility
    spawn: SpawnPoints
    predictions: PhantomPredictions
    candidates: TrajectoryBatch
    feasible: np.ndarray
    collision_free: np.ndarray
    valid: np.ndarray
    infeasible_reason: Reasons
    cost: np.ndarray
    metrics: MetricTable | None
    verdict: Verdict | None
    chosen: int
    fallback: bool
    emergency: bool
    events: tuple[Event, ...]
    timings: dict[str, float]
    fallback_kind: str | None = None
    fallback_reason: str = ""
    zones: ConflictZones | None = None
    intention: Intention = Intention.STRAIGHT
    recall: Recall | None = None

    @property
    def hidden(self) -> tuple[int, ...]:
        """Ground-truth obstacle ids present but not detected."""
        det = set(self.detected)
        return tuple(int(i) for i in self.obstacles.ids if int(i) not in det)

    @property
    def chosen_trajectory(self) -> TrajectoryBatch:
        return self.candidates.take([self.chosen])

    def chosen_metrics(self) -> dict[str, float]:
        if self.metrics is None:
            return {}
        return {
            n: float(self.metrics.values[self.chosen, j]) for j, n in enumerate(self.metrics.names)
        }


@dataclass(frozen=True)
class Run:
    """A finished (or stopped) closed-loop run. world: the world as simulated (without
    the dropped obstacles, which overlapped the ego at the start); notes: one line each on
    what was left out or replaced to run the scenario (also issued as warnings)."""

    world: World
    config: SimConfig
    route: tuple[int, ...]
    reference: ReferencePath
    frames: tuple[Frame, ...]
    outcome: str
    collision_step: int | None = None
    collision_with: int | None = None
    final_ego: EgoState | None = None
    dropped_obstacles: tuple[int, ...] = ()
    collision_kind: str | None = None
    notes: tuple[str, ...] = ()

    @property
    def goal_reached(self) -> bool:
        return self.outcome == "goal_reached"

    @property
    def collision(self) -> bool:
        return self.outcome == "collision"

    @property
    def cycle(self) -> float:
        """The loop's step in s: the planning cycle (not the scenario file's dt)."""
        return float(self.config.planner.dt)

    @property
    def duration(self) -> float:
        """Simulated time in s."""
        return len(self.frames) * self.cycle

    @property
    def min_velocity(self) -> float:
        return float(min(f.ego.v for f in self.frames)) if self.frames else float("nan")

    @property
    def time_to_goal(self) -> float | None:
        if not self.goal_reached or self.final_ego is None:
            return None
        return float(self.final_ego.time - self.world.problem.time)


MIN_DESIRED_SPEED = 0.5  # m/s: the lowest cruise speed the goal makes the planner aim for
HURRY = 1.5  # how much faster than cruise the planner goes to be at the goal in time


class SimulationError(RuntimeError):
    """The closed loop cannot start or continue (message names the cause)."""


class SimulationWarning(UserWarning):
    """The closed loop runs, but something in the scenario was left out or replaced."""


def desired_speed(world: World, route: list[int], cfg: SimConfig) -> float:
    """The cruise speed: as configured, else the lowest speed limit on the route, else the
    initial speed (at least 10 m/s); never above the ego's top speed. (The goal's velocity
    interval is aimed for near the goal: see `GoalTarget.speed`.)"""
    if cfg.desired_speed is not None:
        return cfg.desired_speed
    limits = [
        world.road.lanelets[i].speed_limit for i in route if world.road.lanelets[i].speed_limit
    ]
    if limits:
        return float(min(min(limits), cfg.ego.max_speed))
    return float(min(max(world.problem.v, 10.0), cfg.ego.max_speed))


def time_limit(world: World, cfg: SimConfig) -> float:
    if cfg.max_time is not None:
        return float(cfg.max_time)
    g = world.problem.goal
    if g.time is not None and np.isfinite(g.time[1]):
        return float(g.time[1] - world.problem.time)
    return cfg.default_time_limit


def overlapping_start(world: World, ego: EgoParams) -> tuple[int, ...]:
    """Ids of the obstacles whose footprint overlaps the ego's at the planning problem's
    start: usually the recorded vehicle the problem was made from."""
    p = world.problem
    gt = world.obstacles_at(p.time)
    if not gt.n:
        return ()
    fp = rectangle(p.x, p.y, p.heading, ego.length, ego.width)
    hit = shapely.intersects(np.array(gt.footprints, dtype=object), fp)
    return tuple(int(i) for i in gt.ids[hit])


def start_world(world: World, cfg: SimConfig) -> tuple[World, tuple[int, ...]]:
    """The world a run simulates and the obstacles left out of it: those overlapping the
    ego at the start, unless cfg.keep_overlapping (one warning names them)."""
    if cfg.keep_overlapping:
        return world, ()
    drop = overlapping_start(world, cfg.ego)
    if not drop:
        return world, ()
    warnings.warn(
        f"{world.scenario_id}: obstacle{'s' if len(drop) > 1 else ''} "
        f"{', '.join(map(str, drop))} overlap{'' if len(drop) > 1 else 's'} the ego at the start "
        "(the recorded vehicle of the planning problem?) and "
        f"{'are' if len(drop) > 1 else 'is'} left out; --keep-overlapping keeps them",
        SimulationWarning,
        stacklevel=3,
    )
    kept = tuple(o for o in world.obstacles if o.id not in drop)
    return replace(world, obstacles=kept), drop


def prepare(world: World, cfg: SimConfig) -> tuple[list[int], ReferencePath]:
    p = world.problem
    try:
        return reference_path_for(world.road, np.array([p.x, p.y]), p.heading, p.goal)
    except ValueError as e:
        raise SimulationError(f"{world.scenario_id}: {e}") from e


@dataclass(frozen=True)
class Situation:
    """What a planner gets at one step of the closed loop (all of it as the ego knows it).

    step: loop step (0 = the planning problem's start); ego: its state; kappa: the path
    curvature of the trajectory it follows (1/m, 0 at the start); reference, route: the
    reference path and the lanelet route to the goal; detected: the obstacles the sensor
    sees now; observation: visible / occluded areas, spawn points and the phantom
    predictions (empty when the occlusion module is off); predict_obstacles(t): the
    detected obstacles' predicted motion on a planner's time grid t (s from now);
    config: the run's configuration (ego parameters, thresholds, occlusion on/off).
    """

    step: int
    ego: EgoState
    kappa: float
    reference: ReferencePath
    route: tuple[int, ...]
    detected: ObstacleSet
    observation: Observation
    predict_obstacles: Callable[[np.ndarray], PhantomPredictions]
    config: SimConfig

    @property
    def phantoms(self) -> PhantomPredictions:
        return self.observation.predictions


StepPlanner = Callable[[Situation], Decision]
"""The simulation's planner hook: a function of the situation that returns the decision
(the candidates it considered and the one the ego follows). Default: `FrenetPlanner`."""


@dataclass(frozen=True)
class FrenetPlanner:
    """occluscope's own planner as a hook: the funnel of `core.planner.plan` with the
    occlusion check of the run's thresholds (none when the occlusion module is off)."""

    config: pl.PlannerConfig
    ego: EgoParams
    thresholds: Thresholds
    occlusion: bool = True
    goal: GoalTarget | None = None
    lanes: LaneOffsets | None = None

    @staticmethod
    def for_world(
        world: World, route: list[int] | tuple[int, ...], cfg: SimConfig, ref: ReferencePath
    ) -> FrenetPlanner:
        """The planner of a run: the configured planner cruising at the scenario's desired
        speed, aiming for its goal, offered the neighbouring lanes of its route."""
        pcfg = replace(cfg.planner, desired_speed=desired_speed(world, list(route), cfg))
        goal = GoalTarget.of(world.problem.goal, ref)
        lanes = LaneOffsets.of(world.road, route, ref)
        return FrenetPlanner(pcfg, cfg.ego, cfg.thresholds, cfg.occlusion, goal, lanes)

    def __call__(self, sit: Situation) -> Decision:
        fs = pl.frenet_state(sit.reference, sit.ego, sit.kappa)
        cfg = self.config
        if self.goal is not None:
            top = min(self.ego.max_speed, HURRY * cfg.desired_speed)
            v = self.goal.speed(fs.s, sit.ego.time, sit.ego.v, cfg.desired_speed, top)
            if abs(v - cfg.desired_speed) > 1e-9:
                cfg = cfg.with_speed(max(v, MIN_DESIRED_SPEED))
        lateral = None
        if self.lanes is not None and self.lanes.s.size:
            extra = self.lanes.around(fs.s, cfg.lane_lookahead, float(np.abs(cfg.d_samples).max()))
            if extra.size:
                lateral = np.unique(np.concatenate([cfg.d_samples, extra]))
        check = None
        if self.occlusion:
            check = pl.OcclusionCheck(sit.phantoms, self.thresholds, self.ego)
        obstacles = sit.predict_obstacles(cfg.t)
        t_rest = np.arange(0.0, cfg.rest_horizon + 1e-9, cfg.rest_step)
        zones = ConflictZones.of(sit.predict_obstacles(t_rest), sit.phantoms)
        p = pl.plan(sit.reference, fs, self.ego, cfg, obstacles, check, zones, lateral)
        return p.decision()


def simulate(
    world: World,
    cfg: SimConfig | None = None,
    on_frame: Callable[[Frame], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    planner: StepPlanner | None = None,
) -> Run:
    """Run the closed loop to its end. `on_frame` sees each frame as it is produced;
    `should_stop` is polled each step (a stopped run ends with outcome time_limit);
    `planner` replaces occluscope's own planner (see `StepPlanner`)."""
    cfg = cfg or SimConfig()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SimulationWarning)
        warnings.simplefilter("always", RouteWarning)
        world, dropped = start_world(world, cfg)
        route, ref = prepare(world, cfg)
    notes = []
    for w in caught:  # told once, and kept on the run for the views that cannot show warnings
        if issubclass(w.category, SimulationWarning | RouteWarning):
            notes.append(" ".join(str(w.message).split()))
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    frames: list[Frame] = []
    it = steps(world, cfg, route, ref, planner)
    outcome, coll_step, coll_with, final, kind = "time_limit", None, None, None, None
    try:
        while True:
            fr = next(it)
            frames.append(fr)
            if on_frame is not None:
                on_frame(fr)
            if should_stop is not None and should_stop():
                break
    except StopIteration as stop:
        outcome, coll_step, coll_with, final, kind = stop.value
    return Run(
        world,
        cfg,
        tuple(route),
        ref,
        tuple(frames),
        outcome,
        coll_step,
        coll_with,
        final,
        dropped,
        kind,
        tuple(notes),
    )


# ------------------------------------------------------------------------------ stages


@dataclass(frozen=True)
class Perception:
    """What the sensor sees of the ground truth from one pose: the detected obstacles, and
    the shadows and boundary view computed on the way (reused by the observation)."""

    detected: ObstacleSet
    shadows: Shadows
    boundary: BoundaryView
    ms: float


def perceive(observer: Observer, ego: EgoState, ground_truth: ObstacleSet) -> Perception:
    """Which ground-truth obstacles the sensor detects from the ego pose."""
    t0 = time.perf_counter()
    shadows, boundary, mask = observer.detect(ego, ground_truth)
    return Perception(
        ground_truth.subset(mask), shadows, boundary, (time.perf_counter() - t0) * 1e3
    )


def observe(
    observer: Observer,
    ego: EgoState,
    seen: Perception,
    occlusion: bool,
    memory: OcclusionMemory | None = None,
) -> Observation:
    """Blind spots and phantoms for the ego pose, with only the detected obstacles as
    occluders (the ego knows nothing else); no phantoms when the occlusion module is off.
    With the occlusion `memory` of the step before, the observation carries the next."""
    obs = observer.observe(
        ego, seen.detected, boundary=seen.boundary, shadows=seen.shadows, memory=memory
    )
    if occlusion:
        return obs
    return replace(obs, predictions=PhantomPredictions.empty(obs.predictions.t))


def advance(ego: EgoState, traj: TrajectoryBatch, chosen: int, dt: float) -> EgoState:
    """The ego one step along the chosen trajectory (speed never below 0)."""
    return EgoState(
        float(traj.x[chosen, 1]),
        float(traj.y[chosen, 1]),
        float(traj.heading[chosen, 1]),
        max(float(traj.v[chosen, 1]), 0.0),
        float(traj.a[chosen, 1]),
        ego.time + dt,
    )


def collision(ground_truth: ObstacleSet, ego: EgoState, params: EgoParams) -> int | None:
    """Id of the first ground-truth obstacle whose footprint meets the ego's, or None."""
    if not ground_truth.n:
        return None
    fp = rectangle(ego.x, ego.y, ego.heading, params.length, params.width)
    inter = shapely.intersects(np.array(ground_truth.footprints, dtype=object), fp)
    return int(ground_truth.ids[np.flatnonzero(inter)[0]]) if np.any(inter) else None


def perception_on_grid(cfg: SimConfig) -> OcclusionConfig:
    """The perception configuration with the phantoms predicted on the planner's time
    grid (its dt and horizon), so that the metrics compare like with like."""
    ph, pc = cfg.perception.phantoms, cfg.planner
    if abs(ph.dt - pc.dt) < 1e-12 and abs(ph.horizon - pc.horizon) < 1e-12:
        return cfg.perception
    return replace(cfg.perception, phantoms=replace(ph, dt=pc.dt, horizon=pc.horizon))


def steps(
    world: World,
    cfg: SimConfig,
    route: list[int],
    ref: ReferencePath,
    planner: StepPlanner | None = None,
) -> Iterator[Frame]:
    """The closed loop as a generator of frames: perceive, observe, plan, advance and
    check for collisions, once per planning cycle (`cfg.planner.dt`, 0.1 s by default, the
    paper's cycle) whatever the scenario file's time step: the ground truth between the
    file's steps is interpolated (`World.obstacles_at`), and the detected obstacles'
    predictions are taken on the planner's grid (`World.predict`). Its return value
    (StopIteration.value) is (outcome, collision_step, collision_with, final ego state,
    collision kind)."""
    p = world.problem
    dt = cfg.planner.dt  # the planning cycle: the loop's step, whatever the file's dt
    planner = planner or FrenetPlanner.for_world(world, route, cfg, ref)
    observer = Observer(world.road, ref, perception_on_grid(cfg))
    goal_ids = set(world.problem.goal.lanelets)
    ego = EgoState(p.x, p.y, p.heading, p.v, 0.0, p.time)
    t_end = p.time + time_limit(world, cfg)
    ever_detected: set[int] = set()
    memory = OcclusionMemory() if cfg.memory else None  # what was seen empty, carried on
    kappa = 0.0  # the ego's path curvature, carried from the trajectory it follows
    k = 0
    gt = world.obstacles_at(p.time)
    while True:
        t_step = time.perf_counter()
        events: list[Event] = []
        seen = perceive(observer, ego, gt)
        for oid in seen.detected.ids:
            if int(oid) not in ever_detected:
                ever_detected.add(int(oid))
                if k > 0:
                    events.append(Event.detected(world.obstacle_by_id[int(oid)].role, int(oid)))
        obs = observe(observer, ego, seen, cfg.occlusion, memory)
        memory = obs.memory
        ids = tuple(int(i) for i in seen.detected.ids)
        now = p.time + k * dt
        sit = Situation(
            step=k,
            ego=ego,
            kappa=kappa,
            reference=ref,
            route=tuple(route),
            detected=seen.detected,
            observation=obs,
            predict_obstacles=lambda t, ids=ids, now=now: world.predict(ids, now, t),
            config=cfg,
        )
        dec = planner(sit)
        if dec.fallback:
            events.append(Event.fallback())
        timings = {"perceive": seen.ms, **obs.timings, **dec.timings}
        timings["step"] = (time.perf_counter() - t_step) * 1e3
        frame = Frame(
            step=k,
            time=ego.time,
            ego=ego,
            ego_s=obs.ego_s,
            ego_d=obs.ego_d,
            obstacles=gt,
            detected=ids,
            visibility=obs.visibility,
            spawn=obs.spawn,
            predictions=obs.predictions,
            candidates=dec.candidates,
            feasible=dec.feasible,
            collision_free=dec.collision_free,
            valid=dec.valid,
            infeasible_reason=dec.reasons,
            cost=dec.cost,
            metrics=dec.metrics,
            verdict=dec.verdict,
            chosen=dec.chosen,
            fallback=dec.fallback,
            emergency=dec.emergency,
            events=tuple(events),
            timings=timings,
            fallback_kind=dec.fallback_kind,
            fallback_reason=dec.fallback_reason,
            zones=dec.zones,
            intention=obs.intention,
            recall=obs.recall,
        )
        nxt = advance(ego, dec.candidates, dec.chosen, dt)
        gt_next = world.obstacles_at(p.time + (k + 1) * dt)
        hit = collision(gt_next, nxt, cfg.ego)
        if hit is not None:
            j = int(np.flatnonzero(gt_next.ids == hit)[0])
            zones = dec.zones
            if zones is None:  # a planner without zones: those of what the ego saw
                t_rest = np.arange(0.0, cfg.planner.rest_horizon + 1e-9, cfg.planner.rest_step)
                zones = ConflictZones.of(world.predict(ids, now, t_rest), obs.predictions)
            kind = collision_kind(
                nxt,
                cfg.ego,
                np.array([gt_next.x[j], gt_next.y[j]]),
                float(gt_next.heading[j]),
                float(gt_next.v[j]),
                zones,
            )
            yield _with_events(frame, Event.collision(world.obstacle_by_id[hit].role, hit))
            return "collision", k + 1, hit, nxt, kind
        if goal_reached_between(world.problem.goal, world.road, ego, nxt, goal_ids):
            yield _with_events(frame, Event.goal_reached())
            return "goal_reached", None, None, nxt, None
        if nxt.time > t_end + 1e-9:
            yield _with_events(frame, Event.time_limit())
            return "time_limit", None, None, nxt, None
        yield frame
        ego = nxt
        gt = gt_next
        kappa = float(dec.candidates.kappa[dec.chosen, 1])
        k += 1


def _with_events(frame: Frame, event: Event) -> Frame:
    return replace(frame, events=frame.events + (event,))
