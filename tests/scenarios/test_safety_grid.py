"""Fail-safe closed loop on the bundled scenarios: a stricter limit never makes the ego less
safe, no clear variant collides under any limit, and the ego is never hit while standing
where a road user it knew of was predicted to pass.

One test per scenario runs the baseline and a grid of three values per metric family
(maxima risk, harm, cp, btn; minima dce, ttc), loosest first. These are behaviour tests of
the whole method, run in CI.
"""

from __future__ import annotations

import pytest

from occluscope import scenarios
from occluscope.app.common import load_scenario
from occluscope.core.assess import Thresholds
from occluscope.core.simulation import SimConfig, simulate

# loosest first: each next value is stricter
GRID: dict[str, tuple[float, ...]] = {
    "risk": (0.1, 0.03, 0.01),
    "harm": (0.5, 0.2, 0.1),
    "cp": (0.5, 0.2, 0.05),
    "btn": (0.5, 0.3, 0.1),
    "dce": (0.5, 1.0, 2.0),
    "ttc": (0.5, 1.0, 2.0),
}
HIDDEN = [n for n in scenarios.names() if not n.endswith("-clear")]
CLEAR = [n for n in scenarios.names() if n.endswith("-clear")]
STANDING = 0.1  # m/s


def grid_runs(name: str):
    world = load_scenario(name)
    runs = {"baseline": simulate(world, SimConfig(occlusion=False))}
    for metric, values in GRID.items():
        for v in values:
            runs[(metric, v)] = simulate(world, SimConfig(thresholds=Thresholds(**{metric: v})))
    return runs


def describe(runs) -> str:
    return "; ".join(
        f"{k if isinstance(k, str) else f'{k[0]}={k[1]:g}'}: {r.outcome}"
        + (f" ({r.collision_kind})" if r.collision else "")
        for k, r in runs.items()
    )


def never_hit_standing_in_a_zone(runs) -> None:
    for key, r in runs.items():
        if r.collision and r.final_ego is not None and r.final_ego.v <= STANDING:
            assert r.collision_kind == "hit_while_stopped_outside", (key, r.collision_kind)


@pytest.mark.slow
@pytest.mark.parametrize("name", HIDDEN)
def test_a_stricter_limit_never_makes_the_ego_less_safe(name: str) -> None:
    runs = grid_runs(name)
    assert runs["baseline"].collision and runs["baseline"].collision_with == 201, describe(runs)
    for metric, values in GRID.items():
        hit = [runs[(metric, v)].collision for v in values]
        safe_from = next((i for i, h in enumerate(hit) if not h), None)
        if safe_from is not None:
            assert not any(hit[safe_from:]), f"{metric}: {describe(runs)}"
    # the paper's R_max avoids the collision
    assert not runs[("risk", 0.01)].collision, describe(runs)
    never_hit_standing_in_a_zone(runs)


@pytest.mark.slow
@pytest.mark.parametrize("name", CLEAR)
def test_no_clear_variant_collides_under_any_limit(name: str) -> None:
    runs = grid_runs(name)
    assert not any(r.collision for r in runs.values()), describe(runs)
    base, strict = runs["baseline"], runs[("risk", 0.01)]
    assert base.goal_reached, describe(runs)
    # with the paper's R_max the ego still reaches the goal, at a price in time
    assert strict.goal_reached, describe(runs)
    assert strict.time_to_goal >= base.time_to_goal - 0.05
    never_hit_standing_in_a_zone(runs)
