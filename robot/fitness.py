"""Task fitness, computed by each robot from its own observation and odometry."""

from collections.abc import Sequence

import numpy as np

from robot.jit import ENABLED as JIT
from robot.jit import jit

TASKS = ("navigation", "foraging")
NAVIGATION = 0
FORAGING = 1


def task_code(task: str) -> int:
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(TASKS)}")
    return TASKS.index(task)


@jit
def credit(fitness: np.ndarray, credited: np.ndarray, sensors: np.ndarray, odometry: np.ndarray,
           collected: np.ndarray, task: int, n_obstacle: int, forward_only: bool) -> None:
    """Add one tick's reward to each credited robot's accumulated fitness.

    navigation: v_t (1 - |v_r|) min_i a_i, with achieved (odometry) velocities and the
    obstacle readings (v_t read as max(v_t, 0) when forward_only); foraging: food items collected.
    """
    for i in range(fitness.shape[0]):
        if not credited[i]:
            continue
        if task == 1:
            fitness[i] += collected[i]
        else:
            m = 1.0
            for j in range(n_obstacle):
                m = min(m, sensors[i, j])
            v_t = max(odometry[i, 0], 0.0) if forward_only else odometry[i, 0]
            fitness[i] += v_t * (1.0 - abs(odometry[i, 1])) * m


def navigation_row(obstacle: Sequence[float], v_t: float, v_r: float, forward_only: bool) -> float:
    """One tick's navigation reward on Python floats, as `credit` computes it (same order)."""
    m = 1.0
    for a in obstacle:
        m = min(m, a)
    if forward_only:
        v_t = max(v_t, 0.0)
    return v_t * (1.0 - abs(v_r)) * m


def _credit_lists(fitness: np.ndarray, credited: np.ndarray, sensors: np.ndarray,
                  odometry: np.ndarray, collected: np.ndarray, task: int, n_obstacle: int,
                  forward_only: bool) -> None:
    """`credit` for the uncompiled path: the same arithmetic in the same order on Python
    numbers (numpy scalars are ~10x slower), so the results are bit-identical."""
    for i, c in enumerate(credited.tolist()):
        if not c:
            continue
        if task == 1:
            fitness[i] = fitness.item(i) + collected.item(i)
        else:
            vt, vr = odometry[i].tolist()
            fitness[i] = fitness.item(i) + navigation_row(sensors[i, :n_obstacle].tolist(), vt, vr,
                                                          forward_only)


if not JIT:
    credit = _credit_lists  # noqa: F811


def navigation_reward(sensors: np.ndarray, odometry: np.ndarray, n_obstacle: int = 8) -> np.ndarray:
    """Per-tick navigation reward for a batch, in plain numpy (reference and analysis use)."""
    return odometry[:, 0] * (1.0 - np.abs(odometry[:, 1])) * sensors[:, :n_obstacle].min(axis=1)
