"""The inline runner's recording, read back by program."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from swarmevo.analysis.live import rrd_writer as R
from swarmevo.analysis.offline import rrd_reader as rrd

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from swarmevo.simulation import Simulation


def cfg(record=True, steps=600):
    return config_from_dict({
        "run": {"mode": "inline", "robots": 12, "steps": steps, "seed": 5, "record": record,
                "record_every": 10},
        "world": {"width": 500.0, "height": 400.0, "food": 30},
        "robot": {"evaluation_ticks": 100, "evaluation_jitter": 20, "listening_ticks": 20},
    })


def test_recording_matches_the_run_and_changes_nothing(tmp_path):
    summary = run_inline(cfg(), tmp_path / "on")
    run_inline(cfg(record=False), tmp_path / "off")
    assert (tmp_path / "on" / "generations.csv").read_bytes() == \
        (tmp_path / "off" / "generations.csv").read_bytes()
    assert not (tmp_path / "off" / "recording.rrd").exists()

    r = rrd.read(tmp_path / "on" / "recording.rrd")
    ticks, pos = r.robot_positions()
    assert ticks.tolist() == list(range(0, 601, 10))
    sim = Simulation(cfg())
    expected = []
    for t in range(601):
        if t % 10 == 0:
            expected.append(sim.world.positions.copy())
        if t < 600:
            sim.step()
    np.testing.assert_allclose(pos, np.array(expected), atol=1e-3)  # stored as float32
    assert r.swarm_fitness()[1].tolist() == summary["swarm_fitness"]
    assert len(summary["swarm_fitness"]) >= 3
    assert R.WALLS in r.static and R.WALLS not in r.temporal
    assert "[world]" in r.config_text() and "record_every = 10" in r.config_text()
    assert len(r.food_at(300)) == 30
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify",
                             str(tmp_path / "on" / "recording.rrd")], capture_output=True)
    assert verify.returncode == 0, verify.stderr
    assert json.loads((tmp_path / "on" / "summary.json").read_text())["deliveries"] > 0
