"""The mEDEA variant for a batch of k robots; the same results for any k and either form.

Per tick, each robot: (1) credits the outcome of its previous action (reported in this tick's
readings) to its fitness if that action was an evaluation action; (2) changes phase when its
phase is over: evaluation -> listening, listening -> selection + mutation -> evaluation;
(3) acts: the controller while evaluating (and broadcasts its genome with its current
fitness), zero velocity while listening. Genomes delivered to a listening robot enter `heard`,
one entry per (sender, sender's generation); hearing a genome again updates its fitness.

Every robot draws from its own generator only (T_e, selection, mutation, initial genome),
and the kernels loop per robot, so batching changes nothing. The per-tick rules are kernels
written once in plain Python over sequences (the task's reward in shared/tasks.py,
controller.act, behaviour.observe, and `advance` and `hear` below); a batch runs them either as
they are on Python lists (compiled=False: small robot processes, numba never imported) or compiled by numba on
arrays (compiled=True), with the same float operations in the same order: the same bits.
"""

import math
from collections.abc import Sequence

import numpy as np
from swarmevo.robot import behaviour, controller
from swarmevo.robot.config import RobotConfig
from swarmevo.robot.mutation import mutate
from swarmevo.shared import tasks
from swarmevo.shared.generation import GenerationRecord, PoolEntry
from swarmevo.shared.selection import selection
from swarmevo.world.config import WorldConfig


def advance(remaining, evaluating, credited, due) -> tuple:
    """End-of-tick phase bookkeeping: count every phase down, remember who acted as an evaluator
    (credited next tick), and list in `due` the robots whose phase is over (they change phase
    at the start of the next tick). Returns (robots evaluating, robots due)."""
    n_evaluating = 0
    n_due = 0
    for i in range(len(remaining)):
        remaining[i] -= 1
        credited[i] = evaluating[i]
        if evaluating[i]:
            n_evaluating += 1
        if remaining[i] <= 0:
            due[n_due] = i
            n_due += 1
    return n_evaluating, n_due


def phase_masks(tick, evaluating, alive, start_tick, every, broadcasting, receiving) -> int:
    """Who broadcasts at `tick`: an evaluating robot, on the first tick of its evaluation and
    every `every`-th tick after (robot.broadcast_every; 1: every tick, the article's rule); who
    receives genomes: a live robot that is listening. Returns the broadcasters' number."""
    n = 0
    for i in range(len(evaluating)):
        b = evaluating[i] and (tick - start_tick[i]) % every == 0
        broadcasting[i] = b
        receiving[i] = alive[i] and not evaluating[i]
        if b:
            n += 1
    return n


def hear(local_of, receivers, senders, generations, fit, genomes, evaluating, heard_sender,
         heard_generation, heard_fitness, heard_genome, heard_n, first, n_genes) -> tuple:
    """Genome intake: deliveries [first:] into `heard` of listening robots; one entry per
    (sender, generation), a repeat updating the entry's fitness. A delivery to an unknown
    robot, or with the wrong genome length or a non-finite fitness or gene, is rejected.
    Returns (index of the delivery that found its robot's `heard` full, or -1; rejected)."""
    rejected = 0
    for d in range(first, len(receivers)):
        r = receivers[d]
        if r < 0 or r >= len(local_of):
            rejected += 1
            continue
        i = local_of[r]
        if i < 0 or evaluating[i]:
            continue
        genome = genomes[d]
        ok = len(genome) == n_genes and math.isfinite(fit[d])
        g = 0
        while ok and g < n_genes:
            ok = math.isfinite(genome[g])
            g += 1
        if not ok:
            rejected += 1
            continue
        n = heard_n[i]
        found = -1
        for h in range(n):
            if heard_sender[i][h] == senders[d] and heard_generation[i][h] == generations[d]:
                found = h
                break
        if found >= 0:
            heard_fitness[i][found] = fit[d]
            continue
        if n == len(heard_sender[i]):
            return d, rejected
        heard_sender[i][n] = senders[d]
        heard_generation[i][n] = generations[d]
        heard_fitness[i][n] = fit[d]
        heard_genome[i][n][:] = genome
        heard_n[i] = n + 1
    return -1, rejected


DOWN = 2**62
"""The phase ticks left of a robot that is down: it never comes due."""


class RobotBatch:
    """k robots with global ids `ids`, each with its own generator in `rngs` (same order).

    compiled=True keeps the per-robot state in numpy arrays and runs the kernels compiled;
    compiled=False keeps it in Python lists and runs them as plain Python (no numpy call per
    tick, numba never imported). Read the state (fitness, generation, genomes, evaluating,
    actions, heard_*) through either as sequences indexed by robot.
    """

    HEARD_CAPACITY = 8

    def __init__(self, ids: Sequence[int], task: str, selection_name: str, config: RobotConfig,
                 rngs: Sequence[np.random.Generator], n_robots_total: int | None = None, *,
                 compiled: bool = True, world: WorldConfig | None = None) -> None:
        self.ids = [int(i) for i in ids]
        k = len(self.ids)
        if len(rngs) != k:
            raise ValueError("one generator per robot is required")
        self.config = config
        self.rngs = list(rngs)
        self.task = tasks.task(task)
        self.select = selection(selection_name, config)
        self.forward_only = config.navigation_reward == "forward"
        self.wait_isolated = config.isolated == "inactive"
        world = world or WorldConfig()
        self.max_speed, self.max_turn = world.max_speed, math.radians(world.max_turn_deg)
        self.n_sensors = self.task.n_sensors
        self.n_genes = self.task.genome_size
        self.compiled = compiled
        kernels = (self.task.reward, controller.act, advance, hear, behaviour.observe,
                   phase_masks)
        if compiled:
            from swarmevo.robot.jit import compiled as compile_kernel

            kernels = tuple(compile_kernel(f) for f in kernels)
        (self._reward, self._act, self._advance, self._hear, self._observe,
         self._masks) = kernels
        self.every = config.broadcast_every
        total = max(self.ids) + 1 if n_robots_total is None else n_robots_total
        local_of = np.full(total, -1, dtype=np.int64)
        local_of[self.ids] = np.arange(k)

        genomes = np.empty((k, self.n_genes))
        remaining = np.empty(k, dtype=np.int64)
        for i, rng in enumerate(self.rngs):
            genomes[i], remaining[i] = self._newborn(rng)
        self.local_of = self._store(local_of)
        self.genomes = self._store(genomes)
        self.remaining = self._store(remaining)
        self.fitness = self._store(np.zeros(k))
        self.generation = self._store(np.zeros(k, dtype=np.int64))
        self.start_tick = self._store(np.zeros(k, dtype=np.int64))
        self.evaluating = self._store(np.ones(k, dtype=np.bool_))
        self.alive = self._store(np.ones(k, dtype=np.bool_))
        self.broadcasting = self._store(np.ones(k, dtype=np.bool_))
        self.receiving = self._store(np.zeros(k, dtype=np.bool_))
        """Who broadcast and who took genomes in the last step (phase_masks)."""
        self.credited = self._store(np.zeros(k, dtype=np.bool_))
        self.previous_t = self._store(np.zeros(k))
        self.previous_r = self._store(np.zeros(k))
        self.actions = self._store(np.zeros((k, 2)))
        self.behaviour = self._store(np.zeros((k, behaviour.SLOTS)))
        self.due = self._store(np.zeros(k, dtype=np.int64))
        """The robots whose phase is over, due[:counts[1]]: they change phase next tick."""
        self.counts = self._store(np.array([k, 0, 0], dtype=np.int64))
        """[robots evaluating, robots due] as `advance` left them, then the deliveries rejected
        so far."""
        self._started = False
        self.heard_n = self._store(np.zeros(k, dtype=np.int64))
        self._allocate_heard(self.HEARD_CAPACITY)

    def _store(self, array: np.ndarray):
        """State as this form keeps it: the array itself, or nested Python lists."""
        return array if self.compiled else array.tolist()

    @property
    def n_evaluating(self) -> int:
        """Robots in their evaluation phase (after the last step)."""
        return int(self.counts[0])

    @property
    def rejected(self) -> int:
        """Deliveries rejected so far (receive)."""
        return int(self.counts[2])

    @property
    def listening(self) -> np.ndarray:
        """Mask of the live robots in their listening phase (after the last step)."""
        return np.asarray(self.alive, dtype=bool) & ~np.asarray(self.evaluating, dtype=bool)

    def _newborn(self, rng: np.random.Generator) -> tuple[np.ndarray, int]:
        """A new life's random genome and first evaluation length, drawn in that order."""
        c = self.config
        return rng.uniform(-c.init_range, c.init_range, self.n_genes), self._evaluation_length(rng)

    def crash(self, i: int) -> None:
        """Robot i (batch index) goes down before it acts this tick (shared/faults.py): still,
        silent, deaf; its generation is never finished and its phase never ends."""
        self.alive[i] = False
        self.evaluating[i] = False
        self.credited[i] = False
        self.remaining[i] = DOWN
        self.heard_n[i] = 0
        n_due = int(self.counts[1])
        due = [int(self.due[q]) for q in range(n_due) if self.due[q] != i]
        for q, j in enumerate(due):
            self.due[q] = j
        self.counts[1] = len(due)

    def restart(self, i: int, rng: np.random.Generator, tick: int) -> None:
        """Robot i comes back at `tick` as a new life drawing from `rng`: a fresh genome and
        phase, as its first life began (a restarted robot process makes the same)."""
        self.rngs[i] = rng
        genome, self.remaining[i] = self._newborn(rng)
        self.genomes[i] = self._store(genome)
        self.fitness[i] = 0.0
        self.generation[i] = 0
        self.start_tick[i] = tick
        self.evaluating[i] = True
        self.alive[i] = True
        self.credited[i] = False
        self.previous_t[i] = 0.0
        self.previous_r[i] = 0.0
        self.heard_n[i] = 0
        self.behaviour[i] = self._store(np.zeros(behaviour.SLOTS))

    def _evaluation_length(self, rng: np.random.Generator) -> int:
        c = self.config
        return c.evaluation_ticks - int(rng.integers(0, c.evaluation_jitter, endpoint=True))

    def _allocate_heard(self, capacity: int) -> None:
        """Room for `capacity` heard entries per robot, keeping the entries held."""
        k, held = len(self.ids), getattr(self, "heard_sender", None)
        sender = np.zeros((k, capacity), dtype=np.int64)
        generation = np.zeros((k, capacity), dtype=np.int64)
        fit = np.zeros((k, capacity))
        genome = np.zeros((k, capacity, self.n_genes))
        if held is not None:
            h = len(held[0])
            sender[:, :h] = self.heard_sender
            generation[:, :h] = self.heard_generation
            fit[:, :h] = self.heard_fitness
            genome[:, :h] = self.heard_genome
        self.heard_sender, self.heard_generation = self._store(sender), self._store(generation)
        self.heard_fitness, self.heard_genome = self._store(fit), self._store(genome)

    def step(self, tick: int, sensors: np.ndarray, odometry: np.ndarray,
             collected: np.ndarray) -> list[GenerationRecord]:
        """`step_rows` with the sensors (k, S) and odometry (k, 2) apart."""
        return self.step_rows(tick, np.hstack([sensors, odometry]), collected)

    def step_rows(self, tick: int, readings: Sequence[Sequence[float]],
                  collected: Sequence[int]) -> list[GenerationRecord]:
        """One tick for the batch, each robot's readings one row (shared/tasks.py: its sensors,
        then its odometry). Commands land in `actions`, the broadcasting set is `evaluating`
        (with `generation`, `fitness`, `genomes`). Returns the generations finished."""
        if self.compiled:
            if type(readings) is not np.ndarray:  # rows from messages; the world's are arrays
                readings = np.array(readings, dtype=np.float64)
                collected = np.array(collected, dtype=np.int64)
        elif type(readings) is np.ndarray:
            readings, collected = readings.tolist(), np.asarray(collected).tolist()
        finished = self.begin(tick, readings, collected)
        self._act(self.genomes, readings, self.previous_t, self.previous_r, self.actions,
                  self.evaluating, self.n_sensors)
        self.counts[0], self.counts[1] = self._advance(self.remaining, self.evaluating,
                                                       self.credited, self.due)
        self._masks(tick, self.evaluating, self.alive, self.start_tick, self.every,
                    self.broadcasting, self.receiving)
        return finished

    def begin(self, tick: int, readings, collected,
              behaviour: bool = True) -> list[GenerationRecord]:
        """The first part of step_rows, up to the phase changes: the outcome of the last action
        credited (the task's reward, the behaviour sums), then the robots due change phase.
        Returns the generations finished. The rest of the tick is the controller (act) and
        the phase bookkeeping (advance), which the inline runner compiles with the broker's
        routing in one call (swarmevo/tick.py). behaviour=False, allowed only when no robot is
        due (counts[1] == 0), leaves the behaviour sums of this tick to the caller (the inline
        runner adds them in that call)."""
        if not self._started:  # a robot that joins a run late starts its first generation now
            for i in range(len(self.ids)):
                self.start_tick[i] = tick
            self._started = True
        self._reward(self.fitness, self.credited, readings, collected, self.n_sensors,
                     self.forward_only)
        if behaviour:
            self._observe(self.behaviour, self.credited, readings, self.n_sensors, tasks.N_RAYS,
                          self.max_speed, self.max_turn)
        elif self.counts[1]:
            raise ValueError("behaviour=False with robots due to change phase")
        finished: list[GenerationRecord] = []
        for q in range(int(self.counts[1])):
            self._change_phase(int(self.due[q]), tick, finished)
        return finished

    def outputs(self) -> tuple[list, list, list, list, list]:
        """(actions, generation, fitness, broadcasting, receiving) of the last step as Python
        lists, for encoding; read only."""
        if self.compiled:
            return (self.actions.tolist(), self.generation.tolist(), self.fitness.tolist(),
                    self.broadcasting.tolist(), self.receiving.tolist())
        return self.actions, self.generation, self.fitness, self.broadcasting, self.receiving

    def _change_phase(self, i: int, tick: int, finished: list[GenerationRecord]) -> None:
        if self.evaluating[i]:
            self.evaluating[i] = False
            self.remaining[i] = self.config.listening_ticks
            return
        if self.wait_isolated and self.heard_n[i] == 0:  # inactive until it hears a genome
            self.remaining[i] = 1
            return
        finished.append(self._select(i, tick))

    def _select(self, i: int, tick: int) -> GenerationRecord:
        """Selection over `heard` and the own genome, then mutation: the next generation."""
        rng, n = self.rngs[i], int(self.heard_n[i])
        pool = np.empty(n + 1)
        pool[:n] = self.heard_fitness[i][:n]
        pool[n] = self.fitness[i]
        chosen = self.select(pool, rng)
        generation = int(self.generation[i])
        if chosen == n:
            parent, parent_generation, base = self.ids[i], generation, self.genomes[i]
        else:
            parent, parent_generation, base = (int(self.heard_sender[i][chosen]),
                                               int(self.heard_generation[i][chosen]),
                                               self.heard_genome[i][chosen])
        senders, generations = self.heard_sender[i], self.heard_generation[i]
        heard = tuple(PoolEntry(int(senders[h]), int(generations[h]), float(pool[h]))
                      for h in range(n))
        record = GenerationRecord(self.ids[i], generation, int(self.start_tick[i]), tick,
                                  float(self.fitness[i]), parent, n + 1,
                                  1 + int((pool > pool[chosen]).sum()), parent_generation,
                                  *behaviour.describe(self.behaviour[i]), pool=heard)
        child = mutate(np.asarray(base, dtype=np.float64), self.config.sigma, rng,
                       self.config.gene_clip)
        self.genomes[i] = self._store(child)
        self.generation[i] += 1
        self.fitness[i] = 0.0
        self.previous_t[i] = 0.0
        self.previous_r[i] = 0.0
        self.heard_n[i] = 0
        self.behaviour[i] = self._store(np.zeros(behaviour.SLOTS))
        self.evaluating[i] = True
        self.remaining[i] = self._evaluation_length(rng)
        self.start_tick[i] = tick
        return record

    def receive(self, receivers: np.ndarray, senders: np.ndarray, generations: np.ndarray,
                fit: np.ndarray, genomes: np.ndarray) -> None:
        """Genomes delivered to robots of this batch (arrays, one row per delivery); ignored for
        robots not listening. A genome of the wrong length or with NaN/inf (genes or fitness)
        is rejected and counted.
        """
        deliveries = (receivers, senders, generations, fit, genomes)
        if not self.compiled:
            deliveries = tuple(np.asarray(a).tolist() for a in deliveries)
        self.take(deliveries, 0)

    def take(self, deliveries: tuple, first: int, rejected: int = 0) -> None:
        """receive's intake from delivery `first` on (after `rejected` more rejections), the
        deliveries as this form keeps them."""
        self.counts[2] += rejected
        while True:
            first, rejected = self._hear(self.local_of, *deliveries, self.evaluating,
                                         self.heard_sender, self.heard_generation,
                                         self.heard_fitness, self.heard_genome, self.heard_n,
                                         first, self.n_genes)
            self.counts[2] += rejected
            if first < 0:
                return
            self._allocate_heard(2 * len(self.heard_sender[0]))
