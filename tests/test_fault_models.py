"""Fault models shared by both modes: scheduled crashes (shared/faults.py) and the broadcast period
(robot.broadcast_every); the burst loss model's tests are in test_broker_models.py."""

import csv
from pathlib import Path

import numpy as np
import pytest
from swarmevo.shared import faults, random_streams

from swarmevo.config import ConfigError, config_from_dict
from swarmevo.inline import run_inline
from swarmevo.launcher import run_distributed
from swarmevo.simulation import Simulation


def small(steps: int = 900, robots: int = 6, run: dict | None = None, robot: dict | None = None,
          comms: dict | None = None):
    return config_from_dict({
        "run": {"robots": robots, "steps": steps, "seed": 2, "record": False,
                "selection": "tournament", **(run or {})},
        "world": {"width": 260.0, "height": 200.0, "food": 20},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40,
                  **(robot or {})},
        "comms": comms or {},
    })


def test_lives_have_the_asked_mean_length_and_downtime():
    """A life lasts Geometric(crash_rate) ticks: over many robots the mean life is 1 / rate
    within 3 standard errors; each next life starts crash_downtime ticks after the crash."""
    run = small(steps=10**6, robots=400, run={"crash_rate": 0.002, "crash_downtime": 70}).run
    ended = []
    for i in range(run.robots):
        lives = faults.lives(run, i)
        assert lives[0].start == 0
        for a, b in zip(lives, lives[1:], strict=False):
            assert b.start == a.crash + 70
            ended.append(a.crash - a.start)
    ended = np.array(ended)
    assert ended.size > 10_000 and ended.min() >= 1
    assert abs(ended.mean() - 500) <= 3 * ended.std(ddof=1) / np.sqrt(ended.size)
    assert faults.lives(run, 3) == faults.lives(run, 3)  # from the seed alone


def test_without_restart_a_robot_crashes_once_and_without_a_rate_never():
    run = small(steps=5000, run={"crash_rate": 0.01, "crash_restart": False}).run
    assert all(len(faults.lives(run, i)) == 1 and faults.lives(run, i)[0].crash is not None
               for i in range(run.robots))
    assert not run.lives
    assert faults.lives(small().run, 0) == [faults.Life(0, None)] and faults.events(small().run) == {}


def test_a_crashed_robot_is_still_silent_and_deaf_and_comes_back_as_a_new_life():
    cfg = small(steps=3000, run={"crash_rate": 0.001, "crash_downtime": 150},
                comms={"range": 400.0})
    sim = Simulation(cfg)
    events = faults.events(cfg.run)
    robot, life = next((r, k) for t, e in events.items() for r, k in e if k > 0)
    down = faults.lives(cfg.run, robot)[life - 1].crash
    sim.advance(down)
    for _ in range(150):
        sim.step()
        assert np.array_equal(sim.robots.actions[robot], [0.0, 0.0])  # commanded still
        assert not sim.evaluating[robot] and not sim.listening[robot]
        assert not sim.robots.broadcasting[robot] and not sim.robots.receiving[robot]
        assert (sim.deliveries.receivers != robot).all() and (sim.deliveries.senders != robot).all()
    assert sim.robots.heard_n[robot] == 0
    fresh = random_streams.robot_rng(cfg.run.seed, robot, life).uniform(
        -cfg.robot.init_range, cfg.robot.init_range, sim.genomes.shape[1])
    sim.step()  # its new life's first tick
    assert np.array_equal(sim.genomes[robot], fresh)
    assert sim.evaluating[robot] and sim.generation[robot] == 0


def test_inline_records_name_each_rows_life(tmp_path: Path):
    cfg = small(steps=4000, run={"crash_rate": 0.0008, "crash_downtime": 50})
    run_inline(cfg, tmp_path / "run", progress=False)
    with open(tmp_path / "run" / "generations.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows and "incarnation" in rows[0]
    for r in range(cfg.run.robots):
        mine = [(int(x["incarnation"]), int(x["generation"])) for x in rows if int(x["robot"]) == r]
        for (life, g), (life2, g2) in zip(mine, mine[1:], strict=False):
            assert (life2, g2) in ((life, g + 1), (life + 1, 0))
    assert max(int(x["incarnation"]) for x in rows) >= 1


def test_broadcast_every_k_ticks_of_an_evaluation():
    """With broadcast_every = k an evaluating robot broadcasts on its evaluation's first tick and
    every k-th after: the broker counts about 1/k of the evaluating robot-ticks."""
    counts = {}
    for k in (1, 10):
        sim = Simulation(small(steps=1000, robot={"broadcast_every": k}))
        evaluating = broadcasting = 0
        for _ in range(1000):
            sim.step()
            b = np.asarray(sim.robots.broadcasting)
            e = sim.evaluating
            assert not (b & ~e).any()
            t = sim.tick - 1
            assert np.array_equal(b, e & ((t - np.asarray(sim.robots.start_tick)) % k == 0))
            evaluating += int(e.sum())
            broadcasting += int(b.sum())
        counts[k] = (sim.broker.broadcasts, broadcasting, evaluating)
    assert counts[1][0] == counts[1][1] == counts[1][2]
    assert counts[10][0] == counts[10][1] and 0.09 < counts[10][1] / counts[10][2] < 0.12


@pytest.mark.parametrize("faulty", [
    {"run": {"crash_rate": 0.0015, "crash_downtime": 30}, "robot": {"broadcast_every": 3},
     "comms": {"loss_model": "burst", "loss": 0.3, "burst_length": 5.0}},
    {"run": {"crash_rate": 0.001, "crash_restart": False}},
], ids=["restart-period-burst", "stay-down"])
def test_lockstep_distributed_under_a_crash_schedule_equals_inline(tmp_path: Path, faulty):
    """The same seeded schedule: inline simulates it; distributed, each robot's process SIGKILLs
    itself at its crash tick, the launcher starts its next incarnation, and the world admits it
    at its next life's first tick. Same records, same counts."""
    cfg = small(**faulty)
    events = faults.events(cfg.run)
    crashes = sum(1 for e in events.values() for _, k in e if k < 0)
    assert crashes >= 2
    inline = run_inline(cfg, tmp_path / "inline", progress=False)
    dist = run_distributed(cfg, tmp_path / "dist", progress=False)
    for name in ("generations.csv", "pools.csv"):
        a = (tmp_path / "inline" / name).read_bytes()
        assert a.count(b"\n") > 5
        assert a == (tmp_path / "dist" / name).read_bytes(), name
    assert dist["ok"], dist.get("failure")
    for key in ("broadcasts", "deliveries", "lost", "swarm_fitness"):
        assert dist[key] == inline[key], key
    assert inline["deliveries"] > 0
    assert sum(1 for c in dist["exit_codes"].values() if c == -9) == crashes
    restarts = sum(dist["restarts"].values())
    assert restarts == (sum(1 for e in events.values() for _, k in e if k > 0))


def test_crash_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="run.robots_per_process"):
        config_from_dict({"run": {"crash_rate": 0.01, "robots_per_process": 2}})
    with pytest.raises(ConfigError, match="run.crash_rate"):
        config_from_dict({"run": {"crash_rate": 1.5}})
    with pytest.raises(ConfigError, match="robot.broadcast_every"):
        config_from_dict({"robot": {"broadcast_every": 0}})
