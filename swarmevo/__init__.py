"""swarmevo: the front door (config, CLI, the inline and distributed runners, experiments)."""

__version__ = "0.1.0"
