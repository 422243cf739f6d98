"""Shared road fixtures for the perception tests: the scenes of roadkit.py (see there for
the geometry), built once per session."""

from __future__ import annotations

import pytest
from roadkit import Fixture, make_corner, make_crossing, make_right_turn, make_street


@pytest.fixture(scope="session")
def street() -> Fixture:
    """Straight two-lane street with a parking lane and a parked car ahead of the ego."""
    return make_street()


@pytest.fixture(scope="session")
def corner() -> Fixture:
    """Right-angle corner of two L-shaped streets; the crossing street is partly hidden."""
    return make_corner()


@pytest.fixture(scope="session")
def crossing() -> Fixture:
    """4-way intersection with a car crossing the box on the crossing road."""
    return make_crossing()


@pytest.fixture(scope="session")
def right_turn() -> Fixture:
    """Tight right turn of 3.5 m radius."""
    return make_right_turn()
