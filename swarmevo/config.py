"""The run configuration: one dataclass per component, composed into Config, loaded from TOML
and flags.

Every value is validated against its field's type and range before anything starts; a bad value
raises ConfigError naming the key (section.key) and what is allowed. RunConfig and the rules live
in shared/runconfig.py, Config and its validator (config_from_dict) in comms/runfile.py, where
every node reads the run file through them too; this module adds what the CLI reads besides
(--set assignments, flag overrides).
"""

import tomllib
from pathlib import Path
from typing import Any

from swarmevo.shared.config import SECTIONS, Config, config_from_dict
from swarmevo.shared.runconfig import (
    BROKER_HOSTS,
    CLOCKS,
    MODES,
    ROUTER_HOSTS,
    ConfigError,
    RunConfig,
    load_toml,
    toml_value,
)

__all__ = ["BROKER_HOSTS", "CLOCKS", "MODES", "ROUTER_HOSTS", "SECTIONS", "Config", "ConfigError",
           "RunConfig", "config_from_dict", "load_toml", "parse_assignment", "resolve", "toml_value"]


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
