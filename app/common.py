"""Shared edges of the app: finding scenarios, atomic writes, one-line errors."""

from __future__ import annotations

import os
import signal
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from occluscope import scenarios as bundled
from occluscope.core.world import World


class UserError(Exception):
    """A problem with what the user asked for; printed as one line, exit code 2."""


def scenario_folder(scenario_dir: str | os.PathLike | None) -> Path | None:
    """The --scenario-dir folder as a Path (None or "": none); a missing one is an error."""
    if not scenario_dir:
        return None
    sd = Path(scenario_dir)
    if not sd.is_dir():
        raise UserError(f"scenario folder {sd}: no such folder")
    return sd


def scenario_path(name: str, scenario_dir: str | os.PathLike | None = None) -> Path:
    """A bundled scenario name, a name in `scenario_dir` (None or "": none), or a path to
    an XML file."""
    sd = scenario_folder(scenario_dir)
    if name in bundled.BUNDLED:
        p = bundled.path_of(name)
        if not p.is_file():
            raise UserError(
                f"bundled scenario {name!r} is missing its file {p}; "
                "regenerate with: python -m occluscope.scenarios.generate"
            )
        return p
    if sd is not None:
        cand = sd / (name if name.endswith(".xml") else f"{name}.xml")
        if cand.is_file():
            return cand
    p = Path(name)
    if p.suffix.lower() == ".xml" or p.exists() or os.sep in name:
        if not p.exists():
            raise UserError(f"{name}: no such file")
        if p.is_dir():
            raise UserError(f"{name}: is a directory, not a CommonRoad XML file")
        return p
    known = ", ".join(bundled.names())
    raise UserError(f"unknown scenario {name!r}: not a bundled name ({known}) nor a file")


def load_scenario(name: str, scenario_dir: str | os.PathLike | None = None) -> World:
    from occluscope.core.commonroad import ScenarioError, load_world

    path = scenario_path(name, scenario_dir)
    try:
        world = load_world(path)
    except ScenarioError as e:
        raise UserError(str(e)) from e
    if name in bundled.BUNDLED:
        from dataclasses import replace

        world = replace(world, scenario_id=name)
    return world


def check_writable(path: Path, what: str = "output") -> Path:
    """Fail early, before any work, if `path` cannot be written."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise UserError(f"{what} {path}: is a directory")
    if not parent.exists():
        raise UserError(f"{what} {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise UserError(f"{what} {path}: folder {parent} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise UserError(f"{what} {path}: file is not writable")
    return path


FILE_MODE = 0o644  # outputs are shared: readable by others, writable by their owner


@contextmanager
def atomic_target(path: Path, what: str = "output") -> Iterator[Path]:
    """A temporary path in the target's folder; renamed onto `path` when the block ends
    normally, removed when it raises, so the target never holds a partial file. The file
    is readable by others (mkstemp makes it private). OS errors (disk full, folder gone)
    become one-line UserErrors."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    except OSError as e:
        raise _cannot_write(what, path, e) from None
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):
            raise _cannot_write(what, path, e) from None
        raise


def _cannot_write(what: str, path: Path, e: OSError) -> UserError:
    return UserError(f"{what} {path}: cannot write ({e.strerror or e})")


def atomic_write_bytes(path: Path, data: bytes, what: str = "output") -> None:
    """Write via a temporary file in the same folder and rename: never a partial file."""
    with atomic_target(path, what) as tmp, open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def fail(msg: str, code: int = 2) -> int:
    print(f"occluscope: error: {msg}", file=sys.stderr)
    return code


class Progress:
    """A one-line text progress bar on stderr (silent when stderr is not a terminal,
    except for the final line)."""

    def __init__(self, total: int, label: str, stream=None) -> None:
        self.total = max(total, 1)
        self.label = label
        self.done = 0
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()

    def advance(self, n: int = 1, note: str = "") -> None:
        self.done += n
        if self.tty:
            width = 30
            fill = int(width * self.done / self.total)
            bar = "#" * fill + "-" * (width - fill)
            self.stream.write(f"\r{self.label} [{bar}] {self.done}/{self.total} {note[:40]:40}")
            self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
        self.stream.write(f"{self.label}: {self.done}/{self.total} done\n")
        self.stream.flush()


def metric_table() -> str:
    """The registered metrics as a Markdown table: what each measures, how a limit on it
    reads, its unit and the sensible range of a limit (what each metric declares)."""
    from occluscope.core.assess import NAMES
    from occluscope.core.metrics import METRICS

    rows = [
        "| metric | limit | unit | limit range | no conflict | definition |",
        "|---|---|---|---|---|---|",
    ]
    for name in NAMES:
        m = METRICS[name]
        lo, hi = m.limit_range
        scale = ", log scale" if m.log_scale else ""
        limit = "maximum (value <= limit)" if m.is_maximum else "minimum (value >= limit)"
        rows.append(
            f"| `{name}` | {limit} | {m.unit or '-'} | {lo:g} to {hi:g}{scale} "
            f"| {m.no_conflict:g} | {m.summary} |"
        )
    return "\n".join(rows)


_INTERRUPTED = threading.Event()
_HANDLED = threading.Event()
INTERRUPT_GRACE = 2.0  # s the main thread has to act on Ctrl-C before the process ends


def _on_sigint(signum, frame) -> None:
    if not _INTERRUPTED.is_set():
        _INTERRUPTED.set()
        threading.Thread(target=_end_if_unheard, name="occluscope-interrupt", daemon=True).start()
    if not _in_compiler(frame):
        raise KeyboardInterrupt
    # inside numba's compiler a KeyboardInterrupt is swallowed (with a traceback printed by
    # ctypes): leave it to the checks and to _end_if_unheard


def _in_compiler(frame) -> bool:
    while frame is not None:
        name = frame.f_code.co_filename
        if f"{os.sep}numba{os.sep}" in name or f"{os.sep}llvmlite{os.sep}" in name:
            return True
        frame = frame.f_back
    return False


def _end_if_unheard() -> None:
    """A main thread inside numba's compiler neither sees the KeyboardInterrupt nor
    reaches a check before the compile ends (about 25 s on a first run): end the process
    with the one-line message. It has written nothing yet (files are written after the
    run, atomically), so nothing is left half-written."""
    if not _HANDLED.wait(INTERRUPT_GRACE):
        code = fail("interrupted", 130)
        sys.stderr.flush()
        os._exit(code)


def interrupt_heard() -> None:
    """The main thread is handling Ctrl-C (stopping workers, removing temporary files)."""
    _HANDLED.set()


def install_interrupt_handler() -> None:
    """Ctrl-C raises KeyboardInterrupt as usual and is also remembered: numba swallows the
    KeyboardInterrupt that arrives while it compiles a kernel (the first run after an
    install compiles for about 25 s), so the loops check `raise_if_interrupted`, and a
    Ctrl-C nobody acts on within INTERRUPT_GRACE ends the process."""
    if threading.current_thread() is threading.main_thread():
        _INTERRUPTED.clear()
        _HANDLED.clear()
        signal.signal(signal.SIGINT, _on_sigint)


def raise_if_interrupted(*_: object) -> None:
    """Raise KeyboardInterrupt if Ctrl-C came since the handler was installed (usable as
    an `on_frame` callback)."""
    if _INTERRUPTED.is_set():
        raise KeyboardInterrupt
