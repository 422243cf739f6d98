"""Helpers for the inspector tests: starting an inspector and reading what its page
shows. conftest.py turns `serving` into the `insp` fixture; tests import the readers
from here (a module name of its own, so it never clashes with another directory's)."""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from occluscope.app.inspector import Inspector


@contextmanager
def serving(*args, timeout: float = 180.0, **kw) -> Iterator[Inspector]:
    """An inspector on 127.0.0.1, port 0, once its first runs are done; closed after."""
    insp = Inspector(*args, port=0, **kw)
    try:
        assert insp.wait_idle(timeout), insp.page.panel.h_status.content
        yield insp
    finally:
        insp.close()


def valid_count(insp: Inspector) -> int:
    insp.page.refresh(wait=True)  # another thread may have been drawing: see the latest
    m = re.search(r"Valid trajectories: \*\*(\d+)\*\*", insp.page.panel.h_valid.content)
    assert m, insp.page.panel.h_valid.content
    return int(m.group(1))


def critical_step(insp: Inspector) -> int:
    """A step of the shown run where the phantoms give some usable trajectory a collision
    probability (so a strict limit rejects it)."""
    run = insp.runs[insp.page.shown[insp.page.scenario]]
    for f in run.frames:
        if f.metrics is not None:
            ok = f.feasible & f.collision_free
            cp = f.metrics.values[ok, list(f.metrics.names).index("cp")]
            if cp.size and np.nanmax(np.nan_to_num(cp, nan=0.0)) > 0.01:
                return f.step
    pytest.fail("no step with a risky usable candidate in the shown run")


def ego_xy(insp: Inspector) -> np.ndarray:
    """The ego's position as drawn in the scene."""
    insp.page.refresh(wait=True)
    (h,) = insp.page.scene.sink._handles["ego/body"]
    return np.asarray(h.batched_positions)[0, :2].copy()
