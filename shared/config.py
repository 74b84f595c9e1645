"""The run's configuration: the sections' dataclasses composed into Config, and the one validator
of a run file (config_from_dict: the CLI's, and every node's before it joins). The run section
and the rules every field is checked by are in shared/runconfig.py; the other sections are each
component's own config module."""

import dataclasses
from dataclasses import dataclass
from typing import Any

from swarmevo.comms.config import CommsConfig
from swarmevo.robot.config import RobotConfig
from swarmevo.shared import selection
from swarmevo.shared.runconfig import SECTION_NAMES, RunConfig, sections_from_dict, to_toml
from swarmevo.world.config import WorldConfig

SECTIONS: dict[str, type] = dict(zip(SECTION_NAMES, (RunConfig, WorldConfig, RobotConfig,
                                                      CommsConfig), strict=True))
"""Each section of a run file and its dataclass, in the order they are written."""


@dataclass(frozen=True)
class Config:
    """The fully resolved configuration of one run (swarmevo.Config, docs/api.md)."""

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
    selection method is checked against shared.selection's registry (after run.plugins)."""
    config = Config(**sections_from_dict(nested, SECTIONS))
    selection.method(config.run.selection)
    return config
