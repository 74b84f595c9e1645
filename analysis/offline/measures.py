"""Measures of one run, computed after the run from its swarm fitness series.

`swarm_fitness` is F_s(g) for g = 0, 1, ..., G-1: only the generations that
every robot of the swarm completed (summary.json's "swarm_fitness"), cut by the
report to its condition's horizon, so that every run of a comparison has the
same G. Generations are numbered from 0.

Indexing rule for "the last 8 % of generations" and "92 % of the generations"
(one rule for both, so f_b is the first value of the f_c window):

    window_start(G) = floor(92 * G / 100)      (integer arithmetic, no rounding
                                                error: G = 250 gives 230)
    f_c = mean(F_s[window_start(G):])           (G = 250: generations 230..249,
                                                 20 generations = 8 %)
    f_b = F_s[window_start(G)]

The window is never empty for G >= 1 (window_start(G) <= G - 1).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

TARGET_FRACTION = 0.8
WINDOW_PERCENT = 92
MEASURES = ("f_c", "f_b", "g_f", "f_a")


def window_start(generations: int) -> int:
    """First generation of the f_c window: floor(0.92 * G), exactly."""
    if generations < 1:
        raise ValueError("a run needs at least one complete generation")
    return WINDOW_PERCENT * generations // 100


def _series(swarm_fitness: Sequence[float] | np.ndarray) -> np.ndarray:
    series = np.asarray(swarm_fitness, dtype=float)
    if series.ndim != 1 or series.size == 0:
        raise ValueError("swarm_fitness must be a non-empty 1-D series")
    return series


def average_accumulated(swarm_fitness: Sequence[float] | np.ndarray) -> float:
    """f_c: mean F_s over the last 8 % of generations (see module docstring)."""
    series = _series(swarm_fitness)
    return float(series[window_start(series.size):].mean())


def fixed_budget(swarm_fitness: Sequence[float] | np.ndarray) -> float:
    """f_b: F_s at 92 % of the generations, the first generation of the f_c window."""
    series = _series(swarm_fitness)
    return float(series[window_start(series.size)])


def target(runs: Sequence[Sequence[float] | np.ndarray]) -> float:
    """f_t: 80 % of the highest F_s over all the given runs (every method's runs of one
    condition, cut to its horizon)."""
    peaks = [_series(run).max() for run in runs]
    if not peaks:
        raise ValueError("the target needs at least one run")
    return TARGET_FRACTION * float(max(peaks))


def time_to_target(swarm_fitness: Sequence[float] | np.ndarray, f_t: float) -> int:
    """g_f: first generation (0-based) with F_s >= f_t; the last one (G-1) if never."""
    series = _series(swarm_fitness)
    reached = np.flatnonzero(series >= f_t)
    return int(reached[0]) if reached.size else series.size - 1


def above_target(swarm_fitness: Sequence[float] | np.ndarray, f_t: float) -> float:
    """f_a: sum over generations of max(0, F_s(g) - f_t)."""
    series = _series(swarm_fitness)
    return float(np.maximum(series - f_t, 0.0).sum())


def initial_level(swarm_fitness: Sequence[float] | np.ndarray) -> float:
    """f_0: mean F_s over the first generations, as many as the f_c window holds; not one of
    the study's measures: f_c - f_0 says whether, and how much, a run learned."""
    series = _series(swarm_fitness)
    return float(series[:series.size - window_start(series.size)].mean())


def reached(swarm_fitness: Sequence[float] | np.ndarray, f_t: float) -> bool:
    """Whether F_s reaches the target in some generation (g_f is then a real first time)."""
    return bool((_series(swarm_fitness) >= f_t).any())


def run_measures(swarm_fitness: Sequence[float] | np.ndarray, f_t: float) -> dict[str, float]:
    """The four measures of one run against its condition's target, keyed as in MEASURES, with
    f_0 and whether the target is reached beside them."""
    return {
        "f_c": average_accumulated(swarm_fitness),
        "f_b": fixed_budget(swarm_fitness),
        "g_f": time_to_target(swarm_fitness, f_t),
        "f_a": above_target(swarm_fitness, f_t),
        "f_0": initial_level(swarm_fitness),
        "reached": reached(swarm_fitness, f_t),
    }

