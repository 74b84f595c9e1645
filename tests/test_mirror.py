"""The article's robot is front/back symmetric (docs/parameters.md, "Front/back symmetry").

A disc with infinite moment, 8 rays every 45 degrees and a signed v_t: turn every heading by pi
and replace every genome g by mirror(g), and each mirrored robot reads ray k + 4 where the
original reads ray k, commands (-v_t, v_r) and so follows the same path, earning exactly the
opposite signed navigation reward. Under Random selection, which never reads fitness, the law of
the signed F_s is then symmetric about 0 at every generation.

The mirrored run equals the original in exact arithmetic only: pi is not a float, and the
controller sums the rays in another order. Robots scraping along walls amplify that rounding
about tenfold every 10 to 75 ticks, so after a few hundred to a few thousand ticks the two runs
part. A twin of the original with every heading turned by 2 pi and its genomes unchanged parts
from it at about the same tick (within 10 % for 35 of 40 seeds): this is the world's own
sensitivity to rounding, not a break of the symmetry. Over seeds 0-19 of `pair` (20 robots, the
study's arena) the mirror stays within ATOL for 86 to 1604 ticks (median 792) in navigation and
61 to 2852 (median 575) in foraging; 13 and 12 of the 20 seeds make 500 ticks. The seeds below
were picked among those that stay within ATOL for at least twice TICKS and have robot-robot as
well as wall contacts before TICKS. A broken symmetry fails them: a gene of the mirror left
unchanged at tick 0 or 1, headings turned by pi + 1e-9 in place of pi within 400 ticks.
"""

import math

import numpy as np
import pytest
from swarmevo.robot import controller
from swarmevo.shared.tasks import FORAGING, N_RAYS, NAVIGATION, Task, navigation_reward
from swarmevo.world.config import WorldConfig
from swarmevo.world.core import World

from swarmevo.config import Config
from swarmevo.simulation import Simulation

N_ROBOTS = 20
TICKS = 600
ATOL = 1e-6
HALF_TURN = N_RAYS // 2
"""Ray k + HALF_TURN points where ray k points once the heading is turned by pi."""


def ray_permutation(n_sensors: int) -> np.ndarray:
    """Index p with p[k] = the ray opposite ray k, in the same sensor group."""
    k = np.arange(n_sensors)
    return k // N_RAYS * N_RAYS + (k % N_RAYS + HALF_TURN) % N_RAYS


def mirror(genomes: np.ndarray, n_sensors: int) -> np.ndarray:
    """The genomes (..., 2 n_in) of the mirrored robots (robot/controller.py's layout).

    The mirror reads x'[k] = x[p[k]] and previous (-v_t, v_r) and must give (-v_t, v_r): the v_t
    row is negated, except the previous-v_t weight (its input is negated too); in the v_r row
    only the previous-v_t weight is. Sensor weights are permuted like the rays."""
    g = np.asarray(genomes, dtype=np.float64)
    n_in = n_sensors + 3
    p = ray_permutation(n_sensors)
    out = np.empty_like(g)
    for row, sign in ((0, -1.0), (1, 1.0)):  # row 0 gives v_t (negated), row 1 v_r (kept)
        base = row * n_in
        out[..., base:base + n_sensors] = sign * g[..., base + p]
        out[..., base + n_sensors] = sign * g[..., base + n_sensors]  # bias
        out[..., base + n_sensors + 1] = -sign * g[..., base + n_sensors + 1]  # previous v_t
        out[..., base + n_sensors + 2] = sign * g[..., base + n_sensors + 2]  # previous v_r
    return out


def turn_around(world: World) -> None:
    """Every robot's heading turned by pi, in place, positions kept."""
    for i in range(world.n):
        world.place(i, world.positions[i], world.angles[i] + math.pi)


class Swarm:
    """A world and its robots' controllers, all evaluating, run tick by tick like
    swarmevo.simulation (act on the readings, step, then credit the step's outcome)."""

    def __init__(self, world: World, genomes: np.ndarray, n_sensors: int) -> None:
        self.world, self.n_sensors = world, n_sensors
        n = world.n
        self.genomes = genomes.tolist()
        self.previous_t, self.previous_r = [0.0] * n, [0.0] * n
        self.actions = [[0.0, 0.0] for _ in range(n)]
        self.fitness = [0.0] * n
        self.evaluating = [True] * n

    def step(self) -> None:
        w = self.world
        controller.act(self.genomes, w.readings.tolist(), self.previous_t, self.previous_r,
                       self.actions, self.evaluating, self.n_sensors)
        w.step(np.array(self.actions))
        navigation_reward(self.fitness, self.evaluating, w.readings.tolist(), w.collected.tolist(),
                          self.n_sensors, False)


def pair(task: Task, seed: int) -> tuple[Swarm, Swarm]:
    """A swarm of random genomes in the study's arena, and its mirror: the same world (same
    seed, so the same positions and food), every heading turned by pi, every genome mirrored."""
    s = task.n_sensors
    genomes = np.random.default_rng([seed, 1]).uniform(-1.0, 1.0, (N_ROBOTS, task.genome_size))
    original = World(WorldConfig(), N_ROBOTS, task, np.random.default_rng(seed))
    mirrored = World(WorldConfig(), N_ROBOTS, task, np.random.default_rng(seed))
    turn_around(mirrored)
    return Swarm(original, genomes, s), Swarm(mirrored, mirror(genomes, s), s)


@pytest.mark.parametrize("task", [NAVIGATION, FORAGING], ids=lambda t: t.name)
def test_mirror_is_an_involution(task, rng):
    g = rng.uniform(-1, 1, (5, task.genome_size))
    m = mirror(g, task.n_sensors)
    assert not np.allclose(m, g)
    assert np.array_equal(mirror(m, task.n_sensors), g)


@pytest.mark.parametrize("task", [NAVIGATION, FORAGING], ids=lambda t: t.name)
def test_mirrored_controller_on_mirrored_inputs_commands_minus_v_t(task, rng):
    """One controller step, no world: readings permuted and previous v_t negated give
    (-v_t, v_r), for every robot."""
    s, n = task.n_sensors, 50
    g = rng.uniform(-1, 1, (n, task.genome_size))
    readings = rng.random((n, s + 2))
    previous_t, previous_r = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    actions, actions_m = np.zeros((n, 2)), np.zeros((n, 2))
    evaluating = np.ones(n, dtype=bool)
    mirrored_readings = readings.copy()
    mirrored_readings[:, :s] = readings[:, ray_permutation(s)]
    pt_m, pr_m = -previous_t, previous_r.copy()
    controller.act(g, readings, previous_t, previous_r, actions, evaluating, s)
    controller.act(mirror(g, s), mirrored_readings, pt_m, pr_m, actions_m, evaluating, s)
    np.testing.assert_allclose(actions_m[:, 0], -actions[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(actions_m[:, 1], actions[:, 1], rtol=0, atol=1e-12)
    assert np.abs(actions[:, 0]).max() > 0.1  # v_t far from 0, so -v_t differs from it


@pytest.mark.parametrize(("task", "seed"), [(NAVIGATION, 9), (FORAGING, 0)],
                         ids=["navigation", "foraging"])
def test_mirrored_swarm_follows_the_same_paths_with_opposite_reward(task, seed):
    """TICKS ticks of 20 robots in the study's arena: the same positions at every tick, v_t
    negated and v_r kept in the odometry, the rays permuted, the same food and collections,
    and each robot's accumulated signed navigation reward opposite. Contacts with walls and
    between robots happen, so the contact physics is covered, not only free flight."""
    a, b = pair(task, seed)
    wa, wb = a.world, b.world
    p = ray_permutation(task.n_sensors)
    assert np.array_equal(wa.positions, wb.positions) and np.array_equal(wa.food, wb.food)
    np.testing.assert_allclose(wb.sensors, wa.sensors[:, p], rtol=0, atol=ATOL)
    reach = 2 * wa.config.robot_radius + 1e-3
    touches = robot_touches = 0
    for t in range(TICKS):
        a.step()
        b.step()
        deviations = {"positions": np.abs(wb.positions - wa.positions).max(),
                      "v_t": np.abs(wb.odometry[:, 0] + wa.odometry[:, 0]).max(),
                      "v_r": np.abs(wb.odometry[:, 1] - wa.odometry[:, 1]).max(),
                      "rays": np.abs(wb.sensors - wa.sensors[:, p]).max(),
                      "reward": np.abs(np.add(b.fitness, a.fitness)).max()}
        what, deviation = max(deviations.items(), key=lambda item: item[1])
        assert deviation <= ATOL, f"tick {t}: the mirror's {what} is {deviation:.3g} away"
        if task.food:
            assert np.array_equal(wb.food, wa.food), f"tick {t}: food differs"
            assert np.array_equal(wb.collected, wa.collected), f"tick {t}: collections differ"
        touches += int((wa.sensors[:, :N_RAYS] == 0.0).sum())
        gaps = np.linalg.norm(wa.positions[:, None] - wa.positions[None], axis=-1)
        np.fill_diagonal(gaps, np.inf)
        robot_touches += int((gaps < reach).any())
    assert touches > 0 and robot_touches > 0, (touches, robot_touches)  # rays at 0: touching
    assert np.abs(a.fitness).max() > 10.0  # rewards far from 0, so "opposite" says something


def test_random_generation_0_swarm_fitness_of_the_mirror_is_opposite():
    """The consequence in a whole run (swarmevo.simulation: robots, broker, world) under Random:
    the mirrored swarm's generation-0 F_s is minus the original's, robot by robot. The jitter of
    T_e is shorter than the listening phase, so every robot has ended its evaluation before any
    robot starts generation 1, whose mutation noise the mirror does not mirror (the two runs
    agree in law from there on, not path by path). Seeds 0-11 keep such a generation 0 within
    ATOL in 9 cases; seed 4 stays within 1e-11."""
    config = Config().replace("run", mode="inline", task="navigation", selection="random",
                              robots=N_ROBOTS, seed=4)
    config = config.replace("robot", evaluation_ticks=400, evaluation_jitter=100,
                            listening_ticks=200)
    original, mirrored = Simulation(config), Simulation(config)
    turn_around(mirrored.world)
    n_sensors = NAVIGATION.n_sensors
    mirrored.robots.genomes[:] = mirror(original.robots.genomes, n_sensors)

    def generation_0(sim: Simulation) -> dict:
        records: dict = {}
        while len(records) < N_ROBOTS:
            records.update((r.robot, r) for r in sim.step() if r.generation == 0)
        return records

    ra, rb = generation_0(original), generation_0(mirrored)
    fa = np.array([ra[i].fitness for i in range(N_ROBOTS)])
    fb = np.array([rb[i].fitness for i in range(N_ROBOTS)])
    np.testing.assert_allclose(fb, -fa, rtol=0, atol=ATOL)
    assert abs(fa.sum()) > 10.0
    np.testing.assert_allclose(fb.sum(), -fa.sum(), rtol=0, atol=ATOL)
