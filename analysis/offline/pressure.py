"""Selection pressure as the operators promise it and as a run realised it.

A robot selects among its local population: the genomes it heard plus its own (generations.csv's
`heard` = n). An operator's rank law (shared.selection: P(the i-th fittest of n distinct entries is
chosen)) gives, for each n, the probability of choosing the best entry and the expected
normalised rank of the chosen entry, (i - 1) / (n - 1): 0 is the best, 1 the worst, 1/2 what
chance gives. A run's records say what happened: `chosen_rank` is 1 + the number of entries
fitter than the chosen one, so chosen_rank = 1 means a fittest entry won (ties count as best), and
`parent` = `robot` means the robot kept its own genome (by chance alone: 1 / n of the time). The
fitness values a robot compares are not alike: its own is that of a whole evaluation, a heard one
is the sender's fitness so far when it last broadcast. Selections with n = 1 choose nothing and
are left out of the rank figures (their share is reported).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from swarmevo.analysis.rundir import read_columns
from swarmevo.robot.config import RobotConfig
from swarmevo.shared import selection

COLUMNS = ("robot", "generation", "parent", "heard", "chosen_rank")


def read_selections(path: Path, horizon: int | None = None) -> np.ndarray | None:
    """(robot, generation, parent, heard, chosen_rank) rows of a generations.csv, generations
    below `horizon` only (all when None); None without a generations.csv or without those
    columns (runs made before chosen_rank was recorded)."""
    table = read_columns(path, COLUMNS, COLUMNS, np.int64)
    if table is None:
        return None
    rows = np.column_stack([table[c] for c in COLUMNS])
    if horizon is not None:
        rows = rows[rows[:, 1] < horizon]
    return rows


def promised(method: str, n: int, config: RobotConfig) -> tuple[float, float] | None:
    """(P(best chosen), expected normalised rank of the chosen entry) at population size n, from
    the operator's rank law; None if the method registered no law."""
    m = selection.METHODS.get(method)
    if m is None or m.rank_law is None:
        return None
    law = np.asarray(m.rank_law(n, m.params(config)), dtype=float)
    rank = np.arange(n) / (n - 1) if n > 1 else np.zeros(1)
    return float(law[0]), float(law @ rank)


@dataclass
class Pressure:
    """One method's selections in one condition, pooled over its runs."""

    sizes: np.ndarray  # heard (n) of every selection
    best: np.ndarray  # chosen_rank == 1
    rank: np.ndarray  # (chosen_rank - 1) / (n - 1), NaN where n = 1
    own: np.ndarray  # parent == robot

    @staticmethod
    def of(tables: Sequence[np.ndarray]) -> Pressure:
        rows = np.concatenate(tables) if tables else np.zeros((0, len(COLUMNS)), np.int64)
        n = rows[:, 3]
        with np.errstate(invalid="ignore", divide="ignore"):
            rank = np.where(n > 1, (rows[:, 4] - 1) / np.maximum(n - 1, 1), np.nan)
        return Pressure(n, rows[:, 4] == 1, rank, rows[:, 2] == rows[:, 0])

    def by_size(self, sizes: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """(number of selections, share that chose a best entry) at each n in sizes."""
        count = np.array([(self.sizes == n).sum() for n in sizes])
        share = np.array([self.best[self.sizes == n].mean() if c else np.nan
                          for n, c in zip(sizes, count, strict=True)])
        return count, share

    def summary(self, method: str, config: RobotConfig) -> dict[str, object]:
        """The report's row: population sizes, then promised and realised pressure."""
        n, choosing = self.sizes, self.sizes > 1
        row: dict[str, object] = {
            "selections": int(n.size),
            "n_mean": float(n.mean()) if n.size else float("nan"),
            "n_median": float(np.median(n)) if n.size else float("nan"),
            "n_q1": float(np.percentile(n, 25)) if n.size else float("nan"),
            "n_q3": float(np.percentile(n, 75)) if n.size else float("nan"),
            "n1_share": float((n == 1).mean()) if n.size else float("nan"),
            "own_kept": float(self.own[choosing].mean()) if choosing.any() else float("nan"),
            "own_chance": float((1.0 / n[choosing]).mean()) if choosing.any() else float("nan"),
        }
        laws = {k: promised(method, k, config) for k in np.unique(n[choosing]).tolist()}
        if choosing.any() and all(v is not None for v in laws.values()):
            weights = [(n[choosing] == k).sum() for k in laws]
            row["best_promised"] = float(np.average([v[0] for v in laws.values()], weights=weights))
            row["rank_promised"] = float(np.average([v[1] for v in laws.values()], weights=weights))
        else:
            row["best_promised"] = row["rank_promised"] = float("nan")
        row["best_realised"] = float(self.best[choosing].mean()) if choosing.any() else float("nan")
        row["rank_realised"] = float(np.nanmean(self.rank)) if choosing.any() else float("nan")
        return row


def pressure_rows(groups: Mapping[tuple, Mapping[str, Pressure]],
                  configs: Mapping[tuple, RobotConfig]) -> list[dict[str, object]]:
    """One row per (condition, method)."""
    return [{"condition": condition, "selection": method,
             **p.summary(method, configs[condition])}
            for condition, methods in groups.items() for method, p in methods.items()]
