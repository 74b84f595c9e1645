"""Gene drift: how large genes grow and how often controller outputs saturate over a run.

The article bounds neither genes nor mutation; with sigma = 0.5 a gene that selection does not
hold back grows like a random walk (about sigma sqrt(G) after G generations). This runs the
study's run 0 of each (task, method) in the inline mode and samples, every `--every` steps, the
swarm's mean abs(gene), its largest abs(gene) and the share of controller outputs beyond 0.95 in
magnitude (tanh near saturation: a bang-bang controller). It runs simulations, so it sits with
the runners (swarmevo/), not in analysis/, which reads runs and imports no front door.

    python -m swarmevo.drift [--tasks navigation,foraging] [--selections best,random]
                             [--steps 500000] [--every 25000] [--out drift.csv]
"""

import argparse
import csv
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

COLUMNS = ("task", "selection", "seed", "step", "mean_abs_gene", "max_abs_gene",
           "saturated_outputs")
SATURATED = 0.95


def sample(task: str, method: str, steps: int, every: int) -> list[tuple]:
    """Rows of COLUMNS for the study's run 0 of (task, method)."""
    from swarmevo.config import Config
    from swarmevo.experiment import Cell, cell_seed
    from swarmevo.simulation import Simulation

    seed = cell_seed(0, Cell(task, method, (), 0))
    sim = Simulation(Config().replace("run", task=task, selection=method, seed=seed))
    rows = []
    for t in range(1, steps + 1):
        sim.step()
        if t % every == 0:
            genes = np.abs(np.asarray(sim.robots.genomes))
            outputs = np.abs(np.asarray(sim.robots.actions))
            rows.append((task, method, seed, t, float(genes.mean()), float(genes.max()),
                         float((outputs > SATURATED).mean())))
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m swarmevo.drift",
                                description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="navigation,foraging")
    p.add_argument("--selections", default="best,random")
    p.add_argument("--steps", type=int, default=500_000)
    p.add_argument("--every", type=int, default=25_000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("drift.csv"))
    a = p.parse_args(argv)
    if a.steps < 1 or not 1 <= a.every <= a.steps:
        print(f"{p.prog}: --steps must be >= 1 and 1 <= --every <= --steps", file=sys.stderr)
        return 2
    cells = [(t, s) for t in a.tasks.split(",") for s in a.selections.split(",")]
    from swarmevo.config import Config, ConfigError

    try:
        for t, s in cells:
            Config().replace("run", task=t, selection=s)
    except ConfigError as error:
        print(f"{p.prog}: {error}", file=sys.stderr)
        return 2
    with ProcessPoolExecutor(max(1, a.workers)) as pool:
        futures = [pool.submit(sample, t, s, a.steps, a.every) for t, s in cells]
        results = [f.result() for f in futures]
    with open(a.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for rows in results:
            w.writerows(rows)
    print(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
