import numpy as np
from swarmevo.robot import behaviour
from swarmevo.robot.config import RobotConfig
from swarmevo.robot.medea import RobotBatch
from swarmevo.shared import random_streams
from swarmevo.shared.generation import PoolEntry
from swarmevo.shared.tasks import navigation_reward
from swarmevo.world.config import WorldConfig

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


def test_behaviour_descriptors_of_a_hand_built_trajectory():
    """Four credited ticks of (v_t, v_r, obstacle minimum); max_speed 2, max_turn 90 degrees, so
    the dead-reckoned path is: 2 east, turn left, 1 north, -2 (backwards) north, turn right."""
    cfg = RobotConfig(evaluation_ticks=4, evaluation_jitter=0, listening_ticks=2)
    world = WorldConfig(max_speed=2.0, max_turn_deg=90.0)
    for compiled in (True, False):
        b = RobotBatch([0], "navigation", "best", cfg, [random_streams.robot_rng(1, 0)], 1,
                       compiled=compiled, world=world)
        ticks = [(0.0, 0.0, 1.0), (1.0, 1.0, 0.5), (0.5, 0.0, 1.0), (-1.0, -1.0, 0.0),
                 (0.0, 0.0, 1.0), (0.0, 0.0, 1.0), (0.0, 0.0, 1.0)]
        finished = []
        for t, (vt, vr, m) in enumerate(ticks):  # tick 0's readings credit nothing
            sensors = np.ones((1, 8))
            sensors[0, 5] = m
            finished += b.step(t, sensors, np.array([[vt, vr]]), np.zeros(1, np.int64))
        (r,) = finished
        assert r.end_tick == 6 and r.parent == 0 and r.parent_generation == 0 and r.pool == ()
        # credited ticks 1..4: (1, 1, .5), (.5, 0, 1), (-1, -1, 0), (0, 0, 1)
        assert r.path == 2.0 + 1.0 + 2.0 + 0.0
        # east 2, then heading north: +1, then -2 north: net (2, -1)
        assert abs(r.displacement - np.hypot(2.0, -1.0)) < 1e-12
        assert r.backward == 0.25 and r.mean_vr == 0.0 and r.mean_abs_vr == 0.5
        assert r.flip_rate == 0.0  # 1, 0, -1, 0: the sign never flips between neighbours
        assert r.min_obstacle == (0.5 + 1.0 + 0.0 + 1.0) / 4


def test_flip_rate_counts_sign_changes_between_consecutive_ticks():
    sums = np.zeros((1, behaviour.SLOTS))
    for v_r in (0.5, -0.5, -0.25, 0.75, 0.1):
        behaviour.observe(sums, [True], [[1.0] * 8 + [1.0, v_r]], 8, 8, 1.0, 0.1)
    assert behaviour.describe(sums[0])["flip_rate"] == 2 / 4


def test_pool_and_parent_generation_name_the_genome_selected():
    cfg = RobotConfig(evaluation_ticks=4, evaluation_jitter=0, listening_ticks=2)
    for seed in range(10):
        b = batch([0], selection="random", config=cfg, seed=seed, total=4)
        finished = []
        for t in range(7):
            finished += b.step(t, np.ones((1, 16)), np.zeros((1, 2)), np.array([1]))
            if not b.evaluating[0]:
                b.receive(np.zeros(2, dtype=np.int64), np.array([2, 3]), np.array([7, 4]),
                          np.array([9.0, 2.0]), np.zeros((2, 38)))
        (r,) = finished
        assert r.pool == (PoolEntry(2, 7, 9.0), PoolEntry(3, 4, 2.0))
        assert (r.parent, r.parent_generation) in {(0, 0), (2, 7), (3, 4)}
        assert r.pool_rows()[-1] == (0, 0, 0, 0, 4.0)


def test_an_inactive_isolated_robot_waits_still_until_it_hears_a_genome():
    cfg = RobotConfig(evaluation_ticks=4, evaluation_jitter=0, listening_ticks=2,
                      isolated="inactive")
    b = batch([0], config=cfg, total=2)
    finished = []
    for t in range(20):
        finished += b.step(t, np.ones((1, 16)), np.zeros((1, 2)), np.array([0]))
        if t >= 4:
            assert not b.evaluating[0] and np.all(b.actions[0] == 0.0)
    assert finished == []  # ticks 4..19 listening: nothing heard, no selection
    b.receive(np.zeros(1, dtype=np.int64), np.array([1]), np.array([3]), np.array([9.0]),
              np.ones((1, 38)))
    (r,) = b.step(20, np.ones((1, 16)), np.zeros((1, 2)), np.array([0]))
    assert r.end_tick == 20 and (r.parent, r.parent_generation) == (1, 3) and r.heard == 2
    assert b.evaluating[0]
    keep = batch([0], config=RobotConfig(evaluation_ticks=4, evaluation_jitter=0,
                                         listening_ticks=2), total=2)
    done = []
    for t in range(7):
        done += keep.step(t, np.ones((1, 16)), np.zeros((1, 2)), np.array([0]))
    assert [(r.end_tick, r.parent) for r in done] == [(6, 0)]  # the article's rule keeps its own
