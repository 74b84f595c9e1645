"""Random streams of a run, all derived from the one run seed (part of the run contract).

world: SeedSequence(seed, spawn_key=(0,)), broker: (1,), robot i: (2, i); robot i restarted as
incarnation k > 0: (3, i, k); robot i's crash schedule (shared/faults.py): (4, i). A robot
process on any host derives its own generator from the run seed, its id and its incarnation
alone.
"""

import numpy as np

WORLD, BROKER, ROBOTS, RESTARTED, CRASHES = 0, 1, 2, 3, 4


def generator(seed: int, *key: int) -> np.random.Generator:
    """PCG64 generator for the stream `key` of the run seeded with `seed`."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key)))


def world_rng(seed: int) -> np.random.Generator:
    return generator(seed, WORLD)


def broker_rng(seed: int) -> np.random.Generator:
    return generator(seed, BROKER)


def robot_rng(seed: int, robot: int, incarnation: int = 0) -> np.random.Generator:
    if incarnation:
        return generator(seed, RESTARTED, robot, incarnation)
    return generator(seed, ROBOTS, robot)


def crash_rng(seed: int, robot: int) -> np.random.Generator:
    return generator(seed, CRASHES, robot)
