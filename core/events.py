"""What happened at a simulation step, as data: a kind, the obstacle involved and a text.

Frames carry events as `Event` values; only the edges (JSON, the inspector's text, the
recordings' log) render them, through `text`. Consumers branch on `kind`, never on the
wording.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class EventKind(enum.StrEnum):
    """The kinds of events, in the order the loop can produce them within a step."""

    DETECTED = "detected"  # a road user is seen for the first time (after the first step)
    FALLBACK = "fallback"  # no candidate passed every stage: braking or emergency stop
    COLLISION = "collision"  # the ego's footprint meets a ground-truth obstacle
    GOAL_REACHED = "goal_reached"
    TIME_LIMIT = "time_limit"


@dataclass(frozen=True)
class Event:
    """One event. kind: an EventKind; text: one line for people; obstacle: the
    ground-truth obstacle id involved (detected, collided with), else None."""

    kind: EventKind
    text: str
    obstacle: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", EventKind(self.kind))
        if self.obstacle is not None:
            object.__setattr__(self, "obstacle", int(self.obstacle))

    def __str__(self) -> str:
        return self.text

    @staticmethod
    def detected(role: str, obstacle: int) -> Event:
        return Event(EventKind.DETECTED, f"{role} {obstacle} detected", obstacle)

    @staticmethod
    def collision(role: str, obstacle: int) -> Event:
        return Event(EventKind.COLLISION, f"collision with {role} {obstacle}", obstacle)

    @staticmethod
    def fallback(text: str = "fallback: no valid trajectory, braking") -> Event:
        return Event(EventKind.FALLBACK, text)

    @staticmethod
    def goal_reached() -> Event:
        return Event(EventKind.GOAL_REACHED, "goal reached")

    @staticmethod
    def time_limit() -> Event:
        return Event(EventKind.TIME_LIMIT, "time limit")
