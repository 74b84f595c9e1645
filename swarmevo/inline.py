"""The inline runner: every core stepped in one process, no network, bit-for-bit reproducible."""

import time
from pathlib import Path
from typing import Any

from swarmevo.analysis.rundir import GenerationsWriter, RunDirectory, SwarmFitness
from swarmevo.config import Config
from swarmevo.progress import Progress
from swarmevo.simulation import Simulation

PROGRESS_EVERY = 1024


def observe_world(rec, sim: Simulation, tick: int) -> None:
    """The world at `tick` (before it is stepped), as the distributed recorder sees it."""
    w = sim.world
    rec.world_state(tick, w.positions, w.angles, sim.robots.listening,
                    w.food if w.foraging else None, w.sensors if rec.record_rays else None)


def observe_deliveries(rec, sim: Simulation, tick: int) -> None:
    d, lost = sim.deliveries, sim.broker.lost_pairs
    if d.receivers.size or lost[0].size:
        rec.deliveries(tick, d.senders, d.receivers, lost[0], lost[1])


def run_inline(config: Config, out: Path, progress: bool | None = None) -> dict[str, Any]:
    """Run `config` in this process and write the run directory `out`; returns the summary."""
    out = Path(out)
    run_dir = RunDirectory(out)
    run_dir.start(config)
    start = time.perf_counter()
    sim = Simulation(config)
    setup_s = time.perf_counter() - start
    fs = SwarmFitness(config.run.robots)
    lives = config.run.lives
    writer = GenerationsWriter(out, lives=lives)
    bar = Progress(config.run.steps, "inline", progress)
    steps = config.run.steps
    rec = None
    if config.run.record:  # rerun and pyarrow only when recording (~290 ms, ~70 MB to import)
        from swarmevo.analysis.live.rrd_writer import open_recording

        rec = open_recording(config.run, config.world, config.to_toml(), sim.world.walls, out)
    try:
        start = time.perf_counter()
        every = rec.every if rec is not None else 0
        for tick in range(steps):
            if every and tick % every == 0:
                observe_world(rec, sim, tick)
            finished = sim.step()
            if every:
                observe_deliveries(rec, sim, tick)
            if finished:
                life = [fs.add(r.robot, r.generation, r.fitness, lives=lives) for r in finished]
                writer.write(finished, life if lives else ())
                for r in finished:
                    if rec is not None:
                        rec.generation(r.robot, r.generation, r.end_tick, r.fitness)
                for g, value in fs.new_values():
                    if rec is not None:
                        rec.swarm_fitness(g, value, tick)
            if tick % PROGRESS_EVERY == 0:
                bar.update(tick, f"gen {fs.complete}")
        wall = time.perf_counter() - start
        if rec is not None:
            observe_world(rec, sim, steps)
        bar.update(steps, f"gen {fs.complete}", force=True)
    finally:
        writer.close()
        bar.close()
        if rec is not None:
            rec.close()
    broker = sim.broker
    summary = {
        "mode": "inline",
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
    return run_dir.finish(config.run, summary)
