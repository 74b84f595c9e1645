"""The generation record: one finished generation of one robot, the one definition of its fields.

Both modes write it to generations.csv (one column per field, in this order), TELEMETRY carries it
(shared/protocol.py derives its layout from these fields by name), and analysis reads it by column
name. Each field's meaning is written here, once; docs/science.md says how to read them.

Identity and timing
- robot, generation: who, and its generation (0 for its first). A (robot, generation) pair names
  one individual of the run.
- start_tick, end_tick: the tick its generation began (its genome was made, or the robot's first
  tick) and the tick its next genome was selected (its listening phase ended).
- fitness: its fitness at the end of its evaluation (the task's reward summed over its
  evaluation actions).

Selection and lineage
- parent, parent_generation: the individual whose genome was selected and mutated into this
  robot's next genome. parent == robot and parent_generation == generation: it kept its own genome
  (retention); otherwise the genome spread from `parent` to this robot. Every individual's offspring
  are the rows that name it as parent.
- heard: the local population it selected from, its own genome included (so 1/heard is the own
  genome's share of the pool; the pool itself is in pools.csv, one row per entry, own last).
- chosen_rank: 1 + the number of entries of that population fitter than the one selected (1: a
  fittest entry was selected), the selection pressure as it was realised.

Behaviour over its evaluation (the ticks credited to its fitness), from its own odometry, in
arena units (max_speed per tick at full speed) and radians (max_turn per tick)
- path: odometric path length, the sum of |v_t| * max_speed.
- displacement: odometric net displacement, |sum of v_t * max_speed along the heading|, the
  heading dead-reckoned from v_r * max_turn; exact while nothing pushes the robot sideways.
- backward: the share of its evaluation ticks with v_t < 0 (moving backwards: driving so, or,
  with forward-only motors, pushed back in a collision).
- mean_vr, mean_abs_vr: the mean of v_r and of |v_r| (normalised, in [-1, 1] and [0, 1]).
- flip_rate: the share of consecutive evaluation ticks on which v_r changed sign.
- min_obstacle: the mean over its evaluation ticks of the minimum obstacle-ray activation
  (1: nothing in range, 0: touching).
"""

from typing import NamedTuple


class PoolEntry(NamedTuple):
    """One genome heard by a listening robot: who sent it, from which generation, its fitness."""

    sender: int
    generation: int
    fitness: float


class GenerationRecord(NamedTuple):
    """One finished generation of one robot (the module docstring defines each field). `pool` is
    not a column: it holds the genomes heard (own genome excluded), in the order heard."""

    robot: int
    generation: int
    start_tick: int
    end_tick: int
    fitness: float
    parent: int
    heard: int
    chosen_rank: int
    parent_generation: int
    path: float
    displacement: float
    backward: float
    mean_vr: float
    mean_abs_vr: float
    flip_rate: float
    min_obstacle: float
    pool: tuple[PoolEntry, ...] = ()

    def row(self) -> tuple:
        """The record's columns (COLUMNS), in order."""
        return self[:N_COLUMNS]

    def pool_rows(self) -> list[tuple]:
        """Its pool as pools.csv rows (POOL_COLUMNS): the genomes heard, then its own."""
        own = (self.robot, self.generation, self.robot, self.generation, self.fitness)
        return [(self.robot, self.generation, *entry) for entry in self.pool] + [own]


COLUMNS: tuple[str, ...] = tuple(f for f in GenerationRecord._fields if f != "pool")
"""generations.csv's columns, in order (a run that restarts robots adds `incarnation`)."""
N_COLUMNS = len(COLUMNS)
DESCRIPTORS: tuple[str, ...] = COLUMNS[COLUMNS.index("path"):]
"""The behaviour descriptors: the columns from `path` on (robot/behaviour.py makes them)."""
TYPES: dict[str, type] = {name: GenerationRecord.__annotations__[name] for name in COLUMNS}
"""Each column's type, int or float (TELEMETRY carries an int as u4, a float as f8)."""
POOL_TYPES: dict[str, type] = {"robot": int, "generation": int, "sender": int,
                               "sender_generation": int, "fitness": float}
"""pools.csv's columns and their types: one row per entry of the population each robot selected
from (its owner, then PoolEntry's fields)."""
POOL_COLUMNS = tuple(POOL_TYPES)
