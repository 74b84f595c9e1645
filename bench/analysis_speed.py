"""Benchmark: time `swarmevo analyze` over a synthetic study (not a test).

Writes 2 tasks x 4 selections x 30 runs (240 run directories, ~250 generations
each, a few runs one or two generations short) into a temporary directory, then
times analysis.offline.report.analyze over it. The target is under 30 s. Each run
has lineage records (generations.csv with parent_generation and the behaviour
descriptors, and pools.csv, ~3 entries a pool), unless --no-lineage; then it also
times the lineage of one run (read and decomposition) on its own.

    python bench/analysis_speed.py [--runs 30] [--generations 250] [--losses 0] [--no-lineage]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from swarmevo.analysis.offline import lineage
from swarmevo.analysis.offline.report import analyze
from swarmevo.analysis.rundir import RunDirectory
from swarmevo.shared.generation import COLUMNS, DESCRIPTORS, POOL_COLUMNS, TYPES

TASKS = ("navigation", "foraging")
SELECTIONS = ("best", "rank", "tournament", "random")
OLD_COLUMNS = COLUMNS[:8]
"""generations.csv before the lineage records (the first eight columns)."""
ROBOTS = 50


def write_synthetic_run(path: Path, task: str, selection: str, loss: float, seed: int,
                        generations: int, rng: np.random.Generator, lineage_records: bool = True
                        ) -> None:
    """A run directory as the runner leaves it (config.toml, summary.json, generations.csv of
    50 robots, pools.csv), with a made-up F_s and made-up selections."""
    path.mkdir(parents=True)
    run_dir = RunDirectory(path)
    pressure = {"best": 1.0, "rank": 0.8, "tournament": 0.6, "random": 0.1}[selection]
    g = np.arange(generations - int(rng.integers(0, 3)))
    fitness = 1000 * pressure * (1 - loss / 2) * (1 - np.exp(-g / 40)) + rng.normal(0, 40, g.size)
    run_dir.config_file.write_text(
        f'[run]\nmode = "inline"\ntask = "{task}"\nselection = "{selection}"\n'
        f"robots = 50\nsteps = 500000\nseed = {seed}\n\n[robot]\nsigma = 0.5\n\n"
        f"[comms]\nrange = 80.0\nloss = {loss}\nlatency = 0\n")
    robots = np.tile(np.arange(ROBOTS), g.size)
    gens = np.repeat(g, ROBOTS)
    heard = rng.integers(1, 7, robots.size)
    if not lineage_records:
        rows = np.column_stack([robots, gens, gens * 2000, gens * 2000 + 1999,
                                rng.integers(0, 30, robots.size), robots, heard,
                                rng.integers(1, heard + 1)])
        np.savetxt(run_dir.generations_file, rows, fmt="%d", delimiter=",",
                   header=",".join(OLD_COLUMNS), comments="")
    else:
        _write_lineage(path, robots, gens, rng)

    run_dir.summary_file.write_text(json.dumps({
        "mode": "inline", "ticks": 500000, "wall_s": 30.0, "ticks_per_s": 16000.0,
        "swarm_fitness": np.maximum(fitness, 0).tolist(),
        "broadcasts": 0, "deliveries": 0, "lost": 0}))


def _write_lineage(path: Path, robots: np.ndarray, gens: np.ndarray,
                   rng: np.random.Generator) -> None:
    """generations.csv with lineage columns and pools.csv: each row heard 0-4 other robots (a
    tenth of them a generation behind), then chose an entry of its pool at random."""
    heard = rng.integers(0, 5, robots.size)
    owner = np.repeat(np.arange(robots.size), heard)
    sender = (robots[owner] + rng.integers(1, ROBOTS, owner.size)) % ROBOTS
    behind = rng.random(owner.size) < 0.1
    sender_generation = np.maximum(gens[owner] - behind, 0)
    own = np.arange(robots.size)
    entry_owner = np.concatenate([owner, own])
    order = np.argsort(entry_owner, kind="stable")  # a pool's heard genomes, then its own
    entries = np.column_stack([robots[entry_owner], gens[entry_owner],
                               np.concatenate([sender, robots]),
                               np.concatenate([sender_generation, gens])])[order]
    start = np.concatenate([[0], np.cumsum(heard + 1)[:-1]])
    chosen = entries[start + rng.integers(0, heard + 1)]
    fitness = rng.normal(10, 3, robots.size)
    descriptors = rng.random((robots.size, 7))
    values = {"robot": robots, "generation": gens, "start_tick": gens * 2000,
              "end_tick": gens * 2000 + 1999, "fitness": fitness, "parent": chosen[:, 2],
              "parent_generation": chosen[:, 3], "heard": heard + 1,
              "chosen_rank": np.ones(robots.size), **dict(zip(DESCRIPTORS, descriptors.T, strict=True))}
    run_dir = RunDirectory(path)
    np.savetxt(run_dir.generations_file, np.column_stack([values[c] for c in COLUMNS]),
               delimiter=",", header=",".join(COLUMNS), comments="",
               fmt=["%.17g" if TYPES[c] is float else "%d" for c in COLUMNS])
    np.savetxt(run_dir.pools_file, np.column_stack([entries, rng.normal(10, 3, len(entries))]),
               delimiter=",", header=",".join(POOL_COLUMNS), comments="",
               fmt=["%d"] * 4 + ["%.17g"])


def time_lineage(path: Path, repeat: int = 5) -> float:
    """The best of `repeat` times (s) of one run's lineage: read, then decomposed."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        lineage.selection(lineage.read_lineage(path))
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--generations", type=int, default=250)
    parser.add_argument("--losses", default="0", help="comma list of loss levels")
    parser.add_argument("--no-lineage", action="store_true",
                        help="runs as recorded before lineage (no parent_generation, no pools.csv)")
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
                                            args.generations, rng, not args.no_lineage)
                        count += 1
        start = time.perf_counter()
        report = analyze(root)
        elapsed = time.perf_counter() - start
        figures = len(list((report.parent / "figures").glob("*.png")))
        one = None if args.no_lineage else time_lineage(path)
    print(f"analyze: {count} runs x ~{args.generations} generations, {len(losses)} loss level(s): "
          f"{elapsed:.2f} s ({figures} figures)")
    if one is not None:
        print(f"lineage of one run ({ROBOTS} robots, read and decomposed): {one * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
