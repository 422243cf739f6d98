"""The Frenet sampling planner, one room per part.

After the baseline planner of the paper ("Simulation Setup and Scenarios"): trajectories
are sampled in the Frenet frame of the reference path (Werling et al. 2010), checked for
kinematic feasibility, ranked by weighted costs, checked for collisions with the detected
obstacles' predicted motion and finally (optionally) judged by the occlusion module. The
chosen trajectory is the cheapest that passes every stage; if none does, a braking
trajectory is the fallback.

Rooms: `config` (PlannerConfig), `frenet` (Frenet states and the transformation),
`polynomials`, `sampling` (candidates, emergency stop), `checks` (feasibility, collisions
with detected obstacles), `costs`, `funnel` (`plan`, the one funnel the closed loop calls,
its fallback, and `Decision`, what the loop records of any planner).
"""

from .checks import (
    Feasibility,
    Reasons,
    collision_free,
    feasibility,
    obstacle_table,
)
from .config import PlannerConfig, replace_dt
from .costs import Costs, costs
from .frenet import FrenetState, frenet_state, frenet_to_cartesian
from .funnel import Choice, Decision, OcclusionCheck, Plan, choose, plan
from .polynomials import quartic_coeffs, quartic_end_distance, quintic_coeffs
from .sampling import Candidates, emergency_stop, sample

__all__ = [
    "Candidates",
    "Choice",
    "Costs",
    "Decision",
    "Feasibility",
    "FrenetState",
    "OcclusionCheck",
    "Plan",
    "PlannerConfig",
    "Reasons",
    "choose",
    "collision_free",
    "costs",
    "emergency_stop",
    "feasibility",
    "frenet_state",
    "frenet_to_cartesian",
    "obstacle_table",
    "plan",
    "quartic_coeffs",
    "quartic_end_distance",
    "quintic_coeffs",
    "replace_dt",
    "sample",
]
