"""One run, in the mode its configuration names."""

from pathlib import Path
from typing import Any

from swarmevo.config import Config


class RunFailed(RuntimeError):
    """A component the run cannot do without exited abnormally (distributed mode)."""


def run(config: Config, out: Path, progress: bool | None = False,
        zenoh_config: Path | None = None, **launch: Any) -> dict[str, Any]:
    """Perform one run into the run directory `out` (summary.json is written last).
    `zenoh_config`: a zenoh JSON5 file every session of a distributed run starts from instead
    of the built-in settings; `launch`: the launcher's external and listen (run_distributed)."""
    if config.run.mode == "inline":
        from swarmevo.inline import run_inline

        return run_inline(config, out, progress)
    from swarmevo.launcher import run_distributed

    return run_distributed(config, out, progress, zenoh_config, **launch)
