"""Benchmark: what pymunk's step settings change, in time and in the run (not a test).

Steps an inline Simulation (50 robots, the study's settings) once with the world's pymunk space
as built (world/core.py) and once per variant of one step setting, changed on the space after
construction: the solver's iterations, collision slop, bias and persistence, the spatial hash
instead of the bounding-box tree. Per variant: the median and minimum microseconds of
Chipmunk's step (cpSpaceStep, which Space.step calls) per tick (the runs interleaved in chunks,
so the machine's load hits all alike), the first tick at which the robots' poses differ from
the default run's, and whether the generations finished are the same. Only a variant that
changes nothing is a speed-up the records allow.

    python bench/pymunk_settings.py [--ticks 20000] [--tasks navigation,foraging]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from swarmevo.config import config_from_dict
from swarmevo.simulation import Simulation

VARIANTS: dict[str, dict] = {
    "default (iterations 10, slop 0.1, bbtree)": {},
    "iterations 5": {"iterations": 5},
    "iterations 2": {"iterations": 2},
    "iterations 1": {"iterations": 1},
    "collision_slop 0.5": {"collision_slop": 0.5},
    "collision_bias 0.5 (per tick)": {"collision_bias": 0.5},
    "collision_persistence 1": {"collision_persistence": 1},
    "spatial hash (dim 16, 1000 cells)": {"hash": (16.0, 1000)},
    "spatial hash (dim 32, 2000 cells)": {"hash": (32.0, 2000)},
}


class Run:
    """One Simulation whose space has `settings` applied; Space.step timed per tick."""

    def __init__(self, task: str, settings: dict) -> None:
        self.sim = Simulation(config_from_dict({"run": {"task": task, "robots": 50, "seed": 1}}))
        space = self.sim.world.space
        for key, value in settings.items():
            if key == "hash":
                space.use_spatial_hash(*value)
            else:
                setattr(space, key, value)
        self.step_us: list[float] = []
        self.records = []
        self.poses: list[np.ndarray] = []
        bodies = self.sim.world._bodies  # world/bodies.py calls Chipmunk's cpSpaceStep itself
        calls = list(bodies._calls)
        step = calls[1]

        def timed(cp_space, dt: float) -> None:
            start = time.perf_counter()
            step(cp_space, dt)
            self.step_us.append(1e6 * (time.perf_counter() - start))

        calls[1] = timed
        bodies._calls = tuple(calls)

    def advance(self, ticks: int, keep_every: int) -> None:
        for _ in range(ticks):
            self.records += self.sim.step()
            if self.sim.tick % keep_every == 0:
                self.poses.append(self.sim.world.positions.copy())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--chunk", type=int, default=500)
    parser.add_argument("--tasks", default="navigation,foraging")
    args = parser.parse_args()
    for task in args.tasks.split(","):
        runs = {name: Run(task, settings) for name, settings in VARIANTS.items()}
        names = list(runs)
        for c in range(args.ticks // args.chunk):
            order = names if c % 2 == 0 else names[::-1]
            for name in order:
                runs[name].advance(args.chunk, 1)
        base = runs[names[0]]
        print(f"\n{task}, {args.ticks} ticks\n")
        print("| setting | step median us | min us | poses differ from tick | generations |")
        print("|---|---|---|---|---|")
        for name, run in runs.items():
            differ = next((t + 1 for t, (a, b) in enumerate(zip(base.poses, run.poses,
                                                                 strict=True))
                           if not np.array_equal(a, b)), None)
            same = "same" if run.records == base.records else "differ"
            print(f"| {name} | {statistics.median(run.step_us):.2f} | {min(run.step_us):.2f} | "
                  f"{'never' if differ is None else differ} | {same} |", flush=True)


if __name__ == "__main__":
    main()
