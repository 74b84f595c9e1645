"""Benchmark: time `swarmevo analyze` over a synthetic study (not a test).

Writes 2 tasks x 4 selections x 30 runs (240 run directories, ~250 generations
each, a few runs one or two generations short) into a temporary directory, then
times analysis.offline.report.analyze over it. The target is under 30 s.

    python bench/analysis_speed.py [--runs 30] [--generations 250] [--losses 0]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis.offline.report import analyze
from analysis.rundir import GENERATION_COLUMNS

TASKS = ("navigation", "foraging")
SELECTIONS = ("best", "rank", "tournament", "random")


def write_synthetic_run(path: Path, task: str, selection: str, loss: float, seed: int,
                        generations: int, rng: np.random.Generator) -> None:
    """A run directory as the runner leaves it (config.toml, summary.json, generations.csv of
    50 robots), with a made-up F_s and made-up selections."""
    path.mkdir(parents=True)
    pressure = {"best": 1.0, "rank": 0.8, "tournament": 0.6, "random": 0.1}[selection]
    g = np.arange(generations - int(rng.integers(0, 3)))
    fitness = 1000 * pressure * (1 - loss / 2) * (1 - np.exp(-g / 40)) + rng.normal(0, 40, g.size)
    (path / "config.toml").write_text(
        f'[run]\nmode = "inline"\ntask = "{task}"\nselection = "{selection}"\n'
        f"robots = 50\nsteps = 500000\nseed = {seed}\n\n[robot]\nsigma = 0.5\n\n"
        f"[comms]\nrange = 80.0\nloss = {loss}\nlatency = 0\n")
    robots = np.tile(np.arange(50), g.size)
    gens = np.repeat(g, 50)
    heard = rng.integers(1, 7, robots.size)
    rows = np.column_stack([robots, gens, gens * 2000, gens * 2000 + 1999,
                            rng.integers(0, 30, robots.size), robots, heard,
                            rng.integers(1, heard + 1)])
    np.savetxt(path / "generations.csv", rows, fmt="%d", delimiter=",",
               header=",".join(GENERATION_COLUMNS), comments="")
    (path / "summary.json").write_text(json.dumps({
        "mode": "inline", "ticks": 500000, "wall_s": 30.0, "ticks_per_s": 16000.0,
        "swarm_fitness": np.maximum(fitness, 0).tolist(),
        "broadcasts": 0, "deliveries": 0, "lost": 0}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--generations", type=int, default=250)
    parser.add_argument("--losses", default="0", help="comma list of loss levels")
    args = parser.parse_args()
    losses = [float(x) for x in args.losses.split(",")]
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "study"
        count = 0
        for task in TASKS:
            for selection in SELECTIONS:
                for loss in losses:
                    for k in range(args.runs):
                        path = root / task / selection / f"loss-{loss:g}" / f"run-{k:03d}"
                        write_synthetic_run(path, task, selection, loss, count,
                                            args.generations, rng)
                        count += 1
        start = time.perf_counter()
        report = analyze(root)
        elapsed = time.perf_counter() - start
        figures = len(list((report.parent / "figures").glob("*.png")))
    print(f"analyze: {count} runs x ~{args.generations} generations, {len(losses)} loss level(s): "
          f"{elapsed:.2f} s ({figures} figures)")


if __name__ == "__main__":
    main()
