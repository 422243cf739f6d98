"""Results files: one run per line (JSON Lines), written as runs finish, resumable.

A run is identified by the SHA-256 of its scenario file's bytes and its full
configuration (`SimConfig`, every field, defaults included): the same file under another
name or in another folder is the same run, and a changed file or setting is a new one.
`run_id` is the digest of the two. A results file is appended to one line per finished
run; a process killed at any moment leaves at most a torn last line, which reading drops.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from occluscope.core.simulation import SimConfig

from .common import FILE_MODE, UserError, atomic_write_bytes, check_writable

# Fields that measure the machine, not the run: left out when two results are compared.
TIMING_FIELDS = ("step_ms", "run_s")


def plain(obj: Any) -> Any:
    """JSON-ready data of a configuration value: dataclasses as dicts, enums by name,
    tuples as lists, non-finite floats as strings ("inf", "-inf", "nan")."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.name
    if isinstance(obj, dict):
        return {str(plain(k)): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else str(obj)
    if hasattr(obj, "item"):  # numpy scalars
        return plain(obj.item())
    return repr(obj)


def config_dict(cfg: SimConfig) -> dict[str, Any]:
    """The full configuration of a run as plain data."""
    return plain(cfg)


def canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"))


def file_sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def run_id(sha: str, config: dict[str, Any]) -> str:
    """The identity of a run: its scenario file's hash and its full configuration."""
    return hashlib.sha256(f"{sha}\n{canonical(config)}".encode()).hexdigest()[:24]


def record_id(record: dict[str, Any]) -> str | None:
    """The identity of a results line, recomputed from its own fields (None if it has none)."""
    sha, config = record.get("file_sha256"), record.get("config")
    if not isinstance(sha, str) or not isinstance(config, dict):
        return None
    return run_id(sha, config)


def check_results_path(path: str | os.PathLike, resume: bool) -> Path:
    """Before any work: a results file must be a writable .jsonl path; an existing one is
    only continued with --resume (never overwritten)."""
    p = Path(path)
    if p.suffix.lower() != ".jsonl":
        raise UserError(f"results file {p}: the file name must end in .jsonl")
    check_writable(p, "results file")
    if p.exists() and not resume:
        raise UserError(f"results file {p}: exists; add --resume to continue it, or remove it")
    return p


def _is_record(rec: Any) -> bool:
    """A run's line: a setting and an identity (a file that could not be read has none,
    only its error)."""
    return (
        isinstance(rec, dict)
        and "setting" in rec
        and (record_id(rec) is not None or "error" in rec)
    )


def read_records(path: Path) -> tuple[list[dict[str, Any]], bool]:
    """The run records of a results file and whether its last line was torn (a process
    killed while writing it). Any other line that is not a run record is a UserError."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise UserError(f"results file {path}: no such file") from None
    except OSError as e:
        raise UserError(f"results file {path}: cannot read ({e.strerror or e})") from None
    lines = data.split(b"\n")
    torn = False
    if lines and lines[-1] == b"":
        lines.pop()
    elif lines:
        torn = True  # no newline at the end: the last write did not finish
    out: list[dict[str, Any]] = []
    for i, raw in enumerate(lines):
        last = i == len(lines) - 1
        if not raw.strip():
            continue
        try:
            rec = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            if last:
                torn = True
                continue
            raise UserError(
                f"results file {path}: line {i + 1} is not JSON (not a results file?)"
            ) from None
        if not _is_record(rec):
            if last and torn:
                continue
            raise UserError(
                f"results file {path}: line {i + 1} is not a run record (not a results file?)"
            )
        if last and torn:
            continue  # parsed, but the line had no newline: keep the file's lines whole
        out.append(rec)
    return out, torn


class Results:
    """A results file open for appending; `done` maps run_id to the records kept from
    an earlier sweep (runs that ended in an error are run again, so they are dropped)."""

    def __init__(self, path: Path, resume: bool) -> None:
        self.path = path
        self.done: dict[str, dict[str, Any]] = {}
        if resume and path.exists():
            records, torn = read_records(path)
            for rec in records:
                if "error" not in rec:
                    self.done.setdefault(record_id(rec), rec)
            if torn or len(self.done) != len(records):
                # drop the torn line, errors and duplicates first: appending goes on whole
                text = "".join(line(r) for r in self.done.values())
                atomic_write_bytes(path, text.encode(), "results file")
        try:
            self._f = open(path, "ab")  # noqa: SIM115 - kept open for the sweep
            os.chmod(path, FILE_MODE)
        except OSError as e:
            raise UserError(f"results file {path}: cannot write ({e.strerror or e})") from None

    def append(self, record: dict[str, Any]) -> None:
        """One whole line, flushed and synced: a killed sweep loses only runs in flight."""
        try:
            self._f.write(line(record).encode())
            self._f.flush()
            os.fsync(self._f.fileno())
        except OSError as e:
            raise UserError(f"results file {self.path}: cannot write ({e.strerror or e})") from None

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> Results:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def line(record: dict[str, Any]) -> str:
    return json.dumps(record, separators=(",", ":")) + "\n"


def without_timing(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Records with the machine-dependent fields left out (to compare two sweeps)."""
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in records]
