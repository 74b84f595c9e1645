"""The run section and the rules every config section is read by, for the CLI and every node.

A section is a frozen dataclass whose fields carry their default and, in `metadata`, what is
allowed: "min"/"max" for numbers, or "choices" (a tuple of names, or a callable returning them,
asked at validation time so names registered later count). `section_from_dict` checks a TOML
table against it; a bad value raises ConfigError naming the key (section.key) and what is
allowed. comms/runfile.py composes the sections into the run's Config and its validator
(config_from_dict), through which the CLI and every node read the run file.
"""

import dataclasses
import importlib
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from swarmevo.shared import tasks

MODES = ("inline", "distributed")
CLOCKS = ("lockstep", "realtime")
BROKER_HOSTS = ("world", "separate")
ROUTER_HOSTS = ("world", "launcher")
SECTION_NAMES = ("run", "world", "robot", "comms")
"""The sections of a run file, in the order they are written."""


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the key."""


@dataclass(frozen=True)
class RunConfig:
    """What to run: mode, task, selection method, swarm size, length and seed; and, for the
    distributed mode, the clock, the lockstep deadline, robots per process and the broker's host.

    `selection` names a method of shared.selection's registry, which this module cannot see: the
    one validator (comms.runfile.config_from_dict) checks it, for the CLI and, before it joins,
    every node.
    crash_rate, crash_downtime, crash_restart: scheduled robot crashes (shared/faults.py): each
    live robot fails with probability crash_rate a tick; with crash_restart it comes back
    crash_downtime ticks later as a new life with a fresh random genome, else it stays down.
    `plugins` names modules (comma-separated) that every process of the run imports before it
    checks the rest of the run file, so that the selection methods and tasks they register are
    known everywhere."""

    mode: str = field(default="distributed", metadata={"choices": MODES})
    task: str = field(default="foraging", metadata={"choices": lambda: tuple(tasks.TASKS)})
    selection: str = "best"  # a name in shared.selection's registry: checked where it is known
    robots: int = field(default=50, metadata={"min": 1, "max": 65_535})
    steps: int = field(default=22_000, metadata={"min": 1, "max": 2**32 - 2})
    seed: int = field(default=0, metadata={"min": 0, "max": 2**63 - 1})
    clock: str = field(default="lockstep", metadata={"choices": CLOCKS})
    tick_hz: float = field(default=100.0, metadata={"min": 0.1, "max": 100_000.0})
    deadline_s: float = field(default=2.0, metadata={"min": 0.001, "max": 3600.0})
    robots_per_process: int = field(default=0, metadata={"min": 0, "max": 100_000})  # 0: by cores
    broker_in: str = field(default="world", metadata={"choices": BROKER_HOSTS})
    router_in: str = field(default="world", metadata={"choices": ROUTER_HOSTS})
    start_timeout_s: float = field(default=120.0, metadata={"min": 1.0, "max": 3600.0})
    restart_robots: bool = False
    crash_rate: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    crash_downtime: int = field(default=200, metadata={"min": 1, "max": 2**32 - 2})
    crash_restart: bool = True
    authenticate: bool = True
    message_tags: bool = False
    record: bool = True
    record_every: int = field(default=25, metadata={"min": 1, "max": 10**9})
    record_rays: bool = False
    record_live: bool = False
    plugins: str = ""  # modules every process imports first (import_plugins)

    def __post_init__(self) -> None:
        if self.crash_rate > 0 and self.mode == "distributed" and self.robots_per_process > 1:
            raise ValueError(f"run.robots_per_process: {self.robots_per_process} is not allowed "
                             "with run.crash_rate > 0 (a scheduled crash kills its robot's "
                             "process); allowed: 1, or 0 (chosen)")

    @property
    def lockstep(self) -> bool:
        return self.clock == "lockstep"

    @property
    def lives(self) -> bool:
        """Whether a robot can live more than one life (restarts; shared/faults.py), so that
        generations.csv names each row's life (`incarnation`)."""
        return self.restart_robots or (self.crash_rate > 0 and self.crash_restart)


NEUTRAL_KEYS = ("run.mode", "run.robots_per_process", "run.broker_in", "run.router_in",
                "run.start_timeout_s", "run.authenticate", "run.record", "run.record_every",
                "run.record_rays", "run.record_live")
"""Keys that never change a run's records (generations.csv, F_s): lockstep distributed runs give
inline's records whatever their process layout; the recording options write only the .rrd.
Runs that differ only in these are the same run (sweeps reuse them, analysis groups them)."""

T = TypeVar("T")
_PLUGINS = next(f for f in dataclasses.fields(RunConfig) if f.name == "plugins")


def choices(f: dataclasses.Field) -> tuple[str, ...] | None:
    """The names a field allows (its metadata "choices", called if callable), or None."""
    allowed = f.metadata.get("choices")
    if allowed is None:
        return None
    return tuple(allowed() if callable(allowed) else allowed)


def _type_name(t: type) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}[t]


def check(section: str, f: dataclasses.Field, value: Any) -> Any:
    """`value` for field `f` of `section` if allowed (an int given for a float is converted),
    else ConfigError naming section.key and what is allowed."""
    key = f"{section}.{f.name}"
    t = f.type if isinstance(f.type, type) else type(f.default)
    if t is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    meta = f.metadata
    names = choices(f)
    lo, hi = meta.get("min"), meta.get("max")
    if names is not None:
        allowed = ", ".join(names)
    elif lo is not None:
        allowed = f"{_type_name(t)} from {lo} to {hi}"
    else:
        allowed = _type_name(t)
    if isinstance(value, bool) != (t is bool) or not isinstance(value, t):
        raise ConfigError(f"{key}: expected {_type_name(t)}, got {value!r}; allowed: {allowed}")
    if names is not None and value not in names:
        raise ConfigError(f"{key}: {value!r} is not allowed; allowed: {allowed}")
    if t is float and value != value:
        raise ConfigError(f"{key}: NaN is not allowed; allowed: {allowed}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(f"{key}: {value!r} is out of range; allowed: {allowed}")
    return value


def section_from_dict(section: str, cls: Callable[..., T], values: dict[str, Any]) -> T:
    """The validated `cls` of one TOML table; missing keys take their defaults."""
    if not isinstance(values, dict):
        raise ConfigError(f"[{section}]: expected a table of keys, got {values!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in values:
        if key not in fields:
            raise ConfigError(f"unknown key {section}.{key}; allowed: {', '.join(fields)}")
    checked = {k: check(section, fields[k], v) for k, v in values.items()}
    try:
        return cls(**checked)
    except ValueError as e:  # a rule across fields (__post_init__); its message names the key
        raise ConfigError(str(e)) from None


def import_plugins(text: str) -> None:
    """Import the modules named (comma-separated) in run.plugins; ConfigError if one fails."""
    for name in (n.strip() for n in text.split(",")):
        if not name:
            continue
        try:
            importlib.import_module(name)
        except Exception as e:  # any failure of the user's module is a bad config value
            raise ConfigError(f"run.plugins: cannot import {name!r} ({type(e).__name__}: {e}); "
                              "allowed: comma-separated names of importable modules") from None


def sections_from_dict(nested: dict[str, Any], sections: dict[str, type]) -> dict[str, Any]:
    """The validated sections named in `sections`, from a TOML-shaped dict. Every table must be
    one of SECTION_NAMES; those not in `sections` (another component's) are left unread. The
    run's plugins are imported first."""
    if not isinstance(nested, dict):
        raise ConfigError("config: expected a table of sections")
    for section, values in nested.items():
        if section not in SECTION_NAMES:
            raise ConfigError(f"unknown section [{section}]; allowed: {', '.join(SECTION_NAMES)}")
        if not isinstance(values, dict):
            raise ConfigError(f"[{section}]: expected a table of keys, got {values!r}")
    plugins = nested.get("run", {}).get("plugins", "")
    import_plugins(check("run", _PLUGINS, plugins))
    return {name: section_from_dict(name, cls, nested.get(name, {}))
            for name, cls in sections.items()}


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


def to_toml(sections: Iterable[tuple[str, Any]]) -> str:
    """TOML text of (name, section dataclass) pairs, every field written (read back by
    section_from_dict to equal sections)."""
    lines: list[str] = []
    for name, part in sections:
        lines.append(f"[{name}]")
        lines.extend(f"{k} = {toml_value(v)}" for k, v in dataclasses.asdict(part).items())
        lines.append("")
    return "\n".join(lines)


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
