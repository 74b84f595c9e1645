"""ScalarRobots (the numpy-free tick of small robot processes) is bit-identical to RobotBatch."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from comms import random_streams
from robot.config import RobotConfig
from robot.controller import genome_size
from robot.medea import RobotBatch
from robot.scalar import ScalarRobots

CFG = RobotConfig(evaluation_ticks=40, evaluation_jitter=15, listening_ticks=9)


def make(cls, ids, task, selection, total):
    s = 16 if task == "foraging" else 8
    return cls(ids, s, task, selection, CFG, [random_streams.robot_rng(3, i) for i in ids], total)


def state(b) -> tuple:
    return (np.asarray(b.actions, dtype=float).tobytes(), np.asarray(b.fitness).tobytes(),
            list(map(int, b.generation)), list(map(bool, b.evaluating)), b.genomes.tobytes(),
            b.heard_n.tolist(), b.rejected, int(b.n_evaluating), b.heard_sender.tobytes(),
            b.heard_generation.tobytes(), b.heard_fitness.tobytes(), b.heard_genome.tobytes())


@pytest.mark.parametrize("task", ["navigation", "foraging"])
@pytest.mark.parametrize("selection", ["best", "rank", "tournament", "random"])
def test_scalar_robots_step_exactly_as_the_batch(task, selection):
    ids, total = [1, 4, 6], 8
    a, b = make(RobotBatch, ids, task, selection, total), make(ScalarRobots, ids, task,
                                                                 selection, total)
    rng = np.random.default_rng(11)
    s, genes = a.n_sensors, genome_size(a.n_sensors)
    finished = 0
    for t in range(400):
        sensors = rng.uniform(0, 1, (3, s))
        odometry = rng.uniform(-1, 1, (3, 2))
        collected = rng.integers(0, 2, 3)
        ra = a.step(t, sensors, odometry, collected)
        rb = b.step(t, sensors, odometry, collected) if t % 2 else \
            b.step_rows(t, np.hstack([sensors, odometry]).tolist(), collected.tolist())
        assert ra == rb
        finished += len(ra)
        assert state(a) == state(b), t
        listening = np.flatnonzero(~a.evaluating)
        if listening.size:
            m = 5
            receivers = np.array(ids)[rng.integers(0, 3, m)]
            senders = rng.integers(0, total, m)
            fit = rng.uniform(0, 10, m)
            fit[0] = np.nan if t % 7 == 0 else fit[0]  # rejected by both
            args = (receivers, senders, rng.integers(0, 3, m), fit, rng.normal(0, 1, (m, genes)))
            a.receive(*args)
            b.receive(*args)
            assert state(a) == state(b), t
    assert finished > 10
    assert np.array_equal(a.listening, b.listening)


RUN = """
import hashlib, numpy as np
from tests.test_scalar import make, state
from robot.medea import RobotBatch
b = make(RobotBatch, [0, 2], "navigation", "rank", 3)
rng = np.random.default_rng(5)
h = hashlib.sha256()
for t in range(300):
    b.step(t, rng.uniform(0, 1, (2, 8)), rng.uniform(-1, 1, (2, 2)), rng.integers(0, 2, 2))
    fit = rng.uniform(0, 9, 6)
    fit[0] = np.nan
    b.receive(np.array([0, 2, 2, 0, 2, 1]), rng.integers(0, 3, 6), rng.integers(0, 4, 6), fit,
              rng.normal(0, 1, (6, 22)))
    h.update(repr(state(b)).encode())
print(h.hexdigest())
"""


def test_uncompiled_kernels_match_the_compiled_ones():
    """RobotBatch with SWARMEVO_JIT=0 (its list twins of the kernels) against numba."""
    root = Path(__file__).resolve().parent.parent
    digests = [subprocess.run([sys.executable, "-c", RUN], cwd=root, capture_output=True,
                              text=True, check=True, env={**os.environ, "SWARMEVO_JIT": jit}
                              ).stdout.strip() for jit in ("0", "1")]
    assert len(digests[0]) == 64 and digests[0] == digests[1]
