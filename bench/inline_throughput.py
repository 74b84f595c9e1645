"""Inline throughput: steps/s and robot-steps/s for several swarm sizes, both tasks.

Density is kept equal to the study's (50 robots, 150 food in 1400 x 800): the arena's sides
scale with sqrt(N / 50) and the food with N / 50. Each cell is the best of `--repeats` timed
stretches after a warm-up, so a busy moment of the machine counts less.

    python bench/inline_throughput.py [--sizes 50,100,200,500] [--robot-steps 1000000]
"""

import argparse
import math
import time

from swarmevo.config import Config
from swarmevo.simulation import Simulation


def scaled(n: int, task: str) -> Config:
    k = math.sqrt(n / 50)
    cfg = Config()
    cfg = cfg.replace("run", robots=n, task=task)
    return cfg.replace("world", width=1400.0 * k, height=800.0 * k, food=round(150 * n / 50))


def measure(cfg: Config, steps: int, repeats: int) -> float:
    sim = Simulation(cfg)
    for _ in range(min(2000, steps)):
        sim.step()
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(steps):
            sim.step()
        best = min(best, time.perf_counter() - t)
    return steps / best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="50,100,200,500")
    p.add_argument("--tasks", default="foraging,navigation")
    p.add_argument("--robot-steps", type=int, default=1_000_000,
                   help="robot-steps per timed stretch (steps = this / N)")
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    sizes = [int(s) for s in a.sizes.split(",")]
    print(f"{'task':<11} {'robots':>6} {'steps/s':>10} {'robot-steps/s':>14} {'us/robot-step':>14}"
          f" {'vs 50':>6}")
    for task in a.tasks.split(","):
        base = None
        for n in sizes:
            rate = measure(scaled(n, task), max(1000, a.robot_steps // n), a.repeats)
            cost = 1e6 / (rate * n)
            base = base or cost
            print(f"{task:<11} {n:>6} {rate:>10,.0f} {rate * n:>14,.0f} {cost:>14.3f}"
                  f" {cost / base:>6.2f}", flush=True)


if __name__ == "__main__":
    main()
