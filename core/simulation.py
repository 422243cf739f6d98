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
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np
import shapely

from . import planner as pl
from .assess import Thresholds, Verdict
from .events import Event
from .metrics import MetricTable
from .observe import Observation, Observer, OcclusionConfig
from .planner import Decision, Reasons
from .route import ReferencePath, reference_path_for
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
    """

    ego: EgoParams = field(default_factory=EgoParams)
    planner: pl.PlannerConfig = field(default_factory=pl.PlannerConfig)
    perception: OcclusionConfig = field(default_factory=OcclusionConfig)
    thresholds: Thresholds = field(default_factory=Thresholds)
    occlusion: bool = True
    max_time: float | None = None
    desired_speed: float | None = None
    default_time_limit: float = 30.0

    def __post_init__(self) -> None:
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
    happened at this step (core.events); timings: ms per stage; intention: what the ego
    was about to do (straight on, turning left or right), which decides the blind spots
    searched.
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
    intention: Intention = Intention.STRAIGHT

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
    """A finished (or stopped) closed-loop run."""

    world: World
    config: SimConfig
    route: tuple[int, ...]
    reference: ReferencePath
    frames: tuple[Frame, ...]
    outcome: str
    collision_step: int | None = None
    collision_with: int | None = None
    final_ego: EgoState | None = None

    @property
    def goal_reached(self) -> bool:
        return self.outcome == "goal_reached"

    @property
    def collision(self) -> bool:
        return self.outcome == "collision"

    @property
    def min_velocity(self) -> float:
        return float(min(f.ego.v for f in self.frames)) if self.frames else float("nan")

    @property
    def time_to_goal(self) -> float | None:
        if not self.goal_reached or self.final_ego is None:
            return None
        return float(self.final_ego.time - self.world.problem.time)


class SimulationError(RuntimeError):
    """The closed loop cannot start or continue (message names the cause)."""


def obstacles_at(world: World, step: int) -> ObstacleSet:
    """Ground-truth obstacles present at a scenario time step."""
    ids, kind, static, st, ln, wd, fps = [], [], [], [], [], [], []
    for o in world.obstacles:
        s = o.state_at(step)
        if s is None:
            continue
        ids.append(o.id)
        kind.append(int(o.kind))
        static.append(o.static)
        st.append(s)
        ln.append(o.length)
        wd.append(o.width)
        fps.append(o.footprint_at(step))
    if not ids:
        return ObstacleSet.empty()
    st = np.array(st)
    return ObstacleSet(
        np.array(ids),
        np.array(kind),
        np.array(static),
        st[:, 0],
        st[:, 1],
        st[:, 2],
        st[:, 3],
        np.array(ln),
        np.array(wd),
        tuple(fps),
    )


def obstacle_predictions(
    world: World, ids: tuple[int, ...], step: int, t: np.ndarray
) -> PhantomPredictions:
    """The detected obstacles' future over the planning horizon, from the scenario's own
    trajectories (the planner's prediction of what it sees); a small fixed uncertainty."""
    if not ids:
        return PhantomPredictions.empty(t)
    T = t.shape[0]
    k = np.arange(T)
    rows = []
    for oid in ids:
        o = world.obstacle_by_id[oid]
        idx = np.clip(step - o.t0 + k, 0, o.states.shape[0] - 1)
        st = o.states[idx].copy()
        gone = (step - o.t0 + k) >= o.states.shape[0]
        if not o.static and o.states.shape[0] > 1:
            st[gone, :2] = np.nan
        rows.append(st)
    st = np.array(rows)
    P = len(ids)
    cov = np.zeros((P, T, 2, 2))
    cov[..., 0, 0] = cov[..., 1, 1] = 0.1**2
    length = np.array([world.obstacle_by_id[i].length for i in ids])
    width = np.array([world.obstacle_by_id[i].width for i in ids])
    return PhantomPredictions(
        t=t,
        agent=np.array(ids),
        spawn=np.full(P, -1),
        kind=np.array([int(world.obstacle_by_id[i].kind) for i in ids]),
        length=length,
        width=width,
        x=st[..., 0],
        y=st[..., 1],
        heading=st[..., 2],
        v=st[..., 3],
        cov=cov,
        occ_length=np.repeat(length[:, None], T, 1),
        occ_width=np.repeat(width[:, None], T, 1),
    )


def desired_speed(world: World, route: list[int], cfg: SimConfig) -> float:
    if cfg.desired_speed is not None:
        return cfg.desired_speed
    g = world.problem.goal
    if g.velocity is not None and np.isfinite(g.velocity[1]) and g.velocity[1] > 0:
        return float(min(g.velocity[1], cfg.ego.max_speed))
    limits = [
        world.road.lanelets[i].speed_limit for i in route if world.road.lanelets[i].speed_limit
    ]
    if limits:
        return float(min(min(limits), cfg.ego.max_speed))
    return float(min(max(world.problem.v, 10.0), cfg.ego.max_speed))


def _goal_reached(world: World, ego: EgoState, lanelet_ids: set[int]) -> bool:
    g = world.problem.goal
    if g.time is not None and ego.time < g.time[0] - 1e-9:
        return False
    if g.area is not None and not g.area.is_empty:
        return bool(g.area.contains(shapely.Point(ego.x, ego.y)))
    if lanelet_ids:
        return any(
            world.road.lanelets[i].polygon.contains(shapely.Point(ego.x, ego.y))
            for i in lanelet_ids
        )
    # Time-only goal: reached once its window opens.
    return g.time is not None


def time_limit(world: World, cfg: SimConfig) -> float:
    if cfg.max_time is not None:
        return float(cfg.max_time)
    g = world.problem.goal
    if g.time is not None and np.isfinite(g.time[1]):
        return float(g.time[1] - world.problem.time)
    return cfg.default_time_limit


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

    @staticmethod
    def for_world(
        world: World, route: list[int] | tuple[int, ...], cfg: SimConfig
    ) -> FrenetPlanner:
        """The planner of a run: the configured planner on the scenario's time step, at the
        desired speed of the scenario."""
        pcfg = cfg.planner
        if abs(pcfg.dt - world.dt) > 1e-9:
            pcfg = pl.replace_dt(pcfg, world.dt)
        pcfg = replace(pcfg, desired_speed=desired_speed(world, list(route), cfg))
        return FrenetPlanner(pcfg, cfg.ego, cfg.thresholds, cfg.occlusion)

    def __call__(self, sit: Situation) -> Decision:
        fs = pl.frenet_state(sit.reference, sit.ego, sit.kappa)
        check = None
        if self.occlusion:
            check = pl.OcclusionCheck(sit.phantoms, self.thresholds, self.ego)
        obstacles = sit.predict_obstacles(self.config.t)
        return pl.plan(sit.reference, fs, self.ego, self.config, obstacles, check).decision()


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
    route, ref = prepare(world, cfg)
    frames: list[Frame] = []
    it = steps(world, cfg, route, ref, planner)
    outcome, coll_step, coll_with, final = "time_limit", None, None, None
    try:
        while True:
            fr = next(it)
            frames.append(fr)
            if on_frame is not None:
                on_frame(fr)
            if should_stop is not None and should_stop():
                break
    except StopIteration as stop:
        outcome, coll_step, coll_with, final = stop.value
    return Run(world, cfg, tuple(route), ref, tuple(frames), outcome, coll_step, coll_with, final)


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


def observe(observer: Observer, ego: EgoState, seen: Perception, occlusion: bool) -> Observation:
    """Blind spots and phantoms for the ego pose, with only the detected obstacles as
    occluders (the ego knows nothing else); no phantoms when the occlusion module is off."""
    obs = observer.observe(ego, seen.detected, boundary=seen.boundary, shadows=seen.shadows)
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


def steps(
    world: World,
    cfg: SimConfig,
    route: list[int],
    ref: ReferencePath,
    planner: StepPlanner | None = None,
) -> Iterator[Frame]:
    """The closed loop as a generator of frames: perceive, observe, plan, advance and
    check for collisions, once per scenario time step. Its return value
    (StopIteration.value) is (outcome, collision_step, collision_with, final ego state)."""
    p = world.problem
    dt = world.dt
    planner = planner or FrenetPlanner.for_world(world, route, cfg)
    observer = Observer(world.road, ref, cfg.perception)
    goal_ids = set(world.problem.goal.lanelets)
    ego = EgoState(p.x, p.y, p.heading, p.v, 0.0, p.time)
    step0 = int(round(p.time / dt))
    t_end = p.time + time_limit(world, cfg)
    ever_detected: set[int] = set()
    kappa = 0.0  # the ego's path curvature, carried from the trajectory it follows
    k = 0
    gt = obstacles_at(world, step0)
    while True:
        t_step = time.perf_counter()
        events: list[Event] = []
        seen = perceive(observer, ego, gt)
        for oid in seen.detected.ids:
            if int(oid) not in ever_detected:
                ever_detected.add(int(oid))
                if k > 0:
                    events.append(Event.detected(world.obstacle_by_id[int(oid)].role, int(oid)))
        obs = observe(observer, ego, seen, cfg.occlusion)
        ids = tuple(int(i) for i in seen.detected.ids)
        now = step0 + k
        sit = Situation(
            step=k,
            ego=ego,
            kappa=kappa,
            reference=ref,
            route=tuple(route),
            detected=seen.detected,
            observation=obs,
            predict_obstacles=lambda t, ids=ids, now=now: obstacle_predictions(world, ids, now, t),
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
            intention=obs.intention,
        )
        nxt = advance(ego, dec.candidates, dec.chosen, dt)
        gt_next = obstacles_at(world, now + 1)
        hit = collision(gt_next, nxt, cfg.ego)
        if hit is not None:
            yield _with_events(frame, Event.collision(world.obstacle_by_id[hit].role, hit))
            return "collision", k + 1, hit, nxt
        if _goal_reached(world, nxt, goal_ids):
            yield _with_events(frame, Event.goal_reached())
            return "goal_reached", None, None, nxt
        if nxt.time > t_end + 1e-9:
            yield _with_events(frame, Event.time_limit())
            return "time_limit", None, None, nxt
        yield frame
        ego = nxt
        gt = gt_next
        kappa = float(dec.candidates.kappa[dec.chosen, 1])
        k += 1


def _with_events(frame: Frame, event: Event) -> Frame:
    return replace(frame, events=frame.events + (event,))
