import json
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from swarmevo.analysis.rundir import GENERATION_COLUMNS
from swarmevo.comms import broker
from swarmevo.robot.medea import RobotBatch
from swarmevo.shared import random_streams

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from swarmevo.simulation import Simulation


def small(task="foraging", selection="best", loss=0.0, seed=3, robots=20, steps=1500, latency=0):
    return config_from_dict({
        "run": {"task": task, "selection": selection, "robots": robots, "steps": steps,
                "seed": seed},
        "world": {"width": 500.0, "height": 400.0, "food": 40},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40},
        "comms": {"loss": loss, "latency": latency},
    })


@pytest.mark.parametrize("task", ["foraging", "navigation"])
def test_same_seed_gives_identical_records(tmp_path, task):
    cfg = small(task=task, selection="rank", loss=0.3)
    a = run_inline(cfg, tmp_path / "a")
    b = run_inline(cfg, tmp_path / "b")
    ga = (tmp_path / "a" / "generations.csv").read_bytes()
    assert ga == (tmp_path / "b" / "generations.csv").read_bytes()
    assert a["swarm_fitness"] == b["swarm_fitness"] and a["lost"] == b["lost"] > 0
    c = run_inline(small(task=task, selection="rank", loss=0.3, seed=4), tmp_path / "c")
    assert (tmp_path / "c" / "generations.csv").read_bytes() != ga
    assert a["deliveries"] > 0 and len(a["swarm_fitness"]) >= 5
    assert c["generations_complete"] > 0


def test_run_directory_contents(tmp_path):
    cfg = small(selection="tournament")
    summary = run_inline(cfg, tmp_path / "run")
    files = {p.name for p in (tmp_path / "run").iterdir()}
    assert {"config.toml", "generations.csv", "summary.json"} <= files
    assert not any(name.endswith(".tmp") for name in files)
    again = config_from_dict(tomllib.loads((tmp_path / "run" / "config.toml").read_text()))
    assert again == cfg
    on_disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert on_disk["swarm_fitness"] == summary["swarm_fitness"]
    rows = (tmp_path / "run" / "generations.csv").read_text().splitlines()
    assert rows[0] == ",".join(GENERATION_COLUMNS)
    table = np.array([[float(x) for x in r.split(",")] for r in rows[1:]])
    # F_s(g) recomputed from the rows equals the summary
    g = summary["generations_complete"]
    fs = [table[table[:, 1] == k][:, 4].sum() for k in range(g)]
    np.testing.assert_allclose(fs, summary["swarm_fitness"])
    # every robot's generations are consecutive and heard >= 1
    for r in range(20):
        gens = table[table[:, 0] == r][:, 1]
        assert gens.tolist() == list(range(len(gens)))
    assert table[:, 6].min() >= 1
    assert sorted(map(tuple, table[:, [3, 0]])) == list(map(tuple, table[:, [3, 0]]))


def split_run(cfg, k, compiled=True):
    """The inline tick order with robots hosted in batches of k (as robot processes would)."""
    sim = Simulation(cfg)
    n = cfg.run.robots
    world, broker = sim.world, sim.broker
    batches = [RobotBatch(range(i, min(i + k, n)), cfg.run.task, cfg.run.selection, cfg.robot,
                          [random_streams.robot_rng(cfg.run.seed, j) for j in range(i, min(i + k, n))],
                          n, compiled=compiled, world=cfg.world)
               for i in range(0, n, k)]
    records = []
    for tick in range(cfg.run.steps):
        for b in batches:
            sl = slice(b.ids[0], b.ids[-1] + 1)
            records += b.step_rows(tick, world.readings[sl], world.collected[sl])
        cat = lambda name: np.concatenate([np.asarray(getattr(b, name)) for b in batches])  # noqa: E731
        d = broker.route(tick, cat("broadcasting"), cat("generation"), cat("fitness"),
                         cat("genomes"), world.positions, cat("receiving"))
        for b in batches:
            b.receive(d.receivers, d.senders, d.generations, d.fitness, d.genomes)
        world.step(cat("actions"))
    return sorted(records, key=lambda r: (r.end_tick, r.robot)), cat("genomes")


def test_batch_size_and_form_change_nothing():
    cfg = small(selection="tournament", loss=0.2, steps=1200)
    whole, genomes = split_run(cfg, cfg.run.robots)
    assert len(whole) > 40
    for k, compiled in ((1, True), (7, True), (1, False), (7, False), (cfg.run.robots, False)):
        parts, g = split_run(cfg, k, compiled)
        assert parts == whole
        assert np.array_equal(g, genomes)


def test_latency_runs_and_is_deterministic(tmp_path):
    cfg = small(latency=3, loss=0.1, steps=800)
    a = run_inline(cfg, tmp_path / "a")
    b = run_inline(cfg, tmp_path / "b")
    assert a["swarm_fitness"] == b["swarm_fitness"] and a["deliveries"] > 0


def cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "swarmevo", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args, key", [
    (["--robots", "-3"], "run.robots"),
    (["--loss", "1.5"], "comms.loss"),
    (["--set", "run.task=swimming"], "run.task"),
    (["--set", "run.selection=roulette"], "run.selection"),
    (["--set", "world.width=wide"], "world.width"),
    (["--set", "robot.colour=1"], "robot.colour"),
    (["--set", "robot.evaluation_jitter=5000"], "robot.evaluation_jitter"),
    (["--set", "bogus.key=1"], "bogus"),
])
def test_bad_config_exits_2_naming_the_key_before_writing(tmp_path, args, key):
    out = tmp_path / "run"
    p = cli("run", "--mode", "inline", "--out", str(out), *args, cwd=tmp_path)
    assert p.returncode == 2
    assert key in p.stderr and "allowed" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert not out.exists() and not (tmp_path / "runs").exists()


def test_broken_toml_file_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\nrobots = 3\n")
    p = cli("run", "--config", str(bad), "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert p.returncode == 2 and "--config" in p.stderr and not (tmp_path / "o").exists()


def test_cli_inline_run_with_config_file_and_overrides(tmp_path):
    conf = tmp_path / "c.toml"
    conf.write_text(small().to_toml())
    out = tmp_path / "run"
    p = cli("run", "--mode", "inline", "--config", str(conf), "--steps", "300",
            "--set", "run.selection=random", "--out", str(out), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    resolved = tomllib.loads((out / "config.toml").read_text())
    assert resolved["run"]["steps"] == 300 and resolved["run"]["selection"] == "random"
    assert resolved["world"]["width"] == 500.0
    assert p.stderr == ""  # not a terminal: no progress bar


@pytest.mark.parametrize("task, comms, every", [
    ("foraging", {}, 1), ("navigation", {}, 1), ("foraging", {"loss": 0.2}, 1),
    ("navigation", {"loss_model": "burst", "loss": 0.4, "burst_length": 4.0}, 1),
    ("foraging", {"loss": 0.2}, 7), ("foraging", {"latency": 2, "loss": 0.1}, 5),
    ("foraging", {"latency": 2, "loss": 0.1}, 1)])
def test_the_compiled_tick_equals_the_distributed_tick_order(task, comms, every, monkeypatch):
    """Simulation.step (its compiled middle, swarmevo/tick.py, and World.advance) against the
    cores stepped one call at a time as the distributed mode does (split_run), in an arena crowded
    enough that the pair buffers, the robots' pools and the broker's uniforms read ahead grow
    (the compiled call's resumes); with latency the broker routes in Python."""
    monkeypatch.setattr(broker, "LOOKAHEAD", 16)  # many refills, and a buffer that grows
    base = small(task, "rank", robots=40, steps=900).to_dict()
    cfg = config_from_dict({**base, "world": {"width": 260.0, "height": 200.0, "food": 30},
                            "comms": {**base["comms"], "range": 400.0, **comms},
                            "robot": {"evaluation_ticks": 200, "evaluation_jitter": 190,
                                      "listening_ticks": 150, "broadcast_every": every}})
    sim = Simulation(cfg)
    records = sim.advance(cfg.run.steps)
    want, genomes = split_run(cfg, cfg.run.robots)
    assert sorted(records, key=lambda r: (r.end_tick, r.robot)) == want
    assert np.array_equal(sim.genomes, genomes)
    assert sim.robots.heard_sender.shape[1] > RobotBatch.HEARD_CAPACITY
    assert sim._middle.route == ("latency" not in comms)
    if sim._middle.route:  # the broker routed in the compiled call, and its buffers grew
        assert sim._middle._senders.size > 4 * cfg.run.robots
        if comms:
            assert sim.broker.lost > 0 and sim.broker.uniforms.size > 16
