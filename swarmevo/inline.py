"""The inline runner: every core stepped in one process, no network, bit-for-bit reproducible."""

import time
from pathlib import Path
from typing import Any

from analysis.records import GenerationsWriter, SwarmFitness, write_json_atomic, write_text_atomic
from swarmevo.config import Config
from swarmevo.progress import Progress
from swarmevo.simulation import Simulation

PROGRESS_EVERY = 1024


def run_inline(config: Config, out: Path, progress: bool | None = None) -> dict[str, Any]:
    """Run `config` in this process and write the run directory `out`; returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.toml", config.to_toml())
    start = time.perf_counter()
    sim = Simulation(config)
    setup_s = time.perf_counter() - start
    fs = SwarmFitness(config.run.robots)
    writer = GenerationsWriter(out / "generations.csv")
    bar = Progress(config.run.steps, "inline", progress)
    steps = config.run.steps
    try:
        start = time.perf_counter()
        for tick in range(steps):
            finished = sim.step()
            if finished:
                writer.write(finished)
                for r in finished:
                    fs.add(r.robot, r.generation, r.fitness)
            if tick % PROGRESS_EVERY == 0:
                bar.update(tick, f"gen {fs.complete}")
        wall = time.perf_counter() - start
        bar.update(steps, f"gen {fs.complete}", force=True)
    finally:
        writer.close()
        bar.close()
    broker = sim.broker
    summary = {
        "mode": "inline",
        "task": config.run.task,
        "selection": config.run.selection,
        "robots": config.run.robots,
        "seed": config.run.seed,
        "ticks": steps,
        "wall_s": wall,
        "setup_s": setup_s,
        "ticks_per_s": steps / wall if wall > 0 else None,
        "generations_complete": fs.complete,
        "generation_rows": writer.rows,
        "swarm_fitness": fs.values(),
        "broadcasts": broker.broadcasts,
        "deliveries": broker.deliveries,
        "lost": broker.lost,
        "rejected": sim.robots.rejected,
        "food_collected": sim.world.collected_total,
    }
    write_json_atomic(out / "summary.json", summary)
    return summary
