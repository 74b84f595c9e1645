"""The run configuration: one dataclass per component, composed here, loaded from TOML and flags.

Every value is validated against its field's type and range before anything starts; a bad value
raises ConfigError naming the key (section.key) and what is allowed.
"""

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from comms.config import CommsConfig
from comms.tasks import TASKS
from robot.config import RobotConfig
from robot.selection import SELECTIONS
from world.config import WorldConfig

MODES = ("inline", "distributed")
CLOCKS = ("lockstep", "realtime")
BROKER_HOSTS = ("world", "separate")
ROUTER_HOSTS = ("world", "launcher")


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the key."""


@dataclass(frozen=True)
class RunConfig:
    """What to run: mode, task, selection method, swarm size, length and seed; and, for the
    distributed mode, the clock, the lockstep deadline, robots per process and the broker's host."""

    mode: str = field(default="distributed", metadata={"choices": MODES})
    task: str = field(default="foraging", metadata={"choices": tuple(TASKS)})
    selection: str = field(default="best", metadata={"choices": SELECTIONS})
    robots: int = field(default=50, metadata={"min": 1, "max": 65_535})
    steps: int = field(default=6000, metadata={"min": 1, "max": 2**32 - 2})
    seed: int = field(default=0, metadata={"min": 0, "max": 2**63 - 1})
    clock: str = field(default="lockstep", metadata={"choices": CLOCKS})
    tick_hz: float = field(default=100.0, metadata={"min": 0.1, "max": 100_000.0})
    deadline_s: float = field(default=2.0, metadata={"min": 0.001, "max": 3600.0})
    robots_per_process: int = field(default=1, metadata={"min": 1, "max": 100_000})
    broker_in: str = field(default="world", metadata={"choices": BROKER_HOSTS})
    router_in: str = field(default="world", metadata={"choices": ROUTER_HOSTS})
    start_timeout_s: float = field(default=120.0, metadata={"min": 1.0, "max": 3600.0})
    restart_robots: bool = False
    authenticate: bool = True
    record: bool = True
    record_every: int = field(default=25, metadata={"min": 1, "max": 10**9})
    record_rays: bool = False
    record_live: bool = False


SECTIONS: dict[str, type] = {
    "run": RunConfig,
    "world": WorldConfig,
    "robot": RobotConfig,
    "comms": CommsConfig,
}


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
        lines: list[str] = []
        for name, values in self.to_dict().items():
            lines.append(f"[{name}]")
            lines.extend(f"{k} = {toml_value(v)}" for k, v in values.items())
            lines.append("")
        return "\n".join(lines)

    def replace(self, section: str, **values: Any) -> "Config":
        """A copy with values of one section changed (validated)."""
        d = self.to_dict()
        d[section].update(values)
        return config_from_dict(d)


def toml_value(v: Any) -> str:
    """A value as a TOML literal (floats in repr form, so they read back exactly)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise TypeError(f"cannot write {v!r} to TOML")


def _type_name(t: type) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}[t]


def _check(section: str, f: dataclasses.Field, value: Any) -> Any:
    key = f"{section}.{f.name}"
    t = f.type if isinstance(f.type, type) else type(f.default)
    if t is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    meta = f.metadata
    lo, hi = meta.get("min"), meta.get("max")
    if "choices" in meta:
        allowed = ", ".join(meta["choices"])
    elif lo is not None:
        allowed = f"{_type_name(t)} from {lo} to {hi}"
    else:
        allowed = _type_name(t)
    if isinstance(value, bool) != (t is bool) or not isinstance(value, t):
        raise ConfigError(f"{key}: expected {_type_name(t)}, got {value!r}; allowed: {allowed}")
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(f"{key}: {value!r} is not allowed; allowed: {allowed}")
    if t is float and value != value:
        raise ConfigError(f"{key}: NaN is not allowed; allowed: {allowed}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(f"{key}: {value!r} is out of range; allowed: {allowed}")
    return value


def config_from_dict(nested: dict[str, Any]) -> Config:
    """Validated Config from a TOML-shaped dict; missing keys take the study's defaults."""
    if not isinstance(nested, dict):
        raise ConfigError("config: expected a table of sections")
    parts: dict[str, Any] = {}
    for section, values in nested.items():
        if section not in SECTIONS:
            raise ConfigError(f"unknown section [{section}]; allowed: {', '.join(SECTIONS)}")
        if not isinstance(values, dict):
            raise ConfigError(f"[{section}]: expected a table of keys, got {values!r}")
    for section, cls in SECTIONS.items():
        values = nested.get(section, {})
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for key in values:
            if key not in fields:
                raise ConfigError(
                    f"unknown key {section}.{key}; allowed: {', '.join(fields)}")
        checked = {k: _check(section, fields[k], v) for k, v in values.items()}
        try:
            parts[section] = cls(**checked)
        except ValueError as e:
            raise ConfigError(str(e)) from None
    return Config(**parts)


def load_toml(path: Path) -> dict[str, Any]:
    """The dict of a TOML config file; ConfigError if it is missing or not valid TOML."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"--config: no such file {path}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"--config: {path} is not valid TOML: {e}") from None
    except OSError as e:
        raise ConfigError(f"--config: cannot read {path}: {e}") from None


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
