"""The scenarios a page may load: the bundled set, the XML files of --scenario-dir and the
file named on the command line. A page can only pick a name from this list; nothing a
client sends is ever taken as a path."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from occluscope import scenarios as bundled

from ..common import UserError


class Catalog:
    def __init__(self, scenario_dir: Path | None = None, extra: Path | None = None) -> None:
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
        return list(self.entries)

    def __contains__(self, name: object) -> bool:
        return name in self.entries

    def load(self, name: str) -> Any:
        """The World of a catalogued name (UserError on bad files)."""
        if name not in self.entries:
            raise UserError(f"unknown scenario {name!r}")
        path = self.entries[name]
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
