"""Open a run's rerun recording from its configuration (shared by both runners)."""

from pathlib import Path

from analysis.recording import Recording

RECORDING_FILE = "recording.rrd"


def open_recording(doc: dict, config_toml: str, walls, out: Path) -> Recording:
    """A Recording of the run described by the TOML-shaped dict `doc` into out/recording.rrd."""
    run, world = doc["run"], doc["world"]
    return Recording(Path(out) / RECORDING_FILE, config_toml=config_toml, walls=walls,
                     robot_radius=world.get("robot_radius", 8.0),
                     food_radius=world.get("food_radius", 4.0), n_robots=int(run["robots"]),
                     every=int(run.get("record_every", 25)),
                     record_rays=bool(run.get("record_rays", False)),
                     sensor_range=world.get("sensor_range", 64.0),
                     live=bool(run.get("record_live", False)))
