"""The inspector fixtures: one for every inspector test module.

A module sets `INSPECTOR = {...}` (the Inspector's arguments besides the port) and
`INSPECTOR_PER_TEST = True` when each test needs a fresh inspector (the default: one per
module). `"scenario_dir": True` passes the module's `scenario_dir` fixture. `page` is the
page of a headless client connected to that inspector.
"""

from __future__ import annotations

import pytest
from inspectkit import headless, serving


def _arguments(request, tmp_path) -> dict:
    kw = dict(getattr(request.module, "INSPECTOR", {}))
    if kw.get("scenario_dir") is True:
        kw["scenario_dir"] = request.getfixturevalue("scenario_dir")
    kw.setdefault("out_dir", tmp_path)
    return kw


@pytest.fixture(scope="module")
def module_served(request, tmp_path_factory):
    with serving(**_arguments(request, tmp_path_factory.mktemp("rec"))) as insp:
        with headless(insp) as page:
            yield insp, page


@pytest.fixture
def served(request, tmp_path):
    if not getattr(request.module, "INSPECTOR_PER_TEST", False):
        yield request.getfixturevalue("module_served")
        return
    with serving(**_arguments(request, tmp_path)) as insp, headless(insp) as page:
        yield insp, page


@pytest.fixture
def insp(served):
    return served[0]


@pytest.fixture
def page(served):
    return served[1]
