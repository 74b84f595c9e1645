"""The two forms of RobotBatch, run in one process: compiled (numba, arrays) and uncompiled (plain
Python, lists) step the same kernels and give the same bits."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from swarmevo.robot.config import RobotConfig
from swarmevo.robot.medea import RobotBatch
from swarmevo.shared import random_streams, tasks

CFG = RobotConfig(evaluation_ticks=40, evaluation_jitter=15, listening_ticks=9)


def make(ids, task, selection, total, compiled, config=CFG):
    return RobotBatch(ids, task, selection, config, [random_streams.robot_rng(3, i) for i in ids],
                      total, compiled=compiled)


def state(b) -> tuple:
    """Everything a batch holds, as bytes and Python values (either form)."""
    arr = np.asarray
    return (arr(b.actions, float).tobytes(), arr(b.fitness, float).tobytes(),
            arr(b.previous_t, float).tobytes(), arr(b.previous_r, float).tobytes(),
            list(map(int, b.generation)),
            list(map(int, b.remaining)), list(map(bool, b.evaluating)),
            list(map(bool, b.credited)), arr(b.genomes, float).tobytes(), list(map(int, b.heard_n)),
            b.rejected, int(b.n_evaluating), arr(b.heard_sender).tobytes(),
            arr(b.heard_generation).tobytes(), arr(b.heard_fitness, float).tobytes(),
            arr(b.heard_genome, float).tobytes())


@pytest.mark.parametrize(("task", "reward"), [("navigation", "signed"), ("navigation", "forward"),
                                            ("foraging", "signed")])
@pytest.mark.parametrize("selection", ["best", "rank", "tournament", "random"])
def test_uncompiled_batch_steps_exactly_as_the_compiled_one(task, selection, reward):
    config = RobotConfig(**{**CFG.__dict__, "navigation_reward": reward})
    ids, total = [1, 4, 6], 8
    a, b = (make(ids, task, selection, total, c, config) for c in (True, False))
    assert isinstance(a.fitness, np.ndarray) and isinstance(b.fitness, list)
    rng = np.random.default_rng(11)
    s, genes = a.n_sensors, a.n_genes
    finished = 0
    for t in range(400):
        sensors = rng.uniform(0, 1, (3, s))
        odometry = rng.uniform(-1, 1, (3, 2))
        collected = rng.integers(0, 2, 3)
        ra = a.step(t, sensors, odometry, collected)
        rb = b.step(t, sensors, odometry, collected) if t % 2 else \
            b.step_rows(t, [tuple(r) for r in np.hstack([sensors, odometry]).tolist()],
                        collected.tolist())
        assert ra == rb
        finished += len(ra)
        assert state(a) == state(b), t
        assert a.outputs() == b.outputs()
        if (~a.listening).all():
            continue
        m = 5 + t % 13  # enough, now and then, to outgrow the heard capacity
        receivers = np.array(ids)[rng.integers(0, 3, m)]
        senders = rng.integers(0, total, m)
        fit = rng.uniform(0, 10, m)
        fit[0] = np.nan if t % 7 == 0 else fit[0]  # rejected by both
        g = rng.normal(0, 1, (m, genes))
        g[1, 3] = np.inf if t % 5 == 0 else g[1, 3]
        args = (receivers, senders, rng.integers(0, 3, m), fit, g)
        a.receive(*args)
        b.receive(*args)
        assert state(a) == state(b), t
    assert finished > 10 and a.rejected > 10
    assert len(a.heard_sender[0]) > RobotBatch.HEARD_CAPACITY
    assert np.array_equal(a.listening, b.listening)


def test_the_rules_are_the_same_functions_in_both_forms():
    a, b = (make([0], "navigation", "best", 1, c) for c in (True, False))
    assert b._reward is tasks.navigation_reward
    assert a._reward.py_func is tasks.navigation_reward
    for name in ("_act", "_advance", "_hear"):
        assert getattr(a, name).py_func is getattr(b, name)


def test_an_uncompiled_batch_never_imports_numba():
    script = ("import sys\nfrom tests.test_forms import make\nb = make([0, 1], 'foraging', 'rank', 2,"
              " False)\nimport numpy as np\nfor t in range(300):\n"
              "    b.step(t, np.ones((2, 16)), np.zeros((2, 2)), np.ones(2, dtype=int))\n"
              "assert b.generation[0] > 1\nprint('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", script], cwd=Path(__file__).parents[1],
                         capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
