"""The cores of one run wired together in one process, in the tick order both modes share.

Tick t: robots credit the outcome of their last command and act on the world's readings for t
-> the broker routes the tick's broadcasts using the poses at t -> listening robots take their
deliveries -> the world applies the commands and senses (readings for t + 1).
"""

import numpy as np

from comms import random_streams, tasks
from comms.broker import Broker, Deliveries
from comms.generation import GenerationRecord
from robot.medea import RobotBatch
from swarmevo.config import Config
from world.core import World


class Simulation:
    """World, all robots as one batch, and the broker, seeded from the run seed."""

    def __init__(self, config: Config) -> None:
        run = config.run
        self.config = config
        task = tasks.task(run.task)
        self.world = World(config.world, run.robots, task, random_streams.world_rng(run.seed))
        self.robots = RobotBatch(
            range(run.robots), run.task, run.selection, config.robot,
            [random_streams.robot_rng(run.seed, i) for i in range(run.robots)], run.robots,
            world=config.world)
        self.broker = Broker(config.comms, run.robots, task.genome_size,
                             random_streams.broker_rng(run.seed))
        self.tick = 0
        self.deliveries: Deliveries = Deliveries.empty(task.genome_size)

    def step(self) -> list[GenerationRecord]:
        """Advance one tick; returns the generations that finished in it."""
        robots, world, tick = self.robots, self.world, self.tick
        finished = robots.step_rows(tick, world.readings, world.collected)
        d = self.broker.route(tick, robots.evaluating, robots.generation, robots.fitness,
                              robots.genomes, world.positions, ~robots.evaluating,
                              robots.n_evaluating)
        if d.receivers.size:
            robots.receive(d.receivers, d.senders, d.generations, d.fitness, d.genomes)
        self.deliveries = d
        world.step(robots.actions)
        self.tick = tick + 1
        return finished

    @property
    def listening(self) -> np.ndarray:
        return ~self.robots.evaluating
