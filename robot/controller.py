"""The recurrent neural controller.

A single layer maps inputs x = [sensor activations..., bias 1.0, previous v_t, previous v_r]
to two tanh outputs (v_t, v_r) in [-1, 1]. The genome is the weight matrix W (2, n_in) in
row-major order: genes [0, n_in) weight the inputs of v_t, genes [n_in, 2 n_in) those of v_r;
within a row the order is sensors (obstacle rays 0..7, then food rays 0..7 when foraging),
bias, previous v_t, previous v_r. Navigation: n_in = 11, 22 genes; foraging: n_in = 19, 38.
"""

import math
from collections.abc import Sequence

import numpy as np

from robot.jit import ENABLED as JIT
from robot.jit import jit

N_OUTPUTS = 2


def n_inputs(n_sensors: int) -> int:
    """Inputs of the network: sensors + bias + the two previous outputs."""
    return n_sensors + 1 + N_OUTPUTS


def genome_size(n_sensors: int) -> int:
    """Number of weights: (sensors + 1 + 2) x 2."""
    return n_inputs(n_sensors) * N_OUTPUTS


@jit
def act(genomes: np.ndarray, sensors: np.ndarray, previous: np.ndarray, active: np.ndarray,
        actions: np.ndarray) -> None:
    """Controller outputs for active robots into actions (k, 2), zero for the others.

    previous (k, 2) holds each robot's last outputs and is updated for active robots.
    """
    k, n_s = sensors.shape
    n_in = n_s + 1 + 2
    for i in range(k):
        if not active[i]:
            actions[i, 0] = 0.0
            actions[i, 1] = 0.0
            continue
        for o in range(2):
            base = o * n_in
            z = 0.0
            for j in range(n_s):
                z += genomes[i, base + j] * sensors[i, j]
            z += genomes[i, base + n_s]
            z += genomes[i, base + n_s + 1] * previous[i, 0]
            z += genomes[i, base + n_s + 2] * previous[i, 1]
            actions[i, o] = math.tanh(z)
        previous[i, 0] = actions[i, 0]
        previous[i, 1] = actions[i, 1]


def act_row(genome: Sequence[float], inputs: Sequence[float], p0: float, p1: float,
            n_sensors: int) -> list[float]:
    """One active robot's outputs on Python floats (numpy scalars are ~10x slower): the
    kernel's operations in the kernel's order, so the results are bit-identical. `inputs`
    starts with the robot's n_sensors readings (anything after them is ignored)."""
    n_in = n_sensors + 3
    out = [0.0, 0.0]
    for o in range(2):
        base = o * n_in
        z = 0.0
        for w, v in zip(genome[base:base + n_sensors], inputs, strict=False):
            z += w * v
        z += genome[base + n_sensors]
        z += genome[base + n_sensors + 1] * p0
        z += genome[base + n_sensors + 2] * p1
        out[o] = math.tanh(z)
    return out


def _act_lists(genomes: np.ndarray, sensors: np.ndarray, previous: np.ndarray, active: np.ndarray,
               actions: np.ndarray) -> None:
    """`act` for the uncompiled path, row by row with `act_row`."""
    k, n_s = sensors.shape
    for i in range(k):
        if not active[i]:
            actions[i] = 0.0
            continue
        p0, p1 = previous[i].tolist()
        out = act_row(genomes[i].tolist(), sensors[i].tolist(), p0, p1, n_s)
        actions[i] = out
        previous[i] = out


if not JIT:
    act = _act_lists  # noqa: F811
