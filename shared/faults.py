"""Scheduled robot crashes: each robot's lives, drawn from the run seed, the same in both modes.

A live robot fails with probability run.crash_rate at each tick of its life after its first (a
life lasts Geometric(crash_rate) >= 1 ticks). From its crash tick on it is down: it does not act
(the world gives it zero velocity), broadcast, listen or finish its generation. With
run.crash_restart it comes back run.crash_downtime ticks later as a new life (incarnation k for
its k-th restart): a fresh random genome and phase, drawn from robot_rng(seed, robot, k) exactly
as a robot's first life draws them; else it stays down. The inline mode applies the schedule
to the batch (RobotBatch.crash / restart); in the distributed mode the robot process kills
itself (SIGKILL) when SENSE of its crash tick arrives, the launcher starts its next incarnation,
and the world admits that one at its life's first tick.
"""

from typing import NamedTuple

from swarmevo.shared import random_streams
from swarmevo.shared.runconfig import RunConfig


class Life(NamedTuple):
    """One life of a robot: its first tick, and the tick it crashes (None: it outlives the run)."""

    start: int
    crash: int | None


def lives(run: RunConfig, robot: int) -> list[Life]:
    """Robot `robot`'s lives in the run (one life from tick 0 without crashes)."""
    if run.crash_rate <= 0:
        return [Life(0, None)]
    rng = random_streams.crash_rng(run.seed, robot)
    out: list[Life] = []
    start = 0
    while True:
        crash = start + int(rng.geometric(run.crash_rate))
        if crash >= run.steps:
            out.append(Life(start, None))
            return out
        out.append(Life(start, crash))
        start = crash + run.crash_downtime
        if not run.crash_restart or start >= run.steps:
            return out


def events(run: RunConfig) -> dict[int, list[tuple[int, int]]]:
    """tick -> [(robot, life)] of the swarm: life -1 for a crash at that tick, k > 0 for the
    start of life k, in robot order within a tick."""
    out: dict[int, list[tuple[int, int]]] = {}
    for robot in range(run.robots):
        for k, life in enumerate(lives(run, robot)):
            if k:
                out.setdefault(life.start, []).append((robot, k))
            if life.crash is not None:
                out.setdefault(life.crash, []).append((robot, -1))
    return {t: sorted(e) for t, e in sorted(out.items())}
