"""The mEDEA variant for a batch of k robots; the same results for any k.

Per tick, each robot: (1) credits the outcome of its previous action (reported in this tick's
observation) to its fitness if that action was an evaluation action; (2) changes phase when
its phase is over: evaluation -> listening, listening -> selection + mutation -> evaluation;
(3) acts: the controller while evaluating (and broadcasts its genome with its current
fitness), zero velocity while listening. Genomes delivered to a listening robot enter `heard`,
one entry per (sender, sender's generation); hearing a genome again updates its fitness.

Every robot draws from its own generator only (T_e, selection, mutation, initial genome),
and the kernels loop per robot, so batching changes nothing.
"""

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from robot import controller, fitness
from robot.config import RobotConfig
from robot.jit import ENABLED as JIT
from robot.jit import jit
from robot.mutation import mutate
from robot.selection import selection


def advance_rows(remaining: list[int], evaluating: Sequence[bool], credited: list[bool]) -> tuple:
    """`_advance` on Python lists, in place: (n evaluating, any phase now over)."""
    remaining[:] = [r - 1 for r in remaining]
    credited[:] = evaluating
    return sum(evaluating), min(remaining) <= 0


def _advance_lists(remaining: np.ndarray, evaluating: np.ndarray, credited: np.ndarray) -> tuple:
    """`_advance` for the uncompiled path, with `advance_rows`."""
    rem, cred = remaining.tolist(), credited.tolist()
    counts = advance_rows(rem, evaluating.tolist(), cred)
    remaining[:] = rem
    credited[:] = cred
    return counts


class GenerationRecord(NamedTuple):
    """One finished generation of one robot; `heard` counts the local population, own included;
    `chosen_rank` is 1 + the number of entries of that population fitter than the one selected
    (1: a fittest entry was selected), the selection pressure as it was realised."""

    robot: int
    generation: int
    start_tick: int
    end_tick: int
    fitness: float
    parent: int
    heard: int
    chosen_rank: int


@jit
def _advance(remaining: np.ndarray, evaluating: np.ndarray, credited: np.ndarray) -> tuple:
    """End-of-tick bookkeeping: count down phases; returns (n evaluating, any phase now over)."""
    n_eval = 0
    due = False
    for i in range(remaining.shape[0]):
        remaining[i] -= 1
        credited[i] = evaluating[i]
        if evaluating[i]:
            n_eval += 1
        if remaining[i] <= 0:
            due = True
    return n_eval, due


if not JIT:
    _advance = _advance_lists  # noqa: F811


@jit
def _hear(local_of: np.ndarray, receivers: np.ndarray, senders: np.ndarray,
          generations: np.ndarray, fit: np.ndarray, genomes: np.ndarray, evaluating: np.ndarray,
          heard_sender: np.ndarray, heard_generation: np.ndarray, heard_fitness: np.ndarray,
          heard_genome: np.ndarray, heard_n: np.ndarray, first: int) -> tuple:
    """Store deliveries [first:] in `heard`; returns (index where capacity ran out or -1, rejected)."""
    cap = heard_sender.shape[1]
    n_genes = heard_genome.shape[2]
    rejected = 0
    for d in range(first, receivers.shape[0]):
        r = receivers[d]
        if r < 0 or r >= local_of.shape[0]:
            rejected += 1
            continue
        i = local_of[r]
        if i < 0 or evaluating[i]:
            continue
        if genomes.shape[1] != n_genes or not math.isfinite(fit[d]):
            rejected += 1
            continue
        ok = True
        for g in range(n_genes):
            if not math.isfinite(genomes[d, g]):
                ok = False
                break
        if not ok:
            rejected += 1
            continue
        found = -1
        for h in range(heard_n[i]):
            if heard_sender[i, h] == senders[d] and heard_generation[i, h] == generations[d]:
                found = h
                break
        if found >= 0:
            heard_fitness[i, found] = fit[d]
            continue
        h = heard_n[i]
        if h == cap:
            return d, rejected
        heard_sender[i, h] = senders[d]
        heard_generation[i, h] = generations[d]
        heard_fitness[i, h] = fit[d]
        for g in range(n_genes):
            heard_genome[i, h, g] = genomes[d, g]
        heard_n[i] = h + 1
    return -1, rejected


def _hear_lists(local_of: np.ndarray, receivers: np.ndarray, senders: np.ndarray,
                generations: np.ndarray, fit: np.ndarray, genomes: np.ndarray,
                evaluating: Sequence[bool], heard_sender: np.ndarray,
                heard_generation: np.ndarray, heard_fitness: np.ndarray,
                heard_genome: np.ndarray, heard_n: np.ndarray, first: int) -> tuple:
    """`_hear` for the uncompiled path: every delivery's checks at once (numpy), the rest on
    Python numbers, a stored genome copied as one row. The same entries and counts."""
    cap = heard_sender.shape[1]
    n_local = local_of.shape[0]
    fit_of = fit.tolist()
    good = (np.isfinite(fit) & np.isfinite(genomes).all(axis=1)).tolist() \
        if genomes.shape[1] == heard_genome.shape[2] else [False] * len(fit_of)
    to, sender_of, generation_of = receivers.tolist(), senders.tolist(), generations.tolist()
    rejected = 0
    for d in range(first, len(to)):
        r = to[d]
        if r < 0 or r >= n_local:
            rejected += 1
            continue
        i = int(local_of[r])
        if i < 0 or evaluating[i]:
            continue
        if not good[d]:
            rejected += 1
            continue
        n = int(heard_n[i])
        pairs = zip(heard_sender[i, :n].tolist(), heard_generation[i, :n].tolist(), strict=True)
        found = next((h for h, key in enumerate(pairs)
                      if key == (sender_of[d], generation_of[d])), -1)
        if found >= 0:
            heard_fitness[i, found] = fit_of[d]
            continue
        if n == cap:
            return d, rejected
        heard_sender[i, n] = sender_of[d]
        heard_generation[i, n] = generation_of[d]
        heard_fitness[i, n] = fit_of[d]
        heard_genome[i, n] = genomes[d]
        heard_n[i] = n + 1
    return -1, rejected


if not JIT:
    _hear = _hear_lists  # noqa: F811


class RobotBatch:
    """k robots with global ids `ids`, each with its own generator in `rngs` (same order)."""

    _hear = staticmethod(_hear)

    def __init__(self, ids: Sequence[int], n_sensors: int, task: str, selection_name: str,
                 config: RobotConfig, rngs: Sequence[np.random.Generator],
                 n_robots_total: int | None = None) -> None:
        self.ids = np.asarray(ids, dtype=np.int64)
        k = self.ids.size
        if len(rngs) != k:
            raise ValueError("one generator per robot is required")
        self.config = config
        self.rngs = list(rngs)
        self.task = fitness.task_code(task)
        self.forward_only = config.navigation_reward == "forward"
        self.select = selection(selection_name, config.tournament_k)
        self.n_sensors = n_sensors
        self.n_genes = controller.genome_size(n_sensors)
        total = int(self.ids.max()) + 1 if n_robots_total is None else n_robots_total
        self.local_of = np.full(total, -1, dtype=np.int64)
        self.local_of[self.ids] = np.arange(k)

        self.genomes = np.empty((k, self.n_genes))
        self.remaining = np.empty(k, dtype=np.int64)
        for i, rng in enumerate(self.rngs):
            self.genomes[i] = rng.uniform(-config.init_range, config.init_range, self.n_genes)
            self.remaining[i] = self._evaluation_length(rng)
        self.fitness = np.zeros(k)
        self.generation = np.zeros(k, dtype=np.int64)
        self.start_tick = np.zeros(k, dtype=np.int64)
        self._started = False
        self.evaluating = np.ones(k, dtype=np.bool_)
        self.credited = np.zeros(k, dtype=np.bool_)
        self.previous = np.zeros((k, 2))
        self.actions = np.zeros((k, 2))
        self._due = False
        self.n_evaluating = k
        self.rejected = 0
        self._allocate_heard(8)

    @property
    def listening(self) -> np.ndarray:
        """Mask of robots in their listening phase (after the last step)."""
        return ~self.evaluating

    def _evaluation_length(self, rng: np.random.Generator) -> int:
        c = self.config
        return c.evaluation_ticks - int(rng.integers(0, c.evaluation_jitter, endpoint=True))

    def _allocate_heard(self, capacity: int) -> None:
        k = self.ids.size
        old = getattr(self, "heard_n", None)
        sender = np.zeros((k, capacity), dtype=np.int64)
        generation = np.zeros((k, capacity), dtype=np.int64)
        fit = np.zeros((k, capacity))
        genome = np.zeros((k, capacity, self.n_genes))
        if old is not None:
            h = self.heard_sender.shape[1]
            sender[:, :h] = self.heard_sender
            generation[:, :h] = self.heard_generation
            fit[:, :h] = self.heard_fitness
            genome[:, :h] = self.heard_genome
        else:
            self.heard_n = np.zeros(k, dtype=np.int64)
        self.heard_sender, self.heard_generation = sender, generation
        self.heard_fitness, self.heard_genome = fit, genome

    def step(self, tick: int, sensors: np.ndarray, odometry: np.ndarray,
             collected: np.ndarray) -> list[GenerationRecord]:
        """One tick for the batch; commands land in `self.actions`, the broadcasting set is
        `self.evaluating` (with `generation`, `fitness`, `genomes`). Returns finished generations."""
        if not self._started:  # a robot that joins a run late starts its first generation now
            self.start_tick[:] = tick
            self._started = True
        fitness.credit(self.fitness, self.credited, sensors, odometry, collected, self.task,
                       min(8, self.n_sensors), self.forward_only)
        finished: list[GenerationRecord] = []
        if self._due:
            for i in np.flatnonzero(self.remaining <= 0):
                self._change_phase(int(i), tick, finished)
        controller.act(self.genomes, sensors, self.previous, self.evaluating, self.actions)
        self.n_evaluating, self._due = _advance(self.remaining, self.evaluating, self.credited)
        return finished

    def step_rows(self, tick: int, readings: Sequence[Sequence[float]],
                  collected: Sequence[int]) -> list[GenerationRecord]:
        """`step` with each robot's readings in one row: its sensors, then its odometry."""
        values = np.array(readings, dtype=float)
        s = self.n_sensors
        return self.step(tick, values[:, :s], values[:, s:], np.array(collected, dtype=np.int64))

    def outputs(self) -> tuple[list, list, list, list]:
        """(actions, generation, fitness, evaluating) of the last step as Python lists, for
        encoding; read only."""
        return (self.actions.tolist(), self.generation.tolist(), self.fitness.tolist(),
                self.evaluating.tolist())

    def _change_phase(self, i: int, tick: int, finished: list[GenerationRecord]) -> None:
        if self.evaluating[i]:
            self.evaluating[i] = False
            self.remaining[i] = self.config.listening_ticks
            return
        finished.append(self._select(i, tick))

    def _select(self, i: int, tick: int) -> GenerationRecord:
        rng, n = self.rngs[i], int(self.heard_n[i])
        pool = np.empty(n + 1)
        pool[:n] = self.heard_fitness[i, :n]
        pool[n] = self.fitness[i]
        chosen = self.select(pool, rng)
        if chosen == n:
            parent, base = int(self.ids[i]), self.genomes[i]
        else:
            parent, base = int(self.heard_sender[i, chosen]), self.heard_genome[i, chosen]
        record = GenerationRecord(int(self.ids[i]), int(self.generation[i]),
                                  int(self.start_tick[i]), tick, float(self.fitness[i]),
                                  parent, n + 1, 1 + int((pool > pool[chosen]).sum()))
        self.genomes[i] = mutate(base, self.config.sigma, rng, self.config.gene_clip)
        self.generation[i] += 1
        self.fitness[i] = 0.0
        self.previous[i] = (0.0, 0.0)
        self.heard_n[i] = 0
        self.evaluating[i] = True
        self.remaining[i] = self._evaluation_length(rng)
        self.start_tick[i] = tick
        return record

    def receive(self, receivers: np.ndarray, senders: np.ndarray, generations: np.ndarray,
                fit: np.ndarray, genomes: np.ndarray) -> None:
        """Genomes delivered to robots of this batch; ignored for robots not listening.

        A genome of the wrong length or with NaN/inf (genes or fitness) is rejected and counted.
        """
        first = 0
        while True:
            first, rejected = self._hear(self.local_of, receivers, senders, generations, fit, genomes,
                                    self.evaluating, self.heard_sender, self.heard_generation,
                                    self.heard_fitness, self.heard_genome, self.heard_n, first)
            self.rejected += rejected
            if first < 0:
                return
            self._allocate_heard(2 * self.heard_sender.shape[1])
