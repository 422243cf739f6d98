"""The bundled scenarios: CommonRoad XML files written by `occluscope.scenarios.generate`."""

from __future__ import annotations

from pathlib import Path

DIR = Path(__file__).resolve().parent

BUNDLED: dict[str, str] = {
    "left-turn-cyclist": "Left turn; a car waiting on the crossing road hides a cyclist.",
    "left-turn-cyclist-clear": "As left-turn-cyclist, without the hidden cyclist.",
    "left-turn-truck": "Left turn; an oncoming truck waiting in the box hides a cyclist beside it.",
    "left-turn-truck-clear": "As left-turn-truck, without the hidden cyclist.",
    "right-turn-pedestrian": (
        "Right turn round a building corner into a narrow street; a pedestrian crosses behind it."
    ),
    "right-turn-pedestrian-clear": "As right-turn-pedestrian, without the pedestrian.",
    "parked-cars-pedestrian": (
        "A narrow street lined with parked cars; a pedestrian steps out between two."
    ),
    "parked-cars-pedestrian-clear": "As parked-cars-pedestrian, without the pedestrian.",
}


def path_of(name: str) -> Path:
    """File of a bundled scenario by name."""
    return DIR / f"{name}.xml"


def names() -> list[str]:
    return list(BUNDLED)
