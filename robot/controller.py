"""The recurrent neural controller.

A single layer maps inputs x = [sensor activations..., bias 1.0, previous v_t, previous v_r]
to two tanh outputs (v_t, v_r) in [-1, 1]. The genome is the weight matrix W (2, n_in) in
row-major order: genes [0, n_in) weight the inputs of v_t, genes [n_in, 2 n_in) those of v_r;
within a row the order is sensors (obstacle rays 0..7, then food rays 0..7 when foraging),
bias, previous v_t, previous v_r. Navigation: n_in = 11, 22 genes; foraging: n_in = 19, 38
(shared.tasks.genome_size).
"""

import math


def act(genomes, readings, previous_t, previous_r, actions, evaluating, n_sensors: int) -> None:
    """Controller outputs into `actions` (k rows of 2) for evaluating robots, (0, 0) for the others.

    `readings` rows start with the robot's n_sensors activations (shared/tasks.py); previous_t and
    previous_r hold each robot's last outputs and are updated for evaluating robots. Plain Python
    over sequences: run as it is on lists, or compiled (robot/jit.py) on arrays. Each output's
    sum is taken in the order written (sensors, bias, previous v_t, previous v_r) in both, so
    both give the same bits; the two sums share one pass over the sensors.
    """
    n_in = n_sensors + 3
    for i in range(len(evaluating)):
        out = actions[i]
        if not evaluating[i]:
            out[0] = 0.0
            out[1] = 0.0
            continue
        g = genomes[i]
        x = readings[i]
        p0 = previous_t[i]
        p1 = previous_r[i]
        z0 = 0.0
        z1 = 0.0
        for j in range(n_sensors):
            v = x[j]
            z0 += g[j] * v
            z1 += g[n_in + j] * v
        z0 += g[n_sensors]
        z0 += g[n_sensors + 1] * p0
        z0 += g[n_sensors + 2] * p1
        z1 += g[n_in + n_sensors]
        z1 += g[n_in + n_sensors + 1] * p0
        z1 += g[n_in + n_sensors + 2] * p1
        v_t = math.tanh(z0)
        v_r = math.tanh(z1)
        out[0] = v_t
        out[1] = v_r
        previous_t[i] = v_t
        previous_r[i] = v_r
