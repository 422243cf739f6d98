"""02 - a planner that is not occluscope's, driving a bundled scenario closed loop.

The planner below samples its own candidates (constant-deceleration or -acceleration
speed profiles along the reference path), rejects those that touch a detected obstacle's
predicted motion, asks the occlusion module which are safe against the phantoms (the
metrics of `core.metrics`, judged by `core.assess`), and picks the fastest safe one. It
plugs into the simulation through the `planner` hook of `simulate`: a function of the
`Situation` (what the ego knows at this step) that returns a `Decision`.

It is deliberately simple: no lateral motion and nothing beyond its 3 s horizon, so in
left-turn-truck it stops inside the intersection where the oncoming truck's path crosses
and is hit there, which occluscope's own planner (the default of `simulate`) avoids.

Run: python examples/02_bring_your_own_planner.py [SCENARIO] [RISK_MAX]
"""

import sys

import numpy as np

from occluscope import scenarios
from occluscope.core.assess import Thresholds, judge
from occluscope.core.commonroad import load_world
from occluscope.core.metrics import evaluate
from occluscope.core.planner import Decision
from occluscope.core.simulation import SimConfig, Situation, simulate
from occluscope.core.types import EgoParams, TrajectoryBatch


class SpeedProfilePlanner:
    """Candidates: constant accelerations from full braking to gentle acceleration, along
    the reference path (no lateral motion), on a 3 s horizon of the scenario's dt."""

    def __init__(self, dt: float, limits: Thresholds, desired_speed: float = 8.0) -> None:
        self.t = np.arange(31) * dt
        self.limits = limits
        self.desired_speed = desired_speed
        self.accels = np.linspace(-EgoParams().max_decel, 2.0, 15)

    def candidates(self, sit: Situation) -> TrajectoryBatch:
        s0, _, _ = sit.reference.to_frenet(sit.ego.xy)
        v0, t, a = sit.ego.v, self.t[None, :], self.accels[:, None]
        # accelerate up to the desired speed, brake down to standstill, then hold
        v_end = np.where(a > 0, max(self.desired_speed, v0), 0.0)
        t_hold = np.where(a != 0, (v_end - v0) / np.where(a != 0, a, 1.0), np.inf)
        tt = np.minimum(t, np.maximum(t_hold, 0.0))
        v = v0 + a * tt
        s = float(s0) + v0 * tt + 0.5 * a * tt**2 + v * (t - tt)
        x, y, heading, kappa, _ = sit.reference.sample(s)
        acc = np.where(t < t_hold, a, 0.0) * np.ones_like(s)
        return TrajectoryBatch(t=self.t, x=x, y=y, heading=heading, v=v, a=acc, kappa=kappa)

    def __call__(self, sit: Situation) -> Decision:
        traj = self.candidates(sit)
        ego = sit.config.ego
        # 1. collisions with what the sensor sees (their predicted motion on our grid)
        known = sit.predict_obstacles(self.t)
        free = np.isposinf(evaluate(traj, known, ego, ["ttc"]).column("ttc"))
        # 2. the occlusion module: every metric against the phantoms, judged
        table = evaluate(traj, sit.phantoms, ego)
        verdict = judge(table, self.limits)
        ok = free & verdict.valid
        cost = np.abs(traj.v[:, -1] - self.desired_speed)
        if ok.any():
            chosen, fallback = int(np.flatnonzero(ok)[np.argmin(cost[ok])]), False
        else:  # nothing is safe: brake as hard as the car can
            chosen, fallback = 0, True
        return Decision(
            candidates=traj,
            chosen=chosen,
            collision_free=free,
            valid=verdict.valid,
            cost=cost,
            metrics=table,
            verdict=verdict,
            fallback=fallback,
        )


def main(argv: list[str]) -> int:
    name = argv[0] if argv else "left-turn-cyclist-clear"
    limits = Thresholds(risk=float(argv[1]) if len(argv) > 1 else 0.01)
    world = load_world(scenarios.path_of(name) if name in scenarios.names() else name)
    planner = SpeedProfilePlanner(world.dt, limits)
    run = simulate(world, SimConfig(thresholds=limits), planner=planner)
    fallbacks = sum(f.fallback for f in run.frames)
    print(f"{name}: {run.outcome} after {len(run.frames)} steps, ", end="")
    print(f"min speed {run.min_velocity:.2f} m/s, {fallbacks} braking steps")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
