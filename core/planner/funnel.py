"""The evaluation funnel and its fallback: the one planning call that the closed loop
makes and that a planner author can make too.

    plan(ref, state, ego, cfg, obstacles, occlusion) -> Plan

Sample -> feasible -> ranked by cost -> collision-free with the detected obstacles ->
valid against the occlusion limits (`OcclusionCheck`: the metrics of core.metrics against
the phantom predictions, judged by core.assess) -> the cheapest candidate that passes every
stage. If none does, a braking fallback (the feasible, collision-free candidate with the
lowest end speed); if there is none either, an emergency stop is appended. The occlusion
metrics are evaluated only for feasible, collision-free candidates (the funnel's earlier
stages reject the others); their rows are undefined.

`Plan.decision()` is what the closed loop records of a planning step (`Decision`); a
planner that is not occluscope's returns a `Decision` of its own.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..assess import Thresholds, Verdict, judge, violation
from ..conflict import REST_SPEED, ConflictZones
from ..metrics import MetricTable, evaluate, metric_names
from ..route import ReferencePath
from ..types import EgoParams, EgoState, PhantomPredictions, TrajectoryBatch
from .checks import Feasibility, Reasons, collision_free, feasibility, obstacle_table
from .config import PlannerConfig
from .costs import Costs, costs
from .frenet import FrenetState, frenet_state
from .sampling import (
    Candidates,
    emergency_stop,
    sample,
    stop_before_zones,
    stop_candidates,
    stop_point,
)


@dataclass(frozen=True, eq=False)
class Choice:
    """Outcome of the funnel.

    index: chosen candidate, or -1 when an emergency stop is needed (emergency=True);
    fallback: no candidate passed every stage; kind: which fallback was taken (None,
    "braking", "latest_contact", "emergency_stop"); rank: (N,) position of each candidate
    in the cost order among the feasible ones (0 = cheapest), -1 for infeasible ones;
    reason: one line for the log and the UI.
    """

    index: int
    fallback: bool
    rank: np.ndarray = field(repr=False)
    reason: str
    emergency: bool = False
    kind: str | None = None

    @property
    def order(self) -> np.ndarray:
        """Feasible candidate indices, cheapest first."""
        feas = np.flatnonzero(self.rank >= 0)
        return feas[np.argsort(self.rank[feas])]


def choose(
    feasible: np.ndarray,
    cost: np.ndarray,
    collision_free: np.ndarray,
    valid: np.ndarray | None = None,
    end_speed: np.ndarray | None = None,
) -> Choice:
    """The evaluation funnel: feasible -> ranked by cost -> collision-free -> valid.

    valid None means the occlusion module is off. If nothing passes, the braking
    fallback is the feasible, collision-free candidate with the lowest `end_speed` (ties
    by cost; without end_speed simply the cheapest of them); if there is none, index is
    -1 and emergency is True: the caller appends `emergency_stop(...)`.
    """
    feasible = np.asarray(feasible, dtype=bool)
    n = feasible.shape[0]
    free = np.asarray(collision_free, dtype=bool)
    cost = np.asarray(cost, dtype=float)
    if cost.shape != (n,) or free.shape != (n,):
        raise ValueError(f"choose: feasible, cost and collision_free must all be ({n},)")
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != (n,):
            raise ValueError(f"choose: valid must be ({n},), got {valid.shape}")
    cost = np.where(np.isfinite(cost), cost, np.inf)
    feas_idx = np.flatnonzero(feasible)
    order = feas_idx[np.argsort(cost[feas_idx], kind="stable")]
    rank = np.full(n, -1, dtype=np.int64)
    rank[order] = np.arange(order.size)
    passed = free[order] if valid is None else free[order] & valid[order]
    stage = "collision-free" if valid is None else "valid"
    if np.any(passed):
        i = int(order[np.argmax(passed)])
        return Choice(
            i, False, rank, f"cheapest {stage} candidate (rank {rank[i]} of {order.size} feasible)"
        )
    brake = order[free[order]]
    if brake.size:
        if end_speed is not None:
            es = np.asarray(end_speed, dtype=float)[brake]
            i = int(brake[np.lexsort((rank[brake], es))[0]])
            how = f"lowest end speed {float(np.asarray(end_speed)[i]):.2f} m/s"
        else:
            i = int(brake[0])
            how = "cheapest"
        why = "no feasible candidate" if order.size == 0 else f"no {stage} candidate"
        return Choice(
            i, True, rank, f"{why}: braking fallback ({how}, rank {rank[i]})", kind="braking"
        )
    why = "no feasible candidate" if order.size == 0 else "no feasible collision-free candidate"
    return Choice(-1, True, rank, f"{why}: emergency stop", emergency=True, kind="emergency_stop")


def latest_contact(
    feasible: np.ndarray, ttc: np.ndarray, mean_speed: np.ndarray, cost: np.ndarray
) -> int:
    """When every candidate would touch a detected obstacle: the feasible one whose first
    contact comes latest (ties: the slower over the horizon, then the cheaper), -1 if none
    is feasible. Against traffic from behind that is the one that keeps ahead of it, not
    a stop in its path."""
    idx = np.flatnonzero(feasible)
    if idx.size == 0:
        return -1
    t = np.where(np.isnan(ttc[idx]), -np.inf, ttc[idx])
    c = np.where(np.isfinite(cost[idx]), cost[idx], np.inf)
    return int(idx[np.lexsort((c, np.round(mean_speed[idx], 6), -t))[0]])


@dataclass(frozen=True)
class OcclusionCheck:
    """The occlusion module's stage of the funnel: the metrics `names` (default: all) of
    the usable candidates against the phantom predictions, judged against thresholds."""

    predictions: PhantomPredictions
    thresholds: Thresholds
    ego: EgoParams
    names: tuple[str, ...] = field(default_factory=metric_names)

    def __call__(
        self, traj: TrajectoryBatch, usable: np.ndarray
    ) -> tuple[MetricTable, Verdict, dict[str, float]]:
        """(metric table over all N candidates, its verdict, timings in ms: metrics,
        assessment); rows that are not usable are undefined."""
        t0 = time.perf_counter()
        rows = np.flatnonzero(usable)
        table = evaluate(traj.take(rows), self.predictions, self.ego, self.names).expand(
            rows, traj.n
        )
        t1 = time.perf_counter()
        verdict = judge(table, self.thresholds)
        t2 = time.perf_counter()
        return table, verdict, {"metrics": (t1 - t0) * 1e3, "assessment": (t2 - t1) * 1e3}


Occlusion = Callable[[TrajectoryBatch, np.ndarray], tuple[MetricTable, Verdict, dict[str, float]]]


@dataclass(frozen=True, eq=False)
class Decision:
    """What the closed loop records of one planning step, whoever planned it.

    candidates: (N, T) every trajectory considered (an emergency stop included, last);
    chosen: index of the trajectory the ego follows; feasible, collision_free, valid:
    (N,) masks (valid all True when no occlusion limits apply); cost: (N,) (NaN where
    not ranked); metrics / verdict: the occlusion module's table and verdict, None when
    it is off; fallback: no candidate passed every stage; emergency: the chosen one is
    an appended emergency stop; reasons: why each candidate is infeasible; timings: ms
    per stage (planning, metrics, assessment); fallback_kind, fallback_reason: which
    fallback was taken and why (None / "" without one); zones: the conflict zones the
    planner kept out of (where it must not come to rest), if it used any.
    """

    candidates: TrajectoryBatch
    chosen: int
    feasible: np.ndarray | None = None
    collision_free: np.ndarray | None = None
    valid: np.ndarray | None = None
    cost: np.ndarray | None = None
    metrics: MetricTable | None = None
    verdict: Verdict | None = None
    fallback: bool = False
    emergency: bool = False
    reasons: Reasons | None = None
    timings: dict[str, float] = field(default_factory=dict)
    fallback_kind: str | None = None
    fallback_reason: str = ""
    zones: ConflictZones | None = None

    def __post_init__(self) -> None:
        n = self.candidates.n
        if not 0 <= int(self.chosen) < n:
            raise ValueError(f"decision: chosen index {self.chosen} outside 0..{n - 1}")
        object.__setattr__(self, "chosen", int(self.chosen))
        for name, fill in (("feasible", True), ("collision_free", True), ("valid", True)):
            v = getattr(self, name)
            a = np.full(n, fill) if v is None else np.asarray(v, dtype=bool)
            if a.shape != (n,):
                raise ValueError(f"decision: {name} must be ({n},), got {a.shape}")
            object.__setattr__(self, name, a)
        c = np.zeros(n) if self.cost is None else np.asarray(self.cost, dtype=float)
        if c.shape != (n,):
            raise ValueError(f"decision: cost must be ({n},), got {c.shape}")
        object.__setattr__(self, "cost", c)
        if self.metrics is not None and self.metrics.n != n:
            raise ValueError(f"decision: metrics have {self.metrics.n} rows, expected {n}")
        if self.reasons is None:
            object.__setattr__(self, "reasons", Reasons.none(n))


@dataclass(frozen=True, eq=False)
class Plan:
    """Everything one planning call produced.

    metrics / verdict: over `batch` (the emergency stop's row included when there is
    one); None when no occlusion check was given. timings: ms per stage (planning, metrics,
    assessment, total).
    """

    state: FrenetState
    candidates: Candidates
    feasibility: Feasibility
    costs: Costs
    collision_free: np.ndarray
    metrics: MetricTable | None
    verdict: Verdict | None
    choice: Choice
    emergency: TrajectoryBatch | None
    timings: dict[str, float]
    zones: ConflictZones | None = None

    @property
    def batch(self) -> TrajectoryBatch:
        """All candidates, with the emergency stop appended as the last one if needed."""
        tr = self.candidates.traj
        return tr if self.emergency is None else TrajectoryBatch.concat([tr, self.emergency])

    @property
    def chosen_index(self) -> int:
        """Index of the chosen trajectory in `batch`."""
        return self.candidates.n if self.choice.emergency else self.choice.index

    @property
    def trajectory(self) -> TrajectoryBatch:
        """The chosen trajectory as a batch of one."""
        return self.batch.take([self.chosen_index])

    @property
    def valid(self) -> np.ndarray | None:
        """(N,) occlusion-valid candidates of `batch` (the emergency stop never is), None
        without an occlusion check."""
        if self.verdict is None:
            return None
        valid = np.array(self.verdict.valid, dtype=bool)
        if self.emergency is not None:
            valid[-1] = False
        return valid

    def decision(self) -> Decision:
        extra = self.emergency is not None
        n = self.candidates.n
        valid = self.valid if self.valid is not None else np.ones(n + extra, dtype=bool)
        return Decision(
            candidates=self.batch,
            chosen=self.chosen_index,
            feasible=np.concatenate([self.feasibility.ok, [True]])
            if extra
            else self.feasibility.ok,
            collision_free=(
                np.concatenate([self.collision_free, [True]]) if extra else self.collision_free
            ),
            valid=valid,
            cost=np.concatenate([self.costs.total, [np.nan]]) if extra else self.costs.total,
            metrics=self.metrics,
            verdict=self.verdict,
            fallback=bool(self.choice.fallback or self.choice.emergency),
            emergency=bool(self.choice.emergency),
            reasons=self.feasibility.reasons(("emergency stop",) if extra else ()),
            timings={k: v for k, v in self.timings.items() if k != "total"},
            fallback_kind=self.choice.kind,
            fallback_reason=self.choice.reason if self.choice.fallback else "",
            zones=self.zones,
        )


def plan(
    ref: ReferencePath,
    state: FrenetState | EgoState,
    ego: EgoParams,
    cfg: PlannerConfig | None = None,
    obstacles: PhantomPredictions | None = None,
    occlusion: Occlusion | None = None,
    zones: ConflictZones | None = None,
    lateral: np.ndarray | None = None,
) -> Plan:
    """Sample -> feasibility -> costs and collision check against the detected obstacles'
    predictions (`obstacles`, on the planner's grid) -> occlusion check -> choice.

    state: Frenet state, or a Cartesian one (converted with zero path curvature).
    occlusion: an `OcclusionCheck` (or any callable of the same shape), None = the
    occlusion module is off. zones: where the ego must not come to rest; a candidate
    that ends standing in one counts as colliding. lateral: end offsets to sample instead
    of the configured ones (see `sample`). Candidates that stop in front of the nearest
    obstacle ahead and in front of the first conflict zone ahead are added at any speed.
    When every feasible candidate would touch a detected obstacle, the one whose contact
    comes latest is taken (against traffic from behind, keeping ahead of it), or the
    emergency stop if it does better.
    """
    cfg = cfg or PlannerConfig()
    if isinstance(state, EgoState):
        state = frenet_state(ref, state)
    t_all = t0 = time.perf_counter()
    cand = sample(ref, state, cfg, lateral)
    stops = {stop_point(ref, state, obstacles, ego), stop_before_zones(ref, state, zones, ego)}
    for s_stop in sorted(x for x in stops if x is not None):
        extra = stop_candidates(ref, state, cfg, s_stop, np.unique([state.d, 0.0]), ego.max_decel)
        if extra is not None:
            cand = Candidates.concat([cand, extra])
    traj = cand.traj
    feas = feasibility(cand, ego, cfg)
    # Known obstacles matter only for feasible candidates (the funnel's next stage).
    rows = np.flatnonzero(feas.ok)
    known = obstacle_table(traj.take(rows), obstacles, ego)
    known = known.expand(rows, traj.n) if known is not None else None
    cst = costs(cand, cfg, obstacles, ego, table=known)
    free = collision_free(cand, obstacles, ego, table=known)
    free &= ~rests_in(zones, traj, ego, free)
    timings = {"planning": (time.perf_counter() - t0) * 1e3}
    table = verdict = None
    if occlusion is not None:
        table, verdict, tm = occlusion(traj, feas.ok & free)
        timings.update(tm)
    choice = choose(
        feas.ok, cst.total, free, None if verdict is None else verdict.valid, end_speed=cand.v_end
    )
    stop = None
    if choice.fallback and not choice.emergency and occlusion is not None:
        stop = emergency_stop(ref, state, cfg, ego)
        choice, table, verdict = _least_violation(
            choice, traj, feas.ok & free, cst.total, stop, obstacles, zones, ego, occlusion
        )
        if not choice.emergency:
            stop = None
    elif choice.emergency:
        stop = emergency_stop(ref, state, cfg, ego)
        choice = _least_bad(choice, traj.v, feas, cst, known, stop, obstacles, ego)
        if not choice.emergency:
            stop = None
        elif occlusion is not None:
            # the stop is judged too, so that the frame explains it like any candidate
            batch = TrajectoryBatch.concat([traj, stop])
            table, verdict, _ = occlusion(batch, np.concatenate([feas.ok & free, [True]]))
    timings["total"] = (time.perf_counter() - t_all) * 1e3
    return Plan(state, cand, feas, cst, free, table, verdict, choice, stop, timings, zones)


def rests_in(
    zones: ConflictZones | None, traj: TrajectoryBatch, ego: EgoParams, rows: np.ndarray
) -> np.ndarray:
    """(N,) candidates (among `rows`, a mask) that end standing inside a conflict zone."""
    out = np.zeros(traj.n, dtype=bool)
    if zones is None or zones.n == 0:
        return out
    i = np.flatnonzero(rows & (traj.v[:, -1] <= REST_SPEED))
    if i.size:
        out[i] = zones.hits(traj.x[i, -1], traj.y[i, -1], traj.heading[i, -1], ego)
    return out


def _least_violation(
    choice: Choice,
    traj: TrajectoryBatch,
    usable: np.ndarray,
    cost: np.ndarray,
    stop: TrajectoryBatch,
    obstacles: PhantomPredictions | None,
    zones: ConflictZones | None,
    ego: EgoParams,
    occlusion: Occlusion,
) -> tuple[Choice, MetricTable, Verdict]:
    """Some candidates are feasible and collision-free but none passes the occlusion
    limits: the one that fails them least (`core.assess.violation`: the largest
    normalised excess over the enabled limits); ties go to the lower end speed, then the
    cheaper. The stop at full deceleration is taken instead when it violates strictly less
    and is collision-free without coming to rest in a conflict zone. Returns the choice
    and the table and verdict over the candidates (and the stop, when it is chosen)."""
    n = traj.n
    stop_free = bool(collision_free(stop, obstacles, ego)[0])
    stop_free &= not bool(rests_in(zones, stop, ego, np.ones(1, bool))[0])
    batch = TrajectoryBatch.concat([traj, stop])
    table, verdict, _ = occlusion(batch, np.concatenate([usable, [stop_free]]))
    measure = violation(table, verdict.thresholds)
    idx = np.flatnonzero(usable)
    v_end = traj.v[:, -1]
    c = np.where(np.isfinite(cost), cost, np.inf)
    i = int(idx[np.lexsort((c[idx], np.round(v_end[idx], 6), measure[idx]))[0]])
    if stop_free and measure[n] < measure[i] - 1e-9:  # full braking only if it is better
        i = n
    how = f"largest normalised excess {measure[i]:.3g}"
    if i == n:
        reason = f"no valid candidate: braking at full deceleration violates least ({how})"
        return (
            Choice(-1, True, choice.rank, reason, emergency=True, kind="full_brake"),
            table,
            verdict,
        )
    reason = (
        f"no valid candidate: the one that violates the limits least ({how}, rank {choice.rank[i]})"
    )
    return (
        Choice(i, True, choice.rank, reason, kind="least_violation"),
        table.take(np.arange(n)),
        verdict.take(np.arange(n)),
    )


def _least_bad(
    choice: Choice,
    v: np.ndarray,
    feas: Feasibility,
    cst: Costs,
    known: MetricTable | None,
    stop: TrajectoryBatch,
    obstacles: PhantomPredictions | None,
    ego: EgoParams,
) -> Choice:
    """Nothing feasible is collision-free: the latest contact among the feasible candidates
    and the emergency stop (which stands where it stops)."""
    if known is None or obstacles is None or obstacles.n == 0:
        return choice
    n = feas.ok.shape[0]
    stop_ttc = float(obstacle_table(stop, obstacles, ego).column("ttc")[0])
    ttc = np.concatenate([known.column("ttc"), [stop_ttc]])
    ok = np.concatenate([feas.ok, [True]])
    cost = np.concatenate([cst.total, [np.inf]])
    speed = np.concatenate([v.mean(axis=1), stop.v.mean(axis=1)])
    i = latest_contact(ok, ttc, speed, cost)
    if i == n or i < 0:
        return choice
    how = "no contact" if np.isposinf(ttc[i]) else f"first contact at {ttc[i]:.1f} s"
    return Choice(
        i,
        True,
        choice.rank,
        f"no feasible collision-free candidate: latest contact ({how}; emergency stop: "
        f"{'none' if np.isposinf(stop_ttc) else f'{stop_ttc:.1f} s'})",
        kind="latest_contact",
    )
