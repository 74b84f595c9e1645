"""The main job's end: F_s per generation as a sparkline and the command to open the recording;
robot processes by core count when run.robots_per_process is 0 (the default)."""

import subprocess
import sys
from pathlib import Path

from swarmevo.shared.runconfig import RunConfig

from swarmevo.cli import SPARKS, sparkline
from swarmevo.config import config_from_dict
from swarmevo.launcher import robot_groups, robots_per_process


def test_the_sparkline_rises_with_fitness_from_zero():
    assert sparkline([0.0, 35.0, 70.0]) == SPARKS[0] + SPARKS[4] + SPARKS[-1]
    assert sparkline([70.0, 62.0]) == SPARKS[-1] + SPARKS[6]
    assert sparkline([0.0, 0.0]) == SPARKS[0] * 2


def test_robot_processes_follow_the_cores_unless_set():
    run = RunConfig(robots=50)
    assert run.robots_per_process == 0
    assert robots_per_process(run, cores=2) == 25
    assert robots_per_process(run, cores=3) == 17
    assert robot_groups(50, robots_per_process(run, cores=3)) == [(0, 16), (17, 33), (34, 49)]
    assert robots_per_process(RunConfig(robots=50, robots_per_process=1), cores=2) == 1


def test_the_main_job_ends_with_fs_per_generation_and_how_to_open_it(tmp_path: Path):
    cfg = config_from_dict({
        "run": {"robots": 4, "steps": 1500, "seed": 2, "record_every": 100},
        "world": {"width": 400.0, "height": 300.0, "food": 20},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40}})
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "swarmevo", "run", "--config", str(conf),
                           "--out", str(out), "--quiet"], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    spark = next(ln for ln in lines if ln.startswith("F_s per generation: "))
    assert len(spark.split()[3]) >= 4 and set(spark.split()[3]) <= set(SPARKS)
    assert lines[-1] == f"open the recording: swarmevo view {out}"
