"""Selection operators over a local population: (fitness, rng) -> index of the chosen genome.

Strongest to weakest pressure: best, rank, tournament, random. `fitness` is a 1-D array with at
least one entry (the robot's own genome always competes).
"""

from collections.abc import Callable

import numpy as np

Selection = Callable[[np.ndarray, np.random.Generator], int]


def select_best(fitness: np.ndarray, rng: np.random.Generator) -> int:
    """The fittest entry; ties broken uniformly at random."""
    top = np.flatnonzero(fitness == fitness.max())
    if top.size == 1:
        return int(top[0])
    return int(top[rng.integers(top.size)])


def rank_probabilities(n: int) -> np.ndarray:
    """P(i-th best) = (n + 1 - i) / (n (n + 1) / 2), i = 1..n."""
    return (n - np.arange(n)) / (n * (n + 1) / 2)


def select_rank(fitness: np.ndarray, rng: np.random.Generator) -> int:
    """Rank-based: sort best first, pick the i-th with probability (n + 1 - i) / (n (n + 1) / 2).

    Entries of equal fitness share their ranks' probabilities equally (each gets the mean over
    the ranks the tied block occupies: the mid-rank rule of rank statistics). Without it the
    stable sort would rank tied entries in pool order, so the robot's own genome (last in the
    pool) would always lose a tie. Averaging draws nothing extra, and a pool without ties picks
    exactly as plain linear ranking does."""
    order = np.argsort(-fitness, kind="stable")
    p = rank_probabilities(fitness.size)
    ranked = fitness[order]
    tied = ranked[1:] == ranked[:-1]
    if tied.any():
        block = np.concatenate(([0], np.cumsum(~tied)))
        p = (np.bincount(block, p) / np.bincount(block))[block]
    return int(order[rng.choice(fitness.size, p=p)])


def select_tournament(fitness: np.ndarray, rng: np.random.Generator, k: int = 2) -> int:
    """k entries drawn uniformly without replacement (all of them if fewer); the fittest wins.

    The entrants come in random order (numpy shuffles a sample without replacement) and the
    first fittest of them wins, so a tie among entrants is broken uniformly at random."""
    m = min(k, fitness.size)
    entrants = rng.choice(fitness.size, size=m, replace=False)
    return int(entrants[np.argmax(fitness[entrants])])


def select_random(fitness: np.ndarray, rng: np.random.Generator) -> int:
    """Uniform over the local population, fitness ignored (the original mEDEA)."""
    return int(rng.integers(fitness.size))


SELECTIONS = ("best", "rank", "tournament", "random")


def selection(name: str, tournament_k: int = 2) -> Selection:
    """The operator called `name`, with k bound for the tournament."""
    if name == "best":
        return select_best
    if name == "rank":
        return select_rank
    if name == "tournament":
        return lambda fitness, rng: select_tournament(fitness, rng, tournament_k)
    if name == "random":
        return select_random
    raise ValueError(f"unknown selection {name!r}; allowed: {', '.join(SELECTIONS)}")
