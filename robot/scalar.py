"""The mEDEA batch for a few robots, its tick in plain Python: no numpy call per tick.

A robot process hosting one robot spends more on numpy's per-call overhead, and on the cache
that 50 such processes share, than on the arithmetic (50 robots, one per process, interleaved
runs: a median of 163 ticks/s with the array tick, 194 with this one). `ScalarRobots` keeps the
per-tick state of `RobotBatch` in Python lists and steps it with the same float operations in
the same order as the kernels (`controller.act_row`, `fitness.navigation_row`), so both give
bit-identical results (tests/test_scalar.py); phase changes, selection and deliveries are
`RobotBatch`'s own.
"""

from collections.abc import Sequence

import numpy as np

from robot.controller import act_row
from robot.fitness import FORAGING, navigation_row
from robot.medea import GenerationRecord, RobotBatch, _hear_lists, advance_rows


class ScalarRobots(RobotBatch):
    """`RobotBatch` with `fitness`, `generation`, `start_tick`, `remaining`, `evaluating`,
    `credited`, `previous` and `actions` as Python lists (rows of two for the last two);
    `genomes` stays an array (changed once per generation), mirrored as rows of floats."""

    _hear = staticmethod(_hear_lists)  # takes `evaluating` as a list

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        for name in ("fitness", "generation", "start_tick", "remaining", "evaluating",
                     "credited", "previous", "actions"):
            setattr(self, name, getattr(self, name).tolist())
        self._rows = self.genomes.tolist()

    @property
    def listening(self) -> np.ndarray:
        return ~np.array(self.evaluating, dtype=bool)

    def step(self, tick: int, sensors: np.ndarray, odometry: np.ndarray,
             collected: np.ndarray) -> list[GenerationRecord]:
        return self.step_rows(tick, np.hstack([sensors, odometry]).tolist(), collected.tolist())

    def step_rows(self, tick: int, readings: Sequence[Sequence[float]],
                  collected: Sequence[int]) -> list[GenerationRecord]:
        if not self._started:
            self.start_tick = [tick] * len(self.start_tick)
            self._started = True
        n_s = self.n_sensors
        n_obstacle = min(8, n_s)
        fit, credited = self.fitness, self.credited
        for i, c in enumerate(credited):
            if not c:
                continue
            if self.task == FORAGING:
                fit[i] = fit[i] + collected[i]
            else:
                row = readings[i]
                fit[i] = fit[i] + navigation_row(row[:n_obstacle], row[n_s], row[n_s + 1],
                                                self.forward_only)
        finished: list[GenerationRecord] = []
        if self._due:
            for i, left in enumerate(self.remaining):
                if left <= 0:
                    self._change_phase(i, tick, finished)
        self._act(readings)
        self.n_evaluating, self._due = advance_rows(self.remaining, self.evaluating, credited)
        return finished

    def outputs(self) -> tuple[list, list, list, list]:
        return self.actions, self.generation, self.fitness, self.evaluating

    def _act(self, readings: Sequence[Sequence[float]]) -> None:
        for i, ev in enumerate(self.evaluating):
            if not ev:
                self.actions[i] = [0.0, 0.0]
                continue
            p0, p1 = self.previous[i]
            out = act_row(self._rows[i], readings[i], p0, p1, self.n_sensors)
            self.actions[i] = out
            self.previous[i] = out

    def _select(self, i: int, tick: int) -> GenerationRecord:
        record = super()._select(i, tick)
        self._rows[i] = self.genomes[i].tolist()
        return record
