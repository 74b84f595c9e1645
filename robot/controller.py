"""The recurrent neural controller.

A single layer maps inputs x = [sensor activations..., bias 1.0, previous v_t, previous v_r]
to two tanh outputs (v_t, v_r) in [-1, 1]. The genome is the weight matrix W (2, n_in) in
row-major order: genes [0, n_in) weight the inputs of v_t, genes [n_in, 2 n_in) those of v_r;
within a row the order is sensors (obstacle rays 0..7, then food rays 0..7 when foraging),
bias, previous v_t, previous v_r. Navigation: n_in = 11, 22 genes; foraging: n_in = 19, 38
(comms.tasks.genome_size).
"""

import math


def act(genomes, readings, previous, actions, evaluating, n_sensors: int) -> None:
    """Controller outputs into `actions` (k rows of 2) for evaluating robots, (0, 0) for the others.

    `readings` rows start with the robot's n_sensors activations (comms/tasks.py); `previous`
    (k rows of 2) holds each robot's last outputs and is updated for evaluating robots. Plain
    Python over sequences: run as it is on lists, or compiled (robot/jit.py) on arrays; the sum
    is taken in this order in both, so both give the same bits.
    """
    n_in = n_sensors + 3
    for i in range(len(evaluating)):
        if not evaluating[i]:
            actions[i][0] = 0.0
            actions[i][1] = 0.0
            continue
        g = genomes[i]
        x = readings[i]
        p0 = previous[i][0]
        p1 = previous[i][1]
        for o in range(2):
            base = o * n_in
            z = 0.0
            for j in range(n_sensors):
                z += g[base + j] * x[j]
            z += g[base + n_sensors]
            z += g[base + n_sensors + 1] * p0
            z += g[base + n_sensors + 2] * p1
            actions[i][o] = math.tanh(z)
        previous[i][0] = actions[i][0]
        previous[i][1] = actions[i][1]
