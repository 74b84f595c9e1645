"""Selection from lineage: the Price decomposition of each cohort's change, per run.

The contract (generations.csv and pools.csv as shared/generation.py describes their fields):

- An individual i is one (robot, generation) row of a run's generations.csv; cohort g is every
  row with generation == g (one per robot). Row (r, g) names, as (parent, parent_generation),
  the individual whose genome was selected and mutated into r's genome of generation g + 1; that
  child is individual (r, g + 1), and the child's z is its own row's value.
- Offspring count w_i: the number of rows anywhere in the run that name i as parent.
  w_i = w_own_i + w_spread_i: w_own_i = 1 when i's own row names i (retention), else 0;
  w_spread_i, its offspring in other robots.
- From pools.csv (the population each row selected from, own genome last): w_env_i = the sum,
  over every pool entry that is i, of 1 / (that pool's size): the offspring i could expect if
  choice within pools ignored fitness (as Random selection does), so environment-driven: getting
  into pools by meeting listeners, and being kept in one's own pool. w_task_i = w_i - w_env_i:
  what the method's choice by fitness adds. reached_i: the number of distinct other robots whose
  pools held i (listeners reached), a per-individual value like the descriptors. Only the pools
  of recorded rows count (a pool is its contiguous block of pools.csv rows, and of a pair with
  several blocks the first); an individual listed k times in one pool counts k / size.
- Price's equation for cohort g and any per-individual value z (fitness, a behaviour
  descriptor, reached), exactly:

      mean(w) dz = cov(w, z) + E(w δz)

  δz_i = (mean z over i's offspring) - z_i, weight 0 when w_i = 0; dz (Δz̄) = the mean z of the
  offspring of cohort g (each offspring once, wherever it sits) - the mean z of cohort g; cov is
  the population covariance (ddof 0) over the cohort and E its mean. Selection
  S = cov(w, z) / mean(w), transmission T = E(w δz) / mean(w) = dz - S. S_own, S_spread, S_env
  and S_task are cov(w_own, z), cov(w_spread, z), cov(w_env, z), cov(w_task, z) over mean(w),
  so that S = S_own + S_spread = S_env + S_task.
- Cohorts: g = 0 .. C - 3, C the generations completed by every robot (children sit mostly in
  cohort g + 1, rarely g + 2), and of those only cohorts whose every offspring has its row; a
  cohort with mean(w) == 0 is left out.

A run recorded before lineage was (no parent_generation column) has none: read_lineage gives
None. Without pools.csv, w_env, w_task, S_env and S_task are NaN and there is no `reached`. A run
that restarted robots numbers a new life's generations from 0 again; (robot, generation) is the
identity all the same, and the first row of a pair is kept.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from swarmevo.analysis.offline.measures import window_start
from swarmevo.analysis.rundir import GENERATIONS, POOLS, read_columns
from swarmevo.shared import generation

LINEAGE_COLUMNS = ("robot", "generation", "fitness", "parent", "parent_generation")
"""The generations.csv columns a lineage needs; without them a run has none."""
DESCRIPTORS = generation.DESCRIPTORS
"""Behaviour descriptors taken as z when generations.csv has them."""
POOL_COLUMNS = ("robot", "generation", "sender", "sender_generation")
REACHED = "reached"
PRICE_COLUMNS = ("generation", "n", "w_mean", "dz", "S", "T", "S_own", "S_spread", "S_env",
                 "S_task")
"""One cohort's decomposition for one z."""
MEAN_COLUMNS = ("generation", "z", "runs", "w_mean", "dz", "S", "T", "S_own", "S_spread", "S_env",
                "S_task")
"""A condition's mean over runs, one row per generation and z."""
_TERMS = ("S", "S_own", "S_spread", "S_env", "S_task")
_WEIGHTS = ("w", "w_own", "w_spread", "w_env", "w_task")


@dataclass(frozen=True)
class Lineage:
    """One run's individuals, sorted by (robot, generation), and who made whom (row indices)."""

    robot: np.ndarray  # (N,) int64
    generation: np.ndarray  # (N,) int64
    parent: np.ndarray  # (N,) row of the individual this row selected; -1 if it has no row
    child: np.ndarray  # (N,) row of (robot, generation + 1); -1 if it has none
    values: np.ndarray  # (N, k) fitness, then the descriptors present
    names: tuple[str, ...]  # the columns of `values`
    pool_owner: np.ndarray | None  # (E,) row whose pool holds the entry; None without pools.csv
    pool_member: np.ndarray | None  # (E,) row of the entry's individual; -1 if it has no row
    pool_size: np.ndarray | None  # (E,) number of entries in the entry's pool


def _finder(keys: np.ndarray):
    """A function giving the index in sorted unique int `keys` of each query key, -1 where absent:
    a dense table when the keys are small (robot * span + generation), else a binary search."""
    top = int(keys[-1]) + 1 if keys.size else 0
    if keys.size and keys[0] >= 0 and top <= 16 * keys.size + 4096:
        table = np.full(top + 1, -1, dtype=np.int64)  # the last slot: any key out of range
        table[keys] = np.arange(keys.size)
        return lambda query: table[np.where((query >= 0) & (query < top), query, top)]

    def search(query: np.ndarray) -> np.ndarray:
        if keys.size == 0:
            return np.full(query.shape, -1, dtype=np.int64)
        at = np.minimum(np.searchsorted(keys, query), keys.size - 1)
        return np.where(keys[at] == query, at, -1)
    return search


def lineage(columns: Mapping[str, np.ndarray], pools: Mapping[str, np.ndarray] | None = None
            ) -> Lineage:
    """Build a run's lineage from generations.csv's columns (LINEAGE_COLUMNS, and any DESCRIPTORS)
    and pools.csv's (POOL_COLUMNS), or no pools."""
    robot = np.asarray(columns["robot"]).astype(np.int64)
    generation = np.asarray(columns["generation"]).astype(np.int64)
    parent = np.asarray(columns["parent"]).astype(np.int64)
    parent_generation = np.asarray(columns["parent_generation"]).astype(np.int64)
    pool = None if pools is None else {c: np.asarray(pools[c]).astype(np.int64)
                                       for c in POOL_COLUMNS}
    gens = [generation, parent_generation] + ([pool["generation"], pool["sender_generation"]]
                                              if pool else [])
    span = int(max((g.max() for g in gens if g.size), default=0)) + 2  # (r, g) -> r * span + g

    keys, first = np.unique(robot * span + generation, return_index=True)
    find = _finder(keys)
    names = ("fitness", *(d for d in DESCRIPTORS if d in columns))
    values = np.column_stack([np.asarray(columns[c], dtype=float)[first] for c in names])
    robot, generation = robot[first], generation[first]
    found = find(parent[first] * span + parent_generation[first])
    child = find(keys + 1)
    owner = member = size = None
    if pool is not None:
        key = pool["robot"] * span + pool["generation"]
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])  # a pool's rows are contiguous
        block = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, key.size]))
        first_block = np.zeros(starts.size, dtype=bool)
        first_block[np.unique(key[starts], return_index=True)[1]] = True  # a pair's first pool
        owner = find(key)
        kept = (owner >= 0) & first_block[block]
        size = np.bincount(block[kept], minlength=starts.size)[block[kept]].astype(float)
        owner = owner[kept]
        member = find(pool["sender"] * span + pool["sender_generation"])[kept]
    return Lineage(robot, generation, found, child, values, names, owner, member, size)


def read_lineage(directory: Path) -> Lineage | None:
    """A run directory's lineage from generations.csv and pools.csv (if any); None when
    generations.csv is missing or has no lineage columns. ValueError on a malformed file."""
    table = read_columns(Path(directory) / GENERATIONS, (*LINEAGE_COLUMNS, *DESCRIPTORS),
                          LINEAGE_COLUMNS)
    if table is None:
        return None
    pools = read_columns(Path(directory) / POOLS, POOL_COLUMNS, POOL_COLUMNS, np.int64)
    return lineage(table, pools)


def offspring(lin: Lineage) -> dict[str, np.ndarray]:
    """Per individual: w, w_own, w_spread, w_env, w_task (the last two NaN without pools)."""
    n = lin.robot.size
    named = lin.parent >= 0
    w = np.bincount(lin.parent[named], minlength=n).astype(float)
    own = (lin.parent == np.arange(n)).astype(float)
    if lin.pool_member is None:
        env = np.full(n, np.nan)
    else:
        listed = lin.pool_member >= 0
        env = np.bincount(lin.pool_member[listed], weights=1.0 / lin.pool_size[listed],
                          minlength=n)
    return {"w": w, "w_own": own, "w_spread": w - own, "w_env": env, "w_task": w - env}


def reached(lin: Lineage) -> np.ndarray | None:
    """Per individual: the number of distinct other robots whose pools held it; None without
    pools."""
    if lin.pool_member is None:
        return None
    n = lin.robot.size
    member, owner = lin.pool_member, lin.pool_owner
    other = member >= 0
    other[other] = lin.robot[owner[other]] != lin.robot[member[other]]
    robots, listener = np.unique(lin.robot[owner[other]], return_inverse=True)
    heard = np.zeros((n, robots.size), dtype=bool)  # individual x listening robot
    heard[member[other], listener] = True
    return heard.sum(axis=1).astype(float)


def complete(lin: Lineage) -> int:
    """Generations completed by every robot: the shortest run of generations 0, 1, ... of any
    robot present."""
    if lin.robot.size == 0:
        return 0
    start = np.flatnonzero(np.r_[True, lin.robot[1:] != lin.robot[:-1]])  # rows sorted by robot
    robot = np.repeat(np.arange(start.size), np.diff(np.r_[start, lin.robot.size]))
    position = np.arange(lin.robot.size) - start[robot]
    return int(np.bincount(robot, weights=lin.generation == position).min())


def _sums(group: np.ndarray, values: np.ndarray, size: int) -> np.ndarray:
    """(size, k) sums of the rows of values (m, k) by group (m,)."""
    return np.column_stack([np.bincount(group, weights=values[:, k], minlength=size)
                            for k in range(values.shape[1])])


def price(generation: np.ndarray, z: np.ndarray, weights: Mapping[str, np.ndarray],
          parent: np.ndarray, child: np.ndarray, last: int) -> np.ndarray:
    """The decomposition of cohorts 0..last, (cohorts, k, PRICE_COLUMNS), one entry per z column.

    generation (N,) of every individual; z (N, k); weights: w, w_own, w_spread, w_env, w_task (N,);
    parent (N,): row of the individual each row selected (-1: none), child (N,): row of the
    individual that selection made (-1: none). Cohorts with an offspring lacking its row, or with
    mean(w) == 0, are left out.
    """
    k = z.shape[1]
    size = max(last + 1, 0)
    if size == 0 or generation.size == 0:
        return np.zeros((0, k, len(PRICE_COLUMNS)))
    members = np.flatnonzero(generation <= last)
    g = generation[members]
    n = np.bincount(g, minlength=size).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = _sums(g, z[members], size) / n[:, None]
        centred = z[members] - mean[g]
        w = weights["w"][members]
        w_mean = np.bincount(g, weights=w, minlength=size) / n
        covs = [_sums(g, centred * weights[name][members][:, None], size) / n[:, None]
                for name in _WEIGHTS]
        made = np.flatnonzero((parent >= 0) & (generation[np.maximum(parent, 0)] <= last))
        p, c = parent[made], child[made]
        cohort = generation[p]
        unrecorded = np.bincount(cohort[c < 0], minlength=size) > 0
        p, c, cohort = p[c >= 0], c[c >= 0], cohort[c >= 0]
        dz = _sums(cohort, z[c] - mean[cohort], size) / (w_mean * n)[:, None]
        transmitted = _sums(cohort, z[c] - z[p], size) / n[:, None]
        per_w = 1.0 / w_mean[:, None]
        table = np.stack([np.broadcast_to(np.arange(size, dtype=float)[:, None], (size, k)),
                          np.broadcast_to(n[:, None], (size, k)),
                          np.broadcast_to(w_mean[:, None], (size, k)), dz, covs[0] * per_w,
                          transmitted * per_w, *(cov * per_w for cov in covs[1:])], axis=2)
    kept = (n > 0) & ~unrecorded & (w_mean > 0)
    return table[kept]


@dataclass(frozen=True)
class Selection:
    """One run's decomposition: `table` (cohorts, len(names), PRICE_COLUMNS), z named `names`."""

    names: tuple[str, ...]
    table: np.ndarray

    def records(self) -> list[dict[str, object]]:
        """One record per cohort and z: generation, z, then PRICE_COLUMNS after generation."""
        return [{"generation": int(row[0]), "z": name, "n": int(row[1]),
                 **dict(zip(PRICE_COLUMNS[2:], map(float, row[2:]), strict=True))}
                for cohort in self.table for name, row in zip(self.names, cohort, strict=True)]


def selection(lin: Lineage, last: int | None = None) -> Selection:
    """The decomposition of every cohort 0..C-3 (and <= last, if given) for fitness, each
    descriptor and reached."""
    counts = offspring(lin)
    z, names = lin.values, lin.names
    far = reached(lin)
    if far is not None:
        z, names = np.column_stack([z, far]), (*names, REACHED)
    top = complete(lin) - 3 if last is None else min(complete(lin) - 3, last)
    return Selection(names, price(lin.generation, z, counts, lin.parent, lin.child, top))


def behaviour(lin: Lineage, horizon: int) -> dict[str, tuple[float, float]]:
    """Per descriptor (and reached): (first, last), the mean over the swarm's first and last W
    generations of the cohort mean, over generations 0..G-1, G = min(complete, horizon) and W
    the f_c window's length (measures.window_start): the behaviour a run starts and ends with,
    beside f_0 and f_c. Empty when no generation is complete."""
    top = min(complete(lin), horizon)
    if top <= 0:
        return {}
    z, names = lin.values, lin.names
    far = reached(lin)
    if far is not None:
        z, names = np.column_stack([z, far]), (*names, REACHED)
    kept = lin.generation < top
    g = lin.generation[kept]
    means = _sums(g, z[kept], top) / np.bincount(g, minlength=top)[:, None]
    width = top - window_start(top)
    return {name: (float(means[:width, k].mean()), float(means[top - width:, k].mean()))
            for k, name in enumerate(names) if name != "fitness"}


def condition_means(runs: Sequence[Selection]) -> list[dict[str, object]]:
    """Mean over runs of each generation's and z's decomposition (MEAN_COLUMNS), where `runs` is
    how many runs have that cohort and z; a column's mean is over the runs where it is not NaN
    (S_env and S_task need pools.csv). Rows: by z (in the order the runs name them), then by
    generation."""
    names = list(dict.fromkeys(name for run in runs for name in run.names))
    top = max((int(run.table[:, 0, 0].max()) for run in runs if run.table.size), default=-1)
    shape = (top + 1, len(names), len(PRICE_COLUMNS))
    total, count, present = np.zeros(shape), np.zeros(shape), np.zeros(shape[:2])
    for run in runs:
        if not run.table.size:
            continue
        at = run.table[:, 0, 0].astype(int)
        columns = [names.index(name) for name in run.names]
        block = np.zeros((at.size, len(names), len(PRICE_COLUMNS)))
        block[:, columns] = run.table
        finite = np.zeros(block.shape, bool)
        finite[:, columns] = np.isfinite(run.table)
        total[at] += np.where(finite, block, 0.0)
        count[at] += finite
        present[at[:, None], columns] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / count
    index = {c: PRICE_COLUMNS.index(c) for c in MEAN_COLUMNS if c in PRICE_COLUMNS}
    return [{"generation": g, "z": name, "runs": int(present[g, k]),
             **{c: float(mean[g, k, i]) for c, i in index.items() if c != "generation"}}
            for k, name in enumerate(names) for g in range(top + 1) if present[g, k]]


def shares(rows: Sequence[Mapping[str, object]], z: str = "fitness") -> dict[str, float]:
    """For the rows of one method (condition_means), z only: the mean over generations of dz, S,
    T and each part of S, and each part's share of S (its mean over S's mean)."""
    picked = [r for r in rows if r["z"] == z]
    if not picked:
        return {}
    out = {c: float(np.mean([r[c] for r in picked])) for c in ("dz", "T", *_TERMS)}
    out["cohorts"] = len(picked)
    with np.errstate(invalid="ignore", divide="ignore"):
        for c in _TERMS[1:]:
            out[f"{c}_share"] = float(np.float64(out[c]) / out["S"])
    return out
