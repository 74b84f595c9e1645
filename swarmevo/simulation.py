"""The cores of one run wired together in one process, in the tick order both modes share.

Tick t: robots credit the outcome of their last command and act on the world's readings for t
-> the broker routes the tick's broadcasts using the poses at t -> listening robots take their
deliveries -> the world applies the commands and senses (readings for t + 1).

The robots' phase changes run in Python (RobotBatch.begin), everything from the controller to
the velocities pymunk is given in one compiled call of the cores' kernels (swarmevo/tick.py),
then pymunk's step and the world's update (World.advance).
"""

import numpy as np

from swarmevo.comms.broker import Broker, Deliveries
from swarmevo.config import Config
from swarmevo.robot.medea import RobotBatch
from swarmevo.shared import faults, random_streams, tasks
from swarmevo.shared.generation import GenerationRecord
from swarmevo.tick import CompiledTick
from swarmevo.world.core import World


class Simulation:
    """World, all robots as one batch, and the broker, seeded from the run seed.

    `config`: a Config, or what swarmevo.make_config takes (a dict shaped like the TOML file, a
    TOML file's path, None for the defaults). run.steps and run.mode are not read: call step()
    as often as you like. The properties below read the state after the last step (tick =
    ticks stepped so far); each returns a copy, so changing it changes nothing in the run.
    """

    def __init__(self, config: Config | None = None) -> None:
        if not isinstance(config, Config):
            from swarmevo.api import make_config

            config = make_config(config)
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
        self._middle = CompiledTick(self.robots, self.broker, self.world)
        self._faults = faults.events(run)
        """tick -> [(robot, life)]: scheduled crashes (-1) and new lives (shared/faults.py)."""

    def _apply_faults(self, tick: int) -> None:
        seed = self.config.run.seed
        for robot, life in self._faults.pop(tick):
            if life < 0:
                self.robots.crash(robot)
            else:
                self.robots.restart(robot, random_streams.robot_rng(seed, robot, life), tick)

    @property
    def deliveries(self) -> Deliveries:
        """The genomes delivered in the last step (one row per sender and receiver)."""
        return self._middle.deliveries

    def step(self) -> list[GenerationRecord]:
        """Advance one tick; returns the generations that finished in it."""
        tick = self.tick
        if tick in self._faults:
            self._apply_faults(tick)
        finished = self._middle.run(tick)
        self.world.advance()
        self.tick = tick + 1
        return finished

    def advance(self, ticks: int) -> list[GenerationRecord]:
        """step() `ticks` times; returns every generation that finished, in order."""
        finished: list[GenerationRecord] = []
        for _ in range(ticks):
            finished += self.step()
        return finished

    @property
    def listening(self) -> np.ndarray:
        """(N,) bool: live robots in their listening phase."""
        return self.robots.listening

    @property
    def evaluating(self) -> np.ndarray:
        """(N,) bool: robots in their evaluation phase (acting and broadcasting)."""
        return np.array(self.robots.evaluating, dtype=bool)

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) robot centres, arena units, y up."""
        return self.world.positions.copy()

    @property
    def headings(self) -> np.ndarray:
        """(N,) robot headings, radians."""
        return self.world.angles.copy()

    @property
    def fitness(self) -> np.ndarray:
        """(N,) each robot's fitness so far in its current generation (final while it listens)."""
        return np.array(self.robots.fitness, dtype=np.float64)

    @property
    def generation(self) -> np.ndarray:
        """(N,) each robot's current generation (0 for its first)."""
        return np.array(self.robots.generation, dtype=np.int64)

    @property
    def genomes(self) -> np.ndarray:
        """(N, G) each robot's current genome (robot/controller.py: the gene order)."""
        return np.array(self.robots.genomes, dtype=np.float64)

    @property
    def food(self) -> np.ndarray:
        """(F, 2) food positions (foraging; (0, 2) in navigation)."""
        return self.world.food.copy()
