import numpy as np

from comms import random_streams
from comms.tasks import navigation_reward
from robot.config import RobotConfig
from robot.medea import RobotBatch

DEFAULT = RobotConfig()


def batch(ids, task="foraging", selection="best", config=DEFAULT, seed=1, total=None):
    return RobotBatch(ids, task, selection, config,
                      [random_streams.robot_rng(seed, i) for i in ids], total)


def test_listening_robots_command_zero_and_do_not_broadcast():
    cfg = RobotConfig(evaluation_ticks=10, evaluation_jitter=0, listening_ticks=5)
    b = batch([0, 1], config=cfg)
    sensors, odo, col = np.ones((2, 16)), np.zeros((2, 2)), np.zeros(2, dtype=np.int64)
    phases = []
    for t in range(30):
        b.step(t, sensors, odo, col)
        phases.append(b.evaluating.copy())
        if not b.evaluating[0]:
            assert np.all(b.actions[0] == 0.0)
        else:
            assert np.any(b.actions[0] != 0.0)
    ev = np.array(phases)[:, 0]
    # 10 evaluation ticks, 5 listening, then evaluation again
    assert ev[:10].all() and not ev[10:15].any() and ev[15:25].all() and not ev[25:30].any()


def test_generation_record_and_foraging_credit():
    cfg = RobotConfig(evaluation_ticks=10, evaluation_jitter=0, listening_ticks=3)
    b = batch([0], config=cfg)
    sensors, odo = np.ones((1, 16)), np.zeros((1, 2))
    finished = []
    for t in range(14):
        # one item collected after each of ticks 0..12 (reported at the next tick)
        finished += b.step(t, sensors, odo, np.array([1 if t > 0 else 0]))
    # credited: outcomes of the 10 evaluation actions (ticks 0..9), reported at ticks 1..10
    assert len(finished) == 1
    r = finished[0]
    assert (r.robot, r.generation, r.start_tick, r.end_tick) == (0, 0, 0, 13)
    assert r.fitness == 10.0 and r.parent == 0 and r.heard == 1
    assert b.generation[0] == 1 and b.fitness[0] == 0.0


def test_navigation_fitness_of_a_hand_built_trajectory():
    fitness, forward = np.zeros(1), np.zeros(1)
    traj = [  # (v_t, v_r, min sensor)
        (1.0, 0.0, 1.0), (0.5, 0.5, 1.0), (1.0, 0.0, 0.25), (-1.0, 0.0, 1.0), (1.0, 1.0, 1.0),
        (-0.5, 0.5, 1.0)]
    for vt, vr, m in traj:
        readings = [[1.0] * 8 + [vt, vr]]
        readings[0][3] = m
        for f, forward_only in ((fitness, False), (forward, True)):
            navigation_reward(f, [True], readings, [0], 8, forward_only)
    assert fitness[0] == 1.0 + 0.25 + 0.25 - 1.0 + 0.0 - 0.25
    assert forward[0] == 1.0 + 0.25 + 0.25 + 0.0 + 0.0 + 0.0  # backwards earns nothing


def test_heard_keeps_one_entry_per_genome_latest_fitness_wins():
    cfg = RobotConfig(evaluation_ticks=5, evaluation_jitter=0, listening_ticks=10)
    b = batch([3], config=cfg, total=10)
    s, o, c = np.ones((1, 16)), np.zeros((1, 2)), np.zeros(1, np.int64)
    for t in range(6):
        b.step(t, s, o, c)
    assert not b.evaluating[0]
    g = np.random.default_rng(0).normal(size=(4, 38))
    b.receive(np.array([3, 3, 3, 3]), np.array([1, 1, 2, 1]), np.array([0, 0, 0, 1]),
              np.array([5.0, 9.0, 2.0, 1.0]), g)
    assert b.heard_n[0] == 3
    assert b.heard_fitness[0, :3].tolist() == [9.0, 2.0, 1.0]
    # NaN genomes, NaN fitness and unknown receivers are rejected, never adopted
    bad = g[:2].copy()
    bad[0, 4] = np.nan
    b.receive(np.array([3, 3, 99]), np.array([5, 6, 7]), np.array([0, 0, 0]),
              np.array([1.0, np.inf, 1.0]), np.vstack([bad, g[:1]]))
    assert b.heard_n[0] == 3 and b.rejected == 3
    finished = []
    for t in range(6, 20):
        finished += b.step(t, s, o, c)
    r = finished[0]
    assert r.heard == 4 and r.parent == 1  # best: sender 1 gen 0 at fitness 9


def test_heard_capacity_grows():
    cfg = RobotConfig(evaluation_ticks=2, evaluation_jitter=0, listening_ticks=50)
    b = batch([0], config=cfg, total=100)
    s, o, c = np.ones((1, 16)), np.zeros((1, 2)), np.zeros(1, np.int64)
    for t in range(3):
        b.step(t, s, o, c)
    n = 40
    b.receive(np.zeros(n, np.int64), np.arange(1, n + 1), np.zeros(n, np.int64),
              np.arange(n, dtype=float), np.ones((n, 38)))
    assert b.heard_n[0] == n and b.heard_sender[0, :n].tolist() == list(range(1, n + 1))


def test_isolated_robot_mutates_its_own_genome():
    cfg = RobotConfig(evaluation_ticks=3, evaluation_jitter=0, listening_ticks=2, sigma=0.1)
    b = batch([0], config=cfg)
    before = b.genomes[0].copy()
    s, o, c = np.ones((1, 16)), np.zeros((1, 2)), np.zeros(1, np.int64)
    finished = []
    for t in range(6):
        finished += b.step(t, s, o, c)
    assert finished[0].parent == 0
    delta = b.genomes[0] - before
    assert np.all(delta != 0) and np.abs(delta).max() < 1.0


def test_chosen_rank_is_the_rank_of_the_selected_entry():
    cfg = RobotConfig(evaluation_ticks=4, evaluation_jitter=0, listening_ticks=2)
    for selection, ranks in (("best", {1}), ("random", {1, 2, 3, 4})):
        seen = set()
        for seed in range(40):
            b = batch([0], selection=selection, config=cfg, seed=seed, total=4)
            sensors, odo = np.ones((1, 16)), np.zeros((1, 2))
            finished = []
            for t in range(7):
                finished += b.step(t, sensors, odo, np.array([1]))
                if not b.evaluating[0]:
                    # own fitness is 4 (one item per credited tick); heard: 9, 2, 5
                    b.receive(np.zeros(3, dtype=np.int64), np.array([1, 2, 3]), np.zeros(3, dtype=np.int64),
                              np.array([9.0, 2.0, 5.0]), np.zeros((3, 38)))
            (r,) = finished
            fitness_of = {0: 4.0, 1: 9.0, 2: 2.0, 3: 5.0}
            pool = list(fitness_of.values())
            assert r.heard == 4
            assert r.chosen_rank == 1 + sum(f > fitness_of[r.parent] for f in pool)
            seen.add(r.chosen_rank)
        assert seen == ranks
