"""Run records: generations.csv and pools.csv (appended as generations finish), swarm fitness,
summary.json.

A run is finished exactly when its summary.json exists: one process writes it, last and
atomically (the inline runner, the distributed launcher, or a recorder started with
--write-summary); a run that failed gets failure.json instead.
"""

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from swarmevo.shared import generation
from swarmevo.shared.generation import GenerationRecord

SUMMARY = "summary.json"
FAILURE = "failure.json"
RECORDS = "records.json"
"""The recorder's account of a distributed run (records and every node's counts), which the
launcher completes into summary.json or failure.json."""

GENERATIONS = "generations.csv"
POOLS = "pools.csv"
CONFIG = "config.toml"
RECORDING = "recording.rrd"
"""The rerun recording (analysis/live/rrd_writer.py writes it, unless run.record is off)."""
GENERATION_COLUMNS = generation.COLUMNS


def read_columns(path: Path, wanted: Sequence[str], required: Sequence[str] = (),
                 dtype: type = float) -> dict[str, np.ndarray] | None:
    """The `wanted` columns of a record file (generations.csv, pools.csv) that it has, by header
    name, as `dtype` arrays; None without the file or without every `required` column."""
    try:
        with open(path) as f:
            header = f.readline().strip().split(",")
    except FileNotFoundError:
        return None
    if not set(required) <= set(header):
        return None
    names = [c for c in wanted if c in header]
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=dtype,
                       usecols=[header.index(c) for c in names])
    if table.size == 0:
        table = np.zeros((0, len(names)), dtype=dtype)
    return {c: table[:, k] for k, c in enumerate(names)}


def format_row(row: Sequence) -> str:
    """One CSV line; floats in repr form so a re-read gives the same value."""
    return ",".join(repr(float(v)) if isinstance(v, float) else str(int(v)) for v in row) + "\n"


class GenerationsWriter:
    """Appends generation records to generations.csv and their pools to pools.csv in the run
    directory `out`, flushing each batch, so a crash loses at most the tick in flight. With
    `lives`, generations.csv has a last column `incarnation`: the life each row belongs to."""

    def __init__(self, out: Path, lives: bool = False) -> None:
        out = Path(out)
        self.lives = lives
        self.columns = GENERATION_COLUMNS + (("incarnation",) if lives else ())
        self._file = open(out / GENERATIONS, "w", encoding="ascii", newline="")
        self._pools = open(out / POOLS, "w", encoding="ascii", newline="")
        self._file.write(",".join(self.columns) + "\n")
        self._pools.write(",".join(generation.POOL_COLUMNS) + "\n")
        self._file.flush()
        self._pools.flush()
        self.rows = 0

    def write(self, records: Sequence[GenerationRecord], lives: Sequence[int] = ()) -> None:
        """The records in order; `lives` (one per record) when the writer was made with lives."""
        if not records:
            return
        if self.lives:
            lines = [format_row(r.row() + (life,)) for r, life in zip(records, lives, strict=True)]
        else:
            lines = [format_row(r.row()) for r in records]
        self._pools.write("".join(format_row(p) for r in records for p in r.pool_rows()))
        self._pools.flush()
        self._file.write("".join(lines))
        self._file.flush()
        self.rows += len(lines)

    def close(self) -> None:
        for f in (self._pools, self._file):
            if not f.closed:
                f.close()


class SwarmFitness:
    """F_s(g) = sum over robots of each robot's fitness in its own g-th generation."""

    def __init__(self, n_robots: int) -> None:
        self.n = n_robots
        self._by_robot: list[list[float]] = [[] for _ in range(n_robots)]
        self._life = [0] * n_robots
        self._offset = [0] * n_robots

    def add(self, robot: int, generation: int, fitness: float, lives: bool = False) -> int:
        """One robot's next generation; returns its life (0 for its first). With `lives` (a run
        that restarts robots), a robot whose generation numbering starts again at 0 has begun
        a new life (a restarted process: incarnation), whose series goes on where the previous
        life's ended. ValueError if the row does not continue the robot's series."""
        series = self._by_robot[robot]
        done = len(series) - self._offset[robot]
        if lives and generation == 0 and done > 0:
            self._life[robot] += 1
            self._offset[robot] = len(series)
            done = 0
        if generation != done:
            raise ValueError(f"robot {robot}: generation {generation} after {done - 1}")
        series.append(fitness)
        return self._life[robot]

    @property
    def complete(self) -> int:
        """Generations completed by every robot."""
        return min((len(s) for s in self._by_robot), default=0)

    def new_values(self) -> list[tuple[int, float]]:
        """(generation, F_s) for generations completed since the last call."""
        g = self.complete
        done = getattr(self, "_reported", 0)
        self._reported = g
        return [(k, float(sum(s[k] for s in self._by_robot))) for k in range(done, g)]

    def values(self) -> list[float]:
        g = self.complete
        if g == 0:
            return []
        table = np.array([s[:g] for s in self._by_robot])
        return [float(v) for v in table.sum(axis=0)]


def write_json_atomic(path: Path, data: dict) -> None:
    """Write JSON through a temporary file and rename, so readers never see half a file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def start_run(out: Path) -> None:
    """Forget the outcome of an earlier run in the directory `out` (reused with --force), so it
    does not look finished while this one runs."""
    for name in (SUMMARY, FAILURE, RECORDS):
        (Path(out) / name).unlink(missing_ok=True)


def read_json(path: Path) -> dict:
    """A JSON object written by write_json_atomic; {} if there is none."""
    try:
        data = json.loads(Path(path).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def account_failure(summary: dict) -> str | None:
    """Why a distributed run's account is incomplete (a node alive at END sent no STATS, or
    counts that must balance do not: docs/protocol.md §8.2), in one line; None if it is complete.
    An account from before these keys existed counts as complete."""
    if summary.get("account_complete", True):
        return None
    parts = []
    if missing := summary.get("missing_stats"):
        parts.append("no STATS from " + ", ".join(missing))
    for kind, c in (summary.get("unbalanced") or {}).items():
        parts.append(f"{kind} sent {c['sent']} received {c['received']}")
    return "the account is incomplete: " + ("; ".join(parts) or "no END")


def finish_run(out: Path, summary: dict, failure: str | None) -> dict:
    """The last write of a distributed run: summary.json, or failure.json naming `failure`, with
    `ok` set; the recorder's records.json (folded into it) goes. Returns what was written."""
    out = Path(out)
    summary = {**summary, "ok": failure is None}
    if failure:
        summary["failure"] = failure
    write_json_atomic(out / (FAILURE if failure else SUMMARY), summary)
    (out / RECORDS).unlink(missing_ok=True)
    return summary
