"""Benchmark: where an inline tick's time goes, per phase, in microseconds (not a test).

Steps a real Simulation (swarmevo/simulation.py, its own step()) and times each phase by
wrapping the calls it makes, on this instance only, so the code measured is the code that runs:

- credit and phase changes: RobotBatch.begin (the task's reward, the behaviour sums on a tick
  when a robot changes phase, selection and mutation);
- compiled middle: swarmevo/tick.py's act_route_command (the behaviour sums, controller,
  phase bookkeeping, broker pairs, genome intake, velocity commands: one compiled call);
- pymunk: world/bodies.py's Bodies.step (velocities in, Chipmunk's step, poses out);
- world update: world/update.py's update (poses and odometry, food taken and put back,
  sensing: one compiled call), of which
- sensing: the ray kernel alone, timed by a second call of World._sense on the same state
  after each tick (it writes the readings it found again), and subtracted from the world
  update, which leaves "poses and food";
- glue: the tick's wall time less all of the above (Python between the calls, and the
  wrappers' own cost, about 0.1 us a call).

The version of this script before the speed work of issue 26 (commit 9f78594) timed the
phases of the tick as it was then: sensing, physics, controller and reward, mEDEA, broker,
glue (docs/tick_profile.md keeps its table).

    python bench/tick_profile.py [--robots 50,200,500] [--tasks navigation,foraging]
                                 [--ticks 5000] [--warmup 500]
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

from swarmevo.config import config_from_dict
from swarmevo.simulation import Simulation

PHASES = ("sensing", "poses and food", "pymunk", "compiled middle",
          "credit and phase changes", "glue")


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
    w, middle = sim.world, sim._middle
    sim.robots.begin = _timed(spent, "credit and phase changes", sim.robots.begin)
    w._bodies.step = _timed(spent, "pymunk", w._bodies.step)
    w._update = _timed(spent, "world update", w._update)
    bind = middle._bind

    def bind_timed() -> None:  # the compiled call is bound again when buffers grow
        bind()
        middle._call = _timed(spent, "compiled middle", middle._call)

    middle._bind = bind_timed
    bind_timed()
    for _ in range(warmup):
        sim.step()
    spent.clear()
    sensing = 0.0
    for _ in range(ticks):
        start = time.perf_counter()
        sim.step()
        between = time.perf_counter()
        w._sense()
        end = time.perf_counter()
        spent["tick"] += between - start
        sensing += end - between
    out = {p: 1e6 * spent[p] / ticks for p in ("pymunk", "compiled middle",
                                               "credit and phase changes")}
    out["sensing"] = 1e6 * sensing / ticks
    out["poses and food"] = 1e6 * spent["world update"] / ticks - out["sensing"]
    out["tick"] = 1e6 * spent["tick"] / ticks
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
