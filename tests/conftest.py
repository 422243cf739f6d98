"""Session set-up shared by every test folder."""

from __future__ import annotations


def pytest_configure(config) -> None:
    """Compile the kernels into numba's cache once, before xdist starts its workers: on a
    fresh install every process would otherwise compile them (about 20 s), and the CLI and
    server tests that time their subprocesses would measure the compiler. (The cold start
    itself is measured by `occluscope bench`.)"""
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has done it
        return
    from occluscope.core.metrics import _jit

    _jit.warm_up()
