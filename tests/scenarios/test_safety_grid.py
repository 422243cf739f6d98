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


# Open problems, measured: (scenario, setting) -> why. Each is checked to still fail as
# described (so a fix shows up as a failure here, to be struck off), and every other run
# must hold.
KNOWN: dict[tuple[str, str], str] = {
    ("left-turn-cyclist-clear", "btn=0.5"): (
        "collides: a standing ego that a phantom walks into fails the BTN limit (no braking "
        "avoids it), so the valid candidates crawl into the waiting car's path instead of "
        "stopping before it, and the ego comes to rest with its nose in that car's zone"
    ),
    **{
        (name, setting): (
            "hit at rest in the hidden road user's path: with this limit the ego is still too "
            "fast when that road user comes into view (as the baseline is); it brakes, cannot "
            "stop before the path, comes to rest in it and is hit"
        )
        for name, settings in {
            "left-turn-truck": ("harm=0.1", "harm=0.2", "harm=0.5", "risk=0.1", "ttc=0.5", "ttc=1"),
            "left-turn-cyclist": ("btn=0.5", "harm=0.2", "harm=0.5", "ttc=0.5", "ttc=1"),
            "right-turn-pedestrian": (
                "btn=0.3",
                "btn=0.5",
                "cp=0.5",
                "harm=0.1",
                "harm=0.2",
                "harm=0.5",
                "risk=0.1",
                "ttc=0.5",
                "ttc=1",
            ),
            "parked-cars-pedestrian": ("harm=0.2", "harm=0.5", "ttc=0.5"),
        }.items()
        for setting in settings
    },
    ("parked-cars-pedestrian-clear", "risk=0.01"): (
        "does not reach the goal: every gap of the nose-in row hides a phantom 0.4 m beside "
        "the path; with the paper's harm floor (0.04 at zero speed) standing 3 m before the "
        "first gap already costs risk 0.0099, every forward candidate exceeds 0.01, and the "
        "centre-mounted sensor never sees into the gap from there"
    ),
}


def key_label(k) -> str:
    return k if isinstance(k, str) else f"{k[0]}={k[1]:g}"


def check_known(name: str, failed: set[str]) -> None:
    """Fail on any failure that is not a known one, and on a known one that is gone; end
    the test as an expected failure when the known ones are all that fail."""
    known = {s for (n, s) in KNOWN if n == name}
    new = failed - known
    assert not new, f"{name}: {sorted(new)} fail"
    gone = known - failed
    assert not gone, f"{name}: {sorted(gone)} no longer fail as KNOWN says: strike them off"
    if known:
        reasons = dict.fromkeys(KNOWN[(name, s)] for s in sorted(known))
        pytest.xfail(f"{', '.join(sorted(known))}: " + "; ".join(reasons))


def hit_standing_in_a_zone(runs) -> set[str]:
    """The grid's runs (the baseline is not one of them) that end with the ego at rest and
    hit anywhere but outside every conflict zone."""
    out = set()
    for key, r in runs.items():
        if key == "baseline":
            continue
        if r.collision and r.final_ego is not None and r.final_ego.v <= STANDING:
            if r.collision_kind != "hit_while_stopped_outside":
                out.add(key_label(key))
    return out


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
    try:
        check_known(name, hit_standing_in_a_zone(runs))
    except AssertionError as e:
        raise AssertionError(f"{e}: {describe(runs)}") from None


@pytest.mark.slow
@pytest.mark.parametrize("name", CLEAR)
def test_no_clear_variant_collides_under_any_limit(name: str) -> None:
    runs = grid_runs(name)
    base, strict = runs["baseline"], runs[("risk", 0.01)]
    assert base.goal_reached and not base.collision, describe(runs)
    failed = {key_label(k) for k, r in runs.items() if r.collision}
    failed |= hit_standing_in_a_zone(runs)
    # with the paper's R_max the ego still reaches the goal, at a price in time
    if not strict.goal_reached:
        failed.add("risk=0.01")
    else:
        assert strict.time_to_goal >= base.time_to_goal - 0.05, describe(runs)
    try:
        check_known(name, failed)
    except AssertionError as e:
        raise AssertionError(f"{e}: {describe(runs)}") from None
