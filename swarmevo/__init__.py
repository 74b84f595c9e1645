"""swarmevo: the front door (config, CLI, the inline and distributed runners, experiments).

The Python API (docs/api.md): swarmevo.run, swarmevo.Simulation, swarmevo.load_run,
swarmevo.load_sweep, with make_config, Table, Config and ConfigError. Each is imported on first
use, so `import swarmevo` stays cheap (no numba, pymunk, zenoh, rerun or matplotlib).
"""

from pathlib import Path
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

COMPONENT_FOLDERS = ("world", "robot", "comms", "shared", "analysis")
"""The packages swarmevo.world, ...: installed they are inside this package (pyproject.toml maps
the repository's top-level folders there); in a checkout they are those folders, found here."""
_checkout = Path(__file__).resolve().parent.parent
if not (Path(__file__).parent / "world").is_dir() and (_checkout / "world" / "__init__.py").is_file():
    __path__.append(str(_checkout))

_API = {"run": "swarmevo.api", "load_run": "swarmevo.api", "load_sweep": "swarmevo.api",
        "make_config": "swarmevo.api", "Table": "swarmevo.api", "RunResult": "swarmevo.api",
        "RunData": "swarmevo.api", "SweepData": "swarmevo.api",
        "Simulation": "swarmevo.simulation", "Config": "swarmevo.config",
        "ConfigError": "swarmevo.config"}

__all__ = ["Config", "ConfigError", "RunData", "RunResult", "Simulation", "SweepData", "Table",
           "load_run", "load_sweep", "make_config", "run"]

if TYPE_CHECKING:
    from swarmevo.api import (
        RunData,
        RunResult,
        SweepData,
        Table,
        load_run,
        load_sweep,
        make_config,
        run,
    )
    from swarmevo.config import Config, ConfigError
    from swarmevo.simulation import Simulation


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'swarmevo' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})
