"""The scenarios a page may load: the bundled set, the XML files of --scenario-dir, the
file named on the command line, and files opened in a page (uploads). A page can only
pick a name from this list; nothing a client sends is ever taken as a path. Uploads are
validated like any other input and kept in a private temporary folder, removed when the
server stops."""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
from pathlib import Path
from typing import Any

from occluscope import scenarios as bundled

from ..common import UserError

MAX_UPLOAD = 64 * 2**20  # bytes: the largest CommonRoad files are a few MB
UPLOAD_PREFIX = "opened: "


class Catalog:
    def __init__(self, scenario_dir: Path | None = None, extra: Path | None = None) -> None:
        self._lock = threading.Lock()
        self._upload_dir: Path | None = None
        self.uploads: dict[str, Path] = {}
        self.entries: dict[str, Path | None] = {n: None for n in bundled.names()}
        if scenario_dir is not None:
            for p in sorted(Path(scenario_dir).glob("*.xml")):
                name = p.stem if p.stem not in self.entries else p.name
                self.entries[name] = p
        self.extra_name: str | None = None
        if extra is not None:
            extra = Path(extra)
            name = next(
                (
                    n
                    for n, p in self.entries.items()
                    if p is not None and p.resolve() == extra.resolve()
                ),
                None,
            )
            if name is None:
                name = extra.name if extra.stem in self.entries else extra.stem
                self.entries[name] = extra
            self.extra_name = name

    def names(self) -> list[str]:
        """The scenarios every page offers (uploads are offered by the page that opened
        them)."""
        return list(self.entries)

    def __contains__(self, name: object) -> bool:
        return name in self.entries or name in self.uploads

    def path_of(self, name: str) -> Path | None:
        """The file behind a name (None for a bundled one)."""
        if name in self.uploads:
            return self.uploads[name]
        return self.entries.get(name)

    def add_upload(self, filename: str, content: bytes) -> str:
        """Keep an uploaded CommonRoad file (privately) once it loads; returns its name in
        the catalog. A file that does not load is a one-line UserError and is not kept."""
        from occluscope.core.commonroad import ScenarioError, load_world

        base = Path(str(filename)).name or "upload.xml"
        if not base.lower().endswith(".xml"):
            raise UserError(f"{base}: not a CommonRoad XML file (the name must end in .xml)")
        if not content:
            raise UserError(f"{base}: the file is empty")
        if len(content) > MAX_UPLOAD:
            raise UserError(f"{base}: {len(content) / 2**20:.0f} MB is too large to open here")
        with self._lock:
            if self._upload_dir is None:  # mkdtemp: readable by this user only
                self._upload_dir = Path(tempfile.mkdtemp(prefix="occluscope-uploads-"))
            k = len(self.uploads) + 1
            stem = Path(base).stem
            name = UPLOAD_PREFIX + stem
            while name in self.uploads or name in self.entries:
                k += 1
                name = f"{UPLOAD_PREFIX}{stem} ({k})"
            path = self._upload_dir / f"{k:03d}-{base}"
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(content)
        try:
            load_world(path)
        except ScenarioError as e:
            path.unlink(missing_ok=True)
            raise UserError(str(e).replace(str(path), base)) from None
        except Exception as e:  # noqa: BLE001 - any unreadable input is the input's fault
            path.unlink(missing_ok=True)
            first = (str(e).strip().splitlines() or [""])[0]
            raise UserError(f"{base}: cannot be read as a CommonRoad scenario ({first})") from None
        with self._lock:
            self.uploads[name] = path
        return name

    def close(self) -> None:
        """Remove the uploads' folder."""
        with self._lock:
            d, self._upload_dir = self._upload_dir, None
            self.uploads.clear()
        if d is not None:
            shutil.rmtree(d, ignore_errors=True)

    def load(self, name: str) -> Any:
        """The World of a catalogued name (UserError on bad files)."""
        if name not in self:
            raise UserError(f"unknown scenario {name!r}")
        path = self.path_of(name)
        if path is None:
            if bundled.path_of(name).is_file():
                from ..common import load_scenario

                return load_scenario(name)
            from occluscope.scenarios.generate import build

            return build(name)
        from occluscope.core.commonroad import ScenarioError, load_world

        try:
            return load_world(path)
        except ScenarioError as e:
            raise UserError(str(e)) from e
        except FileNotFoundError:
            raise UserError(f"{name}: the file is gone") from None
