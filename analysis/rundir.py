"""The run directory: the one owner of its files, and the run records written into it.

`RunDirectory(path)` names every file of a run directory (the names below are defined here and
nowhere else; tests/test_rundir.py fails on a copy of one outside this module), reads its
config.toml through the one validator (comms.runfile.config_from_dict: a run made by an older
version, with fewer keys, reads with the defaults) and writes its outcome: `finish()`, which both
modes call, writes summary.json (or failure.json) last and atomically, so a run is finished
exactly when its summary.json exists. Also here: generations.csv and pools.csv (appended as
generations finish, GenerationsWriter) and swarm fitness (SwarmFitness).

summary.json has one schema, in both modes: every key of COMMON_KEYS (the same meaning in both
modes; `ok` always there), then INLINE_KEYS in an inline run, DISTRIBUTED_KEYS (the recorder's
account, docs/protocol.md §8.2) in a distributed one, and LAUNCHER_KEYS when the launcher ran it
(a recorder started by hand with --write-summary has none of them). failure.json has the same
keys as far as the failed run got them (null where it has no value), `ok` false, and FAILURE_KEYS.
A summary.json made by an older version may lack keys: an inline one has no `ok` (it was ok), a
distributed one no task, selection, robots or seed.
"""

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from swarmevo.shared import generation
from swarmevo.shared.config import Config, config_from_dict
from swarmevo.shared.generation import GenerationRecord
from swarmevo.shared.runconfig import RunConfig, load_toml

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
LOGS = "logs"
"""The distributed launcher's folder: one log per process, COMMANDS and EXTERNAL."""
COMMANDS = "commands.txt"
EXTERNAL = "external.txt"
RUN_FILES = (CONFIG, GENERATIONS, POOLS, SUMMARY, FAILURE, RECORDS, RECORDING, LOGS, COMMANDS,
             EXTERNAL)
"""Every name of a run directory (LOGS, COMMANDS and EXTERNAL: distributed only)."""
GENERATION_COLUMNS = generation.COLUMNS

COMMON_KEYS: dict[str, str] = {
    "ok": "true in summary.json; false in failure.json, whose `failure` says why",
    "mode": "inline or distributed",
    "task": "run.task", "selection": "run.selection", "robots": "run.robots", "seed": "run.seed",
    "ticks": "ticks stepped (run.steps)",
    "wall_s": "wall-clock seconds of the tick loop",
    "ticks_per_s": "ticks / wall_s",
    "generations_complete": "generations completed by every robot",
    "generation_rows": "rows of generations.csv",
    "swarm_fitness": "F_s per generation completed by every robot (SwarmFitness)",
    "broadcasts": "broadcasts routed", "deliveries": "deliveries made",
    "lost": "deliveries lost (comms.loss)",
    "rejected": "well-formed payloads a rule refused (docs/protocol.md §3.1): inline, the "
                "deliveries robots refused",
    "food_collected": "food items taken in the whole run",
}
"""summary.json's keys in both modes, each meaning the same in both."""
INLINE_KEYS: dict[str, str] = {
    "setup_s": "seconds to build the simulation (compilation included)",
}
DISTRIBUTED_KEYS: dict[str, str] = {
    "clock": "lockstep or realtime", "wall_total_s": "the recorder's wall-clock seconds",
    "missing_broadcasts": "announced broadcasts the broker routed without (§9)",
    "late": "lockstep: (robot, tick) pairs that missed the deadline",
    "stale": "realtime: (robot, tick) pairs whose held command was not for that tick",
    "malformed": "payloads that do not decode, summed over every node (§3.1)",
    "foreign": "payloads not from the node their key names, summed over every node (§3.1)",
    "intruders": "sessions that logged in with a run credential under another session id (§1.3)",
    "robots_lost": "robot id -> tick its token was last lost",
    "robots_rejoined": "robot id -> tick it came back and was kept (§8.1)",
    "robots_refused": "robot id -> tick it came back and was refused (§8.1)",
    "records_complete": "every row was written (lockstep) or END came (realtime)",
    "stats_from": "the nodes whose STATS came",
    "messages": "per key topic, payloads sent and received, summed over every node",
    "account_complete": "END came, missing_stats and unbalanced are empty (§8.2)",
    "missing_stats": "nodes alive at END whose STATS never came",
    "unbalanced": "message counts that must balance and do not (§8.2)",
    "balance_checked": "the message kinds whose balance was checked (§8.2)",
}
"""The recorder's account of a distributed run (records.json, docs/protocol.md §6-8)."""
LAUNCHER_KEYS: dict[str, str] = {
    "processes": "processes started, by role", "broker_in": "run.broker_in",
    "robots_per_process": "robots in each robot process",
    "launcher_wall_s": "the launcher's wall-clock seconds",
    "restarts": "process -> times the launcher started it again",
    "external_robots": "robot processes started from outside (--external-robots)",
    "exit_codes": "process -> its non-zero exit status",
}
"""What the distributed launcher adds to the recorder's account."""
FAILURE_KEYS: dict[str, str] = {"failure": "why the run failed, one line"}
"""failure.json only."""


class RunDirectory:
    """One run directory: the path of each of its files, its config read through the validator,
    and its outcome (start, then finish last)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDirectory({str(self.path)!r})"

    @property
    def config_file(self) -> Path:
        """The fully resolved configuration: `swarmevo run --config` it to run it again."""
        return self.path / CONFIG

    @property
    def generations_file(self) -> Path:
        return self.path / GENERATIONS

    @property
    def pools_file(self) -> Path:
        return self.path / POOLS

    @property
    def summary_file(self) -> Path:
        return self.path / SUMMARY

    @property
    def failure_file(self) -> Path:
        return self.path / FAILURE

    @property
    def records_file(self) -> Path:
        return self.path / RECORDS

    @property
    def recording_file(self) -> Path:
        return self.path / RECORDING

    @property
    def logs_dir(self) -> Path:
        return self.path / LOGS

    @property
    def commands_file(self) -> Path:
        """Every command line the launcher ran, one a line."""
        return self.logs_dir / COMMANDS

    @property
    def external_file(self) -> Path:
        """The command line of each external robot process (--external-robots)."""
        return self.logs_dir / EXTERNAL

    def log_file(self, process: str) -> Path:
        """The log of one process of a distributed run (its stdout and stderr)."""
        return self.logs_dir / f"{process}.log"

    @property
    def finished(self) -> bool:
        """Whether the run finished: its summary.json exists (finish writes it last)."""
        return self.summary_file.is_file()

    def config(self) -> Config:
        """The run's Config, read through the one validator (comms.runfile.config_from_dict), so
        keys a run of an older version did not write take their defaults. FileNotFoundError
        without config.toml; ConfigError if it does not pass."""
        if not self.config_file.is_file():
            raise FileNotFoundError(f"{self.path}: not a run directory (no {CONFIG})")
        return config_from_dict(load_toml(self.config_file))

    def summary(self) -> dict[str, Any]:
        """summary.json; {} while the run is unfinished."""
        return read_json(self.summary_file)

    def failure(self) -> dict[str, Any]:
        """failure.json; {} unless the run failed."""
        return read_json(self.failure_file)

    def records(self) -> dict[str, Any]:
        """The recorder's account (records.json); {} if it wrote none."""
        return read_json(self.records_file)

    def start(self, config: Config) -> None:
        """Begin a run here: make the directory, forget the outcome of an earlier run in it
        (reused with --force, so it does not look finished while this one runs) and write the
        resolved config.toml."""
        self.path.mkdir(parents=True, exist_ok=True)
        for path in (self.summary_file, self.failure_file, self.records_file):
            path.unlink(missing_ok=True)
        write_text_atomic(self.config_file, config.to_toml())

    def write_records(self, account: dict[str, Any]) -> None:
        """The recorder's account of a distributed run, for the launcher to finish."""
        write_json_atomic(self.records_file, account)

    def finish(self, run: RunConfig, summary: dict[str, Any],
               failure: str | None = None) -> dict[str, Any]:
        """The last write of a run, in both modes: summary.json, or failure.json naming
        `failure`, atomically, in the one schema (COMMON_KEYS first, null where a failed run has
        no value; the run's task, selection, robots and seed from `run`; `ok`); records.json,
        folded into it, goes. Returns what was written."""
        data: dict[str, Any] = dict.fromkeys(COMMON_KEYS)
        data.update(task=run.task, selection=run.selection, robots=run.robots, seed=run.seed)
        data.update(summary)
        data["ok"] = failure is None
        if failure:
            data["failure"] = failure
        write_json_atomic(self.failure_file if failure else self.summary_file, data)
        self.records_file.unlink(missing_ok=True)
        return data

    @staticmethod
    def find(root: str | os.PathLike) -> "list[RunDirectory]":
        """Every finished run directory under `root` (any depth), in path order."""
        return [RunDirectory(p) for p in sorted(p.parent for p in Path(root).rglob(SUMMARY))]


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
        run_dir = RunDirectory(out)
        self.lives = lives
        self.columns = GENERATION_COLUMNS + (("incarnation",) if lives else ())
        self._file = open(run_dir.generations_file, "w", encoding="ascii", newline="")
        self._pools = open(run_dir.pools_file, "w", encoding="ascii", newline="")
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
    """Write text through a temporary file and rename, as write_json_atomic does."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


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
