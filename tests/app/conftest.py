"""The inspector fixture: one for every inspector test module.

A module sets `INSPECTOR = {...}` (the Inspector's arguments besides the port) and
`INSPECTOR_PER_TEST = True` when each test needs a fresh inspector (the default: one per
module). `"scenario_dir": True` passes the module's `scenario_dir` fixture.
"""

from __future__ import annotations

import pytest
from inspectkit import serving


def _arguments(request, tmp_path) -> dict:
    kw = dict(getattr(request.module, "INSPECTOR", {}))
    if kw.get("scenario_dir") is True:
        kw["scenario_dir"] = request.getfixturevalue("scenario_dir")
    kw.setdefault("out_dir", tmp_path)
    return kw


@pytest.fixture(scope="module")
def module_insp(request, tmp_path_factory):
    with serving(**_arguments(request, tmp_path_factory.mktemp("rec"))) as insp:
        yield insp


@pytest.fixture
def insp(request, tmp_path):
    if not getattr(request.module, "INSPECTOR_PER_TEST", False):
        yield request.getfixturevalue("module_insp")
        return
    with serving(**_arguments(request, tmp_path)) as fresh:
        yield fresh
