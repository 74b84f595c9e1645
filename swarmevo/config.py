"""The run configuration: one dataclass per component, composed here, loaded from TOML and flags.

Every value is validated against its field's type and range before anything starts; a bad value
raises ConfigError naming the key (section.key) and what is allowed. RunConfig and the validator
live in comms/runconfig.py, where every node reads the run file through them too.
"""

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from comms.config import CommsConfig
from comms.runconfig import (
    BROKER_HOSTS,
    CLOCKS,
    MODES,
    ROUTER_HOSTS,
    SECTION_NAMES,
    ConfigError,
    RunConfig,
    load_toml,
    sections_from_dict,
    to_toml,
    toml_value,
)
from robot import selection
from robot.config import RobotConfig
from world.config import WorldConfig

__all__ = ["BROKER_HOSTS", "CLOCKS", "MODES", "ROUTER_HOSTS", "SECTIONS", "Config", "ConfigError",
           "RunConfig", "config_from_dict", "load_toml", "parse_assignment", "resolve", "toml_value"]

SECTIONS: dict[str, type] = dict(zip(SECTION_NAMES, (RunConfig, WorldConfig, RobotConfig,
                                                      CommsConfig), strict=True))


@dataclass(frozen=True)
class Config:
    """The fully resolved configuration of one run."""

    run: RunConfig = RunConfig()
    world: WorldConfig = WorldConfig()
    robot: RobotConfig = RobotConfig()
    comms: CommsConfig = CommsConfig()

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {name: dataclasses.asdict(getattr(self, name)) for name in SECTIONS}

    def to_toml(self) -> str:
        """TOML text that config_from_dict(tomllib.loads(...)) turns back into this config."""
        return to_toml((name, getattr(self, name)) for name in SECTIONS)

    def replace(self, section: str, **values: Any) -> "Config":
        """A copy with values of one section changed (validated)."""
        d = self.to_dict()
        d[section].update(values)
        return config_from_dict(d)


def config_from_dict(nested: dict[str, Any]) -> Config:
    """Validated Config from a TOML-shaped dict; missing keys take the study's defaults. The
    selection method is checked against robot.selection's registry (after run.plugins)."""
    config = Config(**sections_from_dict(nested, SECTIONS))
    selection.method(config.run.selection)
    return config


def parse_assignment(text: str) -> tuple[str, str, Any]:
    """'section.key=value' -> (section, key, value); value read as a TOML literal, else a string."""
    name, sep, raw = text.partition("=")
    section, dot, key = name.strip().partition(".")
    if not sep or not dot or not section or not key:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return section, key, value


def resolve(config_file: Path | None = None, assignments: list[str] = (),
            overrides: dict[str, Any] | None = None) -> Config:
    """Defaults, then the TOML file, then --set assignments, then flag overrides ('section.key')."""
    nested: dict[str, Any] = load_toml(config_file) if config_file else {}
    updates = [parse_assignment(a) for a in assignments]
    for name, value in (overrides or {}).items():
        section, _, key = name.partition(".")
        updates.append((section, key, value))
    for section, key, value in updates:
        table = nested.setdefault(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"[{section}]: expected a table of keys")
        table[key] = value
    return config_from_dict(nested)
