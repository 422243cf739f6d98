"""The closed loop: perceive, observe blind spots, plan, assess, move one dt.

`simulate(world, config)` yields one `Frame` per step; a `Run` is the world, the config
and the frames with the outcome. Frames are the single source for the browser view, the
recordings and the JSON output. Nothing here knows about drawing.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np
import shapely

from . import planner as pl
from .assess import Thresholds, Verdict, judge
from .events import Event
from .metrics import MetricTable, evaluate, metric_names
from .observe import Observer, OcclusionConfig
from .route import ReferencePath, reference_path_for
from .sensor import Visibility
from .shapes import rectangle
from .spawn import SpawnPoints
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
    happened at this step (core.events); timings: ms per stage.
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


def simulate(
    world: World,
    cfg: SimConfig | None = None,
    on_frame: Callable[[Frame], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> Run:
    """Run the closed loop to its end. `on_frame` sees each frame as it is produced;
    `should_stop` is polled each step (a stopped run ends with outcome time_limit)."""
    cfg = cfg or SimConfig()
    route, ref = prepare(world, cfg)
    frames: list[Frame] = []
    it = steps(world, cfg, route, ref)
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


def steps(world: World, cfg: SimConfig, route: list[int], ref: ReferencePath) -> Iterator[Frame]:
    """The closed loop as a generator of frames; its return value (StopIteration.value)
    is (outcome, collision_step, collision_with, final ego state)."""
    p = world.problem
    dt = world.dt
    pcfg = cfg.planner
    if abs(pcfg.dt - dt) > 1e-9:
        pcfg = pl.replace_dt(pcfg, dt)
    vdes = desired_speed(world, route, cfg)
    pcfg = replace(pcfg, desired_speed=vdes)
    observer = Observer(world.road, ref, cfg.perception)
    names = tuple(metric_names())
    goal_ids = set(world.problem.goal.lanelets)
    ego = EgoState(p.x, p.y, p.heading, p.v, 0.0, p.time)
    step0 = int(round(p.time / dt))
    t_end = p.time + time_limit(world, cfg)
    ever_detected: set[int] = set()
    kappa = 0.0  # the ego's path curvature, carried from the trajectory it follows
    k = 0
    gt = obstacles_at(world, step0)
    while True:
        timings: dict[str, float] = {}
        events: list[Event] = []
        t_step = time.perf_counter()
        # Perceive: which ground-truth obstacles does the sensor see?
        t0 = time.perf_counter()
        shadows_gt, bview, mask = observer.detect(ego, gt)
        detected = gt.subset(mask)
        timings["perceive"] = (time.perf_counter() - t0) * 1e3
        for oid in detected.ids:
            if int(oid) not in ever_detected:
                ever_detected.add(int(oid))
                o = world.obstacle_by_id[int(oid)]
                if k > 0:
                    events.append(Event.detected(o.role, int(oid)))
        # Observe blind spots and phantoms (the ego knows only what it detected); the
        # detected obstacles' shadows are those of the ground-truth pass.
        obs = observer.observe(ego, detected, boundary=bview, shadows=shadows_gt)
        timings.update(obs.timings)
        preds = obs.predictions if cfg.occlusion else PhantomPredictions.empty(obs.predictions.t)
        # Plan.
        t0 = time.perf_counter()
        fs = pl.frenet_state(ref, ego, kappa)
        cand = pl.sample(ref, fs, pcfg)
        traj = cand.traj
        feas = pl.feasibility(cand, cfg.ego, pcfg)
        obst_pred = obstacle_predictions(
            world, tuple(int(i) for i in detected.ids), step0 + k, traj.t
        )
        # Known obstacles matter only for feasible candidates (the funnel's next stage).
        rows = np.flatnonzero(feas.ok)
        known = pl.obstacle_table(traj.take(rows), obst_pred, cfg.ego)
        known = known.expand(rows, traj.n) if known is not None else None
        costs = pl.costs(cand, pcfg, obst_pred, cfg.ego, table=known)
        free = pl.collision_free(cand, obst_pred, cfg.ego, table=known)
        timings["planning"] = (time.perf_counter() - t0) * 1e3
        # Assess against the phantoms.
        table: MetricTable | None = None
        verdict: Verdict | None = None
        valid = np.ones(traj.n, dtype=bool)
        if cfg.occlusion:
            t0 = time.perf_counter()
            table = _assess_funnel(traj, preds, cfg, names, feas.ok & free)
            timings["metrics"] = (time.perf_counter() - t0) * 1e3
            t0 = time.perf_counter()
            verdict = judge(table, cfg.thresholds)
            valid = verdict.valid
            timings["assessment"] = (time.perf_counter() - t0) * 1e3
        choice = pl.choose(
            feas.ok, costs.total, free, valid if cfg.occlusion else None, end_speed=cand.v_end
        )
        emergency = False
        chosen = int(choice.index)
        if chosen < 0:
            stop = pl.emergency_stop(ref, fs, pcfg, cfg.ego)
            traj = _concat(traj, stop)
            chosen = traj.n - 1
            emergency = True
            feas_ok = np.concatenate([feas.ok, [True]])
            free = np.concatenate([free, [True]])
            valid = np.concatenate([valid, [False]])
            cost_total = np.concatenate([costs.total, [np.nan]])
            if table is not None:
                table = _assess_funnel(traj, preds, cfg, names, feas_ok & free)
                verdict = judge(table, cfg.thresholds)
            reasons = _reasons(feas, ("emergency stop",))
        else:
            feas_ok = feas.ok
            cost_total = costs.total
            reasons = _reasons(feas)
        if choice.fallback or emergency:
            events.append(Event.fallback())
        timings["step"] = (time.perf_counter() - t_step) * 1e3
        frame = Frame(
            step=k,
            time=ego.time,
            ego=ego,
            ego_s=obs.ego_s,
            ego_d=obs.ego_d,
            obstacles=gt,
            detected=tuple(int(i) for i in detected.ids),
            visibility=obs.visibility,
            spawn=obs.spawn,
            predictions=preds,
            candidates=traj,
            feasible=feas_ok,
            collision_free=free,
            valid=valid,
            infeasible_reason=reasons,
            cost=cost_total,
            metrics=table,
            verdict=verdict,
            chosen=chosen,
            fallback=bool(choice.fallback or emergency),
            emergency=emergency,
            events=tuple(events),
            timings=timings,
        )
        # Move one dt along the chosen trajectory.
        nxt = EgoState(
            float(traj.x[chosen, 1]),
            float(traj.y[chosen, 1]),
            float(traj.heading[chosen, 1]),
            max(float(traj.v[chosen, 1]), 0.0),
            float(traj.a[chosen, 1]),
            ego.time + dt,
        )
        # Collisions against ground truth at the new time.
        gt_next = obstacles_at(world, step0 + k + 1)
        fp = rectangle(nxt.x, nxt.y, nxt.heading, cfg.ego.length, cfg.ego.width)
        hit = None
        if gt_next.n:
            inter = shapely.intersects(np.array(gt_next.footprints, dtype=object), fp)
            if np.any(inter):
                hit = int(gt_next.ids[np.flatnonzero(inter)[0]])
        if hit is not None:
            role = world.obstacle_by_id[hit].role
            frame = _with_events(frame, Event.collision(role, hit))
            yield frame
            return "collision", k + 1, hit, nxt
        if _goal_reached(world, nxt, goal_ids):
            frame = _with_events(frame, Event.goal_reached())
            yield frame
            return "goal_reached", None, None, nxt
        if nxt.time > t_end + 1e-9:
            frame = _with_events(frame, Event.time_limit())
            yield frame
            return "time_limit", None, None, nxt
        yield frame
        ego = nxt
        gt = gt_next
        kappa = float(traj.kappa[chosen, 1])
        k += 1


def _assess_funnel(
    traj: TrajectoryBatch,
    preds: PhantomPredictions,
    cfg: SimConfig,
    names: tuple[str, ...],
    usable: np.ndarray,
) -> MetricTable:
    """The occlusion metrics inside the evaluation funnel: only for feasible,
    collision-free candidates (the others are rejected already); their rows are
    undefined."""
    rows = np.flatnonzero(usable)
    return evaluate(traj.take(rows), preds, cfg.ego, names).expand(rows, traj.n)


def _with_events(frame: Frame, event: Event) -> Frame:
    return replace(frame, events=frame.events + (event,))


@dataclass(frozen=True)
class Reasons:
    """Why each candidate is infeasible, looked up on demand: checks maps a feasibility
    check name to its (N,) pass mask; extra names candidates appended after sampling
    (the emergency stop). `reasons[i]` is a comma-separated text ("" when feasible)."""

    checks: dict[str, np.ndarray]
    n: int
    extra: tuple[str, ...] = ()

    def __len__(self) -> int:
        return self.n + len(self.extra)

    def __getitem__(self, i: int) -> str:
        if i >= self.n:
            return self.extra[i - self.n]
        return ", ".join(name for name, ok in self.checks.items() if not ok[i])


def _reasons(feas, extra: tuple[str, ...] = ()) -> Reasons:
    checks = {name: getattr(feas, name) for name in feas.check_names}
    return Reasons(checks, len(feas.ok), extra)


def _concat(a: TrajectoryBatch, b: TrajectoryBatch) -> TrajectoryBatch:
    def cat(x, y):
        if x is None or y is None:
            return None
        return np.concatenate([x, y])

    return TrajectoryBatch(
        t=a.t,
        x=cat(a.x, b.x),
        y=cat(a.y, b.y),
        heading=cat(a.heading, b.heading),
        v=cat(a.v, b.v),
        a=cat(a.a, b.a),
        kappa=cat(a.kappa, b.kappa),
        s=cat(a.s, b.s),
        d=cat(a.d, b.d),
    )
