"""Selection operators over a local population, registered by name.

An operator is one function `select(fitness, rng, **params) -> index of the chosen genome`:
`fitness` is a 1-D array with at least one entry (the robot's own genome always competes, last),
`rng` the robot's own generator, `params` taken from the robot config by the method's `params`
function. Its `rank_law(n, params)` (optional) gives the probability of choosing the i-th fittest
of n entries of distinct fitness, i = 1..n: the selection pressure the operator promises, which
`swarmevo analyze` sets against the pressure realised in a run.

Built in, strongest to weakest pressure as the study orders them: best, rank, tournament,
random. To add a method, register it (in your own module, named in run.plugins):

    @register("elite", params=lambda config: {"k": config.tournament_k})
    def select_elite(fitness, rng, k): ...
"""

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from math import comb

import numpy as np
from swarmevo.robot.config import RobotConfig
from swarmevo.shared.runconfig import ConfigError

Selection = Callable[[np.ndarray, np.random.Generator], int]


@dataclass(frozen=True)
class Method:
    """A registered selection method."""

    name: str
    select: Callable[..., int]
    params: Callable[[RobotConfig], dict]
    rank_law: Callable[[int, dict], np.ndarray] | None = None


METHODS: dict[str, Method] = {}
"""Every selection method by name, in registration order."""


def register(name: str, params: Callable[[RobotConfig], dict] | None = None,
             rank_law: Callable[[int, dict], np.ndarray] | None = None) -> Callable:
    """Decorator: register `select` as the method `name` (see the module docstring)."""
    def add(select: Callable[..., int]) -> Callable[..., int]:
        METHODS[name] = Method(name, select, params or (lambda config: {}), rank_law)
        return select
    return add


def names() -> tuple[str, ...]:
    """The registered methods' names (the allowed values of run.selection)."""
    return tuple(METHODS)


def method(name: str) -> Method:
    """The method called `name`; ConfigError naming run.selection and the allowed names."""
    found = METHODS.get(name)
    if found is None:
        raise ConfigError(f"run.selection: {name!r} is not allowed; allowed: {', '.join(METHODS)}")
    return found


def selection(name: str, config: RobotConfig) -> Selection:
    """The operator called `name` with its parameters from `config` bound: (fitness, rng) -> int."""
    m = method(name)
    return partial(m.select, **m.params(config))


def rank_probabilities(n: int) -> np.ndarray:
    """P(i-th best) = (n + 1 - i) / (n (n + 1) / 2), i = 1..n."""
    return (n - np.arange(n)) / (n * (n + 1) / 2)


@register("best", rank_law=lambda n, params: np.eye(1, n)[0])
def select_best(fitness: np.ndarray, rng: np.random.Generator) -> int:
    """The fittest entry; ties broken uniformly at random."""
    top = np.flatnonzero(fitness == fitness.max())
    if top.size == 1:
        return int(top[0])
    return int(top[rng.integers(top.size)])


@register("rank", rank_law=lambda n, params: rank_probabilities(n))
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


def tournament_law(n: int, params: dict) -> np.ndarray:
    """The i-th best wins a tournament of m = min(k, n) distinct entrants when it is drawn and
    the m - 1 others are all worse: C(n - i, m - 1) / C(n, m)."""
    m = min(params["k"], n)
    return np.array([comb(n - i, m - 1) for i in range(1, n + 1)]) / comb(n, m)


@register("tournament", params=lambda config: {"k": config.tournament_k}, rank_law=tournament_law)
def select_tournament(fitness: np.ndarray, rng: np.random.Generator, k: int = 2) -> int:
    """k entries drawn uniformly without replacement (all of them if fewer); the fittest wins.

    The entrants come in random order (numpy shuffles a sample without replacement) and the
    first fittest of them wins, so a tie among entrants is broken uniformly at random."""
    m = min(k, fitness.size)
    entrants = rng.choice(fitness.size, size=m, replace=False)
    return int(entrants[np.argmax(fitness[entrants])])


@register("random", rank_law=lambda n, params: np.full(n, 1.0 / n))
def select_random(fitness: np.ndarray, rng: np.random.Generator) -> int:
    """Uniform over the local population, fitness ignored (the original mEDEA)."""
    return int(rng.integers(fitness.size))


STUDY = names()
"""The four methods the study compares, strongest pressure first (the built-ins)."""
