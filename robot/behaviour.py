"""Behaviour descriptors: what a robot did over its evaluation, accumulated tick by tick.

`observe` is a robot kernel like the rewards (plain Python over sequences, run as it is on lists
or compiled by numba on arrays, with the same float operations in the same order); `describe`
turns a robot's sums into the record's descriptor fields (shared/generation.py defines them).
A robot's sums are one row of SLOTS floats, zeroed when its generation starts.
"""

import math

TICKS, PATH, X, Y, HEADING, BACKWARD, VR, ABS_VR, FLIPS, LAST_VR, MIN_OBSTACLE = range(11)
SLOTS = 11


def observe(sums, credited, readings, n_sensors, n_obstacle, max_speed, max_turn) -> None:
    """Add the tick's readings (the outcome of each robot's previous action) to the sums of the
    robots whose previous action was an evaluation action (`credited`), as the reward does."""
    for i in range(len(credited)):
        if credited[i]:
            row = readings[i]
            s = sums[i]
            v_t = row[n_sensors]
            v_r = row[n_sensors + 1]
            m = 1.0
            for j in range(n_obstacle):
                m = min(m, row[j])
            step = v_t * max_speed
            s[PATH] += abs(step)
            s[X] += step * math.cos(s[HEADING])
            s[Y] += step * math.sin(s[HEADING])
            s[HEADING] += v_r * max_turn
            if v_t < 0.0:
                s[BACKWARD] += 1.0
            s[VR] += v_r
            s[ABS_VR] += abs(v_r)
            if s[TICKS] > 0.0 and s[LAST_VR] * v_r < 0.0:
                s[FLIPS] += 1.0
            s[LAST_VR] = v_r
            s[MIN_OBSTACLE] += m
            s[TICKS] += 1.0


def describe(sums) -> tuple[float, float, float, float, float, float, float]:
    """(path, displacement, backward, mean_vr, mean_abs_vr, flip_rate, min_obstacle) of one
    robot's sums; 0.0 for a mean over no tick."""
    s = [float(v) for v in sums]
    n = s[TICKS]
    if n == 0.0:
        return (0.0,) * 7
    return (s[PATH], math.sqrt(s[X] * s[X] + s[Y] * s[Y]), s[BACKWARD] / n, s[VR] / n,
            s[ABS_VR] / n, s[FLIPS] / (n - 1.0) if n > 1.0 else 0.0, s[MIN_OBSTACLE] / n)
