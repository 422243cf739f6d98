"""Compiled kernels (numba) for the metrics' hot loops, each beside a numpy twin.

Some hot loops (per pair, with early exits and data-dependent scans) cost numpy more memory
traffic and temporaries than arithmetic; compiled plain loops are the cheaper form. Every
kernel keeps a numpy twin that computes the same values from the same arrays: the twin is the
oracle of the kernel's tests and what runs when compiled kernels are switched off.

Use:

    @jit(example=small_args)      # small_args() -> a tuple of arguments of the real types
    def my_kernel(x, y): ...      # plain loops; numba.njit(cache=True) on first call

    @jit()                        # a helper, compiled as part of the kernels that call it
    def my_helper(x): ...

    if enabled(): my_kernel(x, y) else: my_twin(x, y)

Functions decorated with `jit` may call each other when they live in the same module
(numba's cache checks the source of the kernel's own file only). `warm_up()` compiles every
registered kernel, or loads it from the cache, and returns the seconds that took.

Switch: OCCLUSCOPE_NO_JIT=1 (any value but "", "0", "false", "no") makes `enabled()` False,
so the metrics use the numpy twins and numba is never imported.

Cache: numba keeps compiled code in __pycache__ beside the source; where the package folder is
read-only (a system-wide install) numba's own user-wide locator takes over and writes to
~/.cache/numba (checked with the package on a read-only mount: the second process loads the
kernel from there). NUMBA_CACHE_DIR, if set, takes precedence over both. If no folder is
writable at all, the kernels are compiled without a cache, once per process.

numba is imported when a kernel is first needed, not with this module: processes that never
evaluate a metric do not pay its import time (about 0.4 s).
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import os
import threading
import time
import types
from collections.abc import Callable
from typing import Any

ENV_SWITCH = "OCCLUSCOPE_NO_JIT"

KERNELS: dict[str, Jitted] = {}  # qualified name -> kernel, for warm_up


def enabled() -> bool:
    """True unless OCCLUSCOPE_NO_JIT switches the compiled kernels off (read at each call)."""
    return os.environ.get(ENV_SWITCH, "").strip().lower() in ("", "0", "false", "no")


class Jitted:
    """A function compiled with numba.njit(cache=True) on its first call."""

    def __init__(self, fn: Callable, example: Callable[[], tuple] | None, options: dict) -> None:
        functools.update_wrapper(self, fn)
        self.py_func = fn
        self.example = example
        self._options = options
        self._dispatcher: Any = None

    def __call__(self, *args):
        disp = self._dispatcher if self._dispatcher is not None else self.dispatcher()
        return disp(*args)

    def dispatcher(self):
        """The numba dispatcher, created on first use (compilation itself is numba's lazy
        one: on the first call with new argument types, or from the cache)."""
        if self._dispatcher is None:
            import numba

            fn = self.py_func
            # other jitted functions it calls must be seen by numba as dispatchers
            deps = {
                name: obj.dispatcher()
                for name, obj in fn.__globals__.items()
                if isinstance(obj, Jitted) and name in fn.__code__.co_names and obj is not self
            }
            if deps:
                scope = dict(fn.__globals__, **deps)
                fn = types.FunctionType(
                    fn.__code__, scope, fn.__name__, fn.__defaults__, fn.__closure__
                )
                fn.__qualname__ = self.py_func.__qualname__
            try:
                self._dispatcher = numba.njit(cache=True, **self._options)(fn)
            except RuntimeError:  # numba found no writable cache folder
                self._dispatcher = numba.njit(**self._options)(fn)
        return self._dispatcher

    def warm(self) -> None:
        """Compile for the example's argument types (or load from the cache)."""
        if self.example is not None:
            self(*self.example())


def jit(example: Callable[[], tuple] | None = None, **options) -> Callable[[Callable], Jitted]:
    """Decorate a kernel (with `example`, registered for warm_up) or a helper (without);
    options go to numba.njit (cache=True is always set)."""

    def deco(fn: Callable) -> Jitted:
        wrapped = Jitted(fn, example, options)
        if example is not None:
            KERNELS[f"{fn.__module__}.{fn.__qualname__}"] = wrapped
        return wrapped

    return deco


def warm_up_in_background(also_import: tuple[str, ...] = ()) -> threading.Thread | None:
    """Start warm_up (after importing the modules `also_import`, e.g. slow imports the
    caller will need) in a daemon thread and return it, so that loading the kernels
    overlaps the caller's own start-up (numba's import and the code cache's first load
    take about a second, much of it outside the GIL); None when kernels are switched off.
    Calls of a kernel meanwhile wait for it (numba compiles under one lock)."""
    if not enabled():
        return None

    def run() -> None:
        with contextlib.suppress(Exception):  # the kernels then load on first use
            for name in also_import:
                importlib.import_module(name)
            warm_up()

    global _WARMING
    thread = threading.Thread(target=run, name="occluscope-warm-up", daemon=True)
    thread.start()
    _WARMING = thread
    return thread


_WARMING: threading.Thread | None = None


def wait_for_warm_up() -> None:
    """Block until a background warm-up has ended. Call it before forking worker
    processes: a child forked while the warm-up thread holds an import or numba lock
    inherits the lock but not the thread, and hangs on its first kernel."""
    if _WARMING is not None:
        _WARMING.join()


def warm_up() -> float:
    """Compile every registered kernel, or load it from the cache; seconds taken, without
    numba's import. 0.0 when the kernels are switched off."""
    from .. import frenet_kernels  # noqa: F401  (importing a module registers its kernels)
    from ..planner import kernels  # noqa: F401
    from . import registry  # noqa: F401

    if not enabled():
        return 0.0
    import numba  # noqa: F401  (outside the timing)

    t0 = time.perf_counter()
    for kernel in KERNELS.values():
        kernel.warm()
    return time.perf_counter() - t0
