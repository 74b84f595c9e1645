"""Benchmark: where an inline tick's time goes, per phase, in microseconds (not a test).

Steps a real Simulation (swarmevo/simulation.py, its own step()) and times each phase by
wrapping the bound kernels and methods it calls, on this instance only, so the code measured is
the code that runs:

- sensing: World._sense (the ray kernel, both sensor groups);
- physics: the rest of World.step (commands into pymunk, pymunk's step, poses and odometry back,
  food collection);
- controller and reward: the task's reward, the controller, the behaviour descriptors;
- mEDEA: phase bookkeeping (advance), genome intake (hear) and the phase changes in step_rows
  (selection and mutation);
- broker: Broker.route;
- glue: the tick's wall time less all of the above (Python between the kernels, and the
  wrappers' own cost, about 0.1 us a call).

    python bench/tick_profile.py [--robots 50,200,500] [--tasks navigation,foraging]
                                 [--ticks 5000] [--warmup 500]
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

from swarmevo.config import config_from_dict
from swarmevo.simulation import Simulation

PHASES = ("sensing", "physics", "controller and reward", "mEDEA", "broker", "glue")


def _timed(spent: dict[str, float], phase: str, call):
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return call(*args, **kwargs)
        finally:
            spent[phase] += time.perf_counter() - start
    return wrapper


def profile(task: str, robots: int, ticks: int, warmup: int) -> dict[str, float]:
    """Microseconds per tick of each phase (PHASES) and of the whole tick ("tick")."""
    sim = Simulation(config_from_dict({"run": {"task": task, "robots": robots, "seed": 1}}))
    spent: dict[str, float] = defaultdict(float)
    world, batch = sim.world, sim.robots
    world._sense = _timed(spent, "sensing", world._sense)
    world_step = world.step
    world.step = _timed(spent, "world", world_step)
    for name, phase in (("_reward", "controller and reward"), ("_act", "controller and reward"),
                        ("_observe", "controller and reward"), ("_advance", "mEDEA"),
                        ("_hear", "mEDEA"), ("_change_phase", "mEDEA")):
        setattr(batch, name, _timed(spent, phase, getattr(batch, name)))
    sim.broker.route = _timed(spent, "broker", sim.broker.route)
    for _ in range(warmup):
        sim.step()
    spent.clear()
    start = time.perf_counter()
    for _ in range(ticks):
        sim.step()
    total = time.perf_counter() - start
    out = {p: 1e6 * spent[p] / ticks for p in PHASES if p != "glue"}
    out["physics"] = 1e6 * (spent["world"] - spent["sensing"]) / ticks
    out["tick"] = 1e6 * total / ticks
    out["glue"] = out["tick"] - sum(out[p] for p in PHASES if p != "glue")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="50,200,500")
    parser.add_argument("--tasks", default="navigation,foraging")
    parser.add_argument("--ticks", type=int, default=5000)
    parser.add_argument("--warmup", type=int, default=500)
    args = parser.parse_args()
    header = ["task", "robots", *PHASES, "tick"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for task in args.tasks.split(","):
        for n in (int(v) for v in args.robots.split(",")):
            row = profile(task, n, args.ticks, args.warmup)
            print(f"| {task} | {n} | " + " | ".join(f"{row[p]:.1f}" for p in (*PHASES, "tick"))
                  + " |", flush=True)


if __name__ == "__main__":
    main()
