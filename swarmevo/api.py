"""The Python API, for notebooks and scripts (docs/api.md has an example of each):

- run(config, out, mode="inline", overrides={...}) -> RunResult: one run, as `swarmevo run`;
- Simulation(config) (swarmevo/simulation.py): step a simulation by hand and read its state;
- load_run(directory) -> RunData: a run directory's config, summary and records;
- load_sweep(directory) -> SweepData: every run of a sweep, with its condition, and the report.

Records come back as a Table: a dict of column name -> 1-D numpy array, every column of one
length, that pandas.DataFrame takes as it is (pandas is not a dependency). Only what a function
needs is imported when it is called: `import swarmevo` loads none of numba, pymunk, zenoh, rerun
or matplotlib.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from swarmevo.analysis.rundir import RunDirectory
from swarmevo.config import Config, ConfigError, config_from_dict, load_toml
from swarmevo.shared import generation as records

__all__ = ["RunData", "RunResult", "SweepData", "Table", "load_run", "load_sweep", "make_config",
           "run"]

ConfigLike = Config | Mapping[str, Any] | str | os.PathLike | None


# --- tables -----------------------------------------------------------------------------

class Table(dict):
    """Columns by name: a dict of column name -> 1-D numpy array, every column of one length.

    As for a pandas DataFrame, len(table) is the number of rows and iterating gives the column
    names. table["fitness"] is a column, table[["robot", "fitness"]] those columns; table[mask]
    (a boolean array, or integer indices) and table.where(selection="best") are the rows
    selected, as a new Table. pandas.DataFrame(table)
    and table.to_pandas() make a DataFrame where pandas is installed.
    """

    def __init__(self, columns: Mapping[str, Any] | None = None, /, **named: Any) -> None:
        super().__init__()
        for name, values in {**(columns if columns is not None else {}), **named}.items():
            self[name] = values

    def __setitem__(self, name: str, values: Any) -> None:
        if not isinstance(name, str):
            raise TypeError(f"a column name is a string, got {name!r}")
        array = np.asarray(values)
        if array.ndim != 1:
            raise ValueError(f"column {name!r}: expected a 1-D array, got shape {array.shape}")
        other = next((k for k in self.keys() if k != name), None)
        if other is not None and dict.__getitem__(self, other).shape[0] != array.shape[0]:
            raise ValueError(f"column {name!r}: {array.shape[0]} rows, the table has {len(self)}")
        super().__setitem__(name, array)

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, str):
            try:
                return dict.__getitem__(self, key)
            except KeyError:
                raise KeyError(f"no column {key!r}; the columns are: {', '.join(self)}") from None
        if isinstance(key, list) and key and all(isinstance(k, str) for k in key):
            return Table({name: self[name] for name in key})
        index = np.asarray(key)
        if index.dtype == bool and index.shape != (len(self),):
            raise IndexError(f"a row mask of shape {index.shape} for a table of {len(self)} rows")
        return Table({name: values[index] for name, values in self.items()})

    def __len__(self) -> int:
        """The number of rows."""
        first = next(iter(self.values()), None)
        return 0 if first is None else int(first.shape[0])

    def __repr__(self) -> str:
        return f"Table({len(self)} rows; columns: {', '.join(self)})"

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(self.keys())

    def where(self, mask: Any = None, /, **equals: Any) -> Table:
        """The rows where every condition holds: `mask` (a boolean array, or a dict of
        conditions, for column names that are not Python names such as "comms.range"), and
        column=value (equal to value; a list, tuple or set of values: equal to one of them)."""
        keep = np.ones(len(self), dtype=bool)
        conditions = dict(equals)
        if isinstance(mask, Mapping):
            conditions = {**mask, **equals}
        elif mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != keep.shape:
                raise IndexError(f"a row mask of shape {mask.shape} for a table of {len(self)} rows")
            keep &= mask
        for name, wanted in conditions.items():
            column = self[name]
            if isinstance(wanted, list | tuple | set | frozenset | np.ndarray):
                if column.dtype.kind in "biuf":
                    keep &= np.isin(column, np.asarray(list(wanted)))
                else:
                    allowed = set(wanted)
                    keep &= np.fromiter((v in allowed for v in column.tolist()), bool, len(column))
            else:
                keep &= np.broadcast_to(np.asarray(column == wanted, dtype=bool), keep.shape)
        return self[keep]

    def rows(self) -> Iterator[dict[str, Any]]:
        """Each row as a dict of Python values."""
        lists = {name: values.tolist() for name, values in self.items()}
        for i in range(len(self)):
            yield {name: values[i] for name, values in lists.items()}

    def copy(self) -> Table:
        return Table({name: values.copy() for name, values in self.items()})

    def to_pandas(self):
        """A pandas.DataFrame of the columns; ImportError if pandas is not installed."""
        try:
            import pandas
        except ImportError as error:
            raise ImportError("Table.to_pandas() needs pandas, which swarmevo does not install: "
                              "`pip install pandas` (or use the Table, a dict of numpy columns, "
                              "as it is)") from error
        return pandas.DataFrame(dict(self.items()))

    @classmethod
    def from_records(cls, generations: Iterable[records.GenerationRecord]) -> Table:
        """Generation records (what Simulation.step returns) as generations.csv's columns."""
        rows = list(generations)
        return cls({name: np.array([getattr(r, name) for r in rows],
                                   dtype=np.int64 if records.TYPES[name] is int else np.float64)
                    for name in records.COLUMNS})


def _values(values: Sequence[Any]) -> np.ndarray:
    """One column from Python values: bool, int64 or float64 (None as NaN) where they all are
    of that kind, else an object array."""
    present = [v for v in values if v is not None]
    if present and len(present) == len(values) and all(isinstance(v, bool) for v in present):
        return np.array(values, dtype=bool)
    if not any(isinstance(v, bool) for v in present):
        if len(present) == len(values) and all(isinstance(v, int) for v in present):
            return np.array(values, dtype=np.int64)
        if all(isinstance(v, int | float) for v in present):
            return np.array([np.nan if v is None else v for v in values], dtype=np.float64)
    column = np.empty(len(values), dtype=object)
    column[:] = list(values)
    return column


def _parse(text: list[str]) -> np.ndarray:
    """A CSV column: int64, float64 ("" as NaN), bool (True/False) or str (object)."""
    try:
        return np.array([int(v) for v in text], dtype=np.int64)
    except ValueError:
        pass
    try:
        return np.array([float(v) if v else np.nan for v in text], dtype=np.float64)
    except ValueError:
        pass
    if text and set(text) <= {"True", "False"}:
        return np.array([v == "True" for v in text], dtype=bool)
    return _values(text)


def read_csv(path: str | os.PathLike) -> Table:
    """Any CSV file with a header line as a Table, each column typed by its values (_parse)."""
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, [])
        body = list(reader)
    return Table({name: _parse([row[j] if j < len(row) else "" for row in body])
                  for j, name in enumerate(header)})


def _read_records(path: Path, types: Mapping[str, type]) -> Table:
    """A numeric record file (generations.csv, pools.csv): ints as int64 (columns `types` says
    are int), everything else float64. A line still being written (no newline yet) is left out."""
    text = path.read_text(encoding="ascii")
    header, _, body = text.partition("\n")
    names = header.strip().split(",") if header.strip() else []
    body = body[:body.rfind("\n") + 1]
    data = (np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2, dtype=np.float64) if body.strip()
            else np.zeros((0, len(names))))
    return Table({name: data[:, j].astype(np.int64) if types.get(name) is int else data[:, j]
                  for j, name in enumerate(names)})


GENERATION_TYPES = {**records.TYPES, "incarnation": int}
POOL_TYPES = records.POOL_TYPES


def _stack(parts: Sequence[tuple[Mapping[str, Any], Table]]) -> Table:
    """Tables one under another, each with its labels as constant columns in front; a column
    missing from a part is NaN there (0 for `incarnation`: a run without restarts)."""
    counts = [len(t) for _, t in parts]
    columns: dict[str, np.ndarray] = {}
    for name in (parts[0][0] if parts else {}):
        columns[name] = np.repeat(_values([labels[name] for labels, _ in parts]), counts)
    names = list(dict.fromkeys(name for _, t in parts for name in t))
    for name in names:
        fill = 0 if name == "incarnation" else np.nan
        columns[name] = np.concatenate([t[name] if name in t else np.full(len(t), fill)
                                        for _, t in parts])
    return Table(columns)


# --- configs and runs -------------------------------------------------------------------

def _plain(value: Any) -> Any:
    """A numpy scalar as the Python value it holds (a notebook's loop variable, say)."""
    return value.item() if isinstance(value, np.generic) else value


def make_config(config: ConfigLike = None, overrides: Mapping[str, Any] | None = None) -> Config:
    """A validated Config from `config`, then `overrides`.

    `config`: a Config; a dict shaped like the TOML file ({"run": {"robots": 10}}); the path
    of a TOML file; or None for the defaults. `overrides`: dotted keys and Python values
    ({"run.robots": 10, "comms.loss": 0.25}), applied after `config` as `--set` is. Every value
    is checked as the CLI checks it: a bad one raises ConfigError naming the key.
    """
    if isinstance(config, Config):
        nested: dict[str, Any] = config.to_dict()
    elif config is None:
        nested = {}
    elif isinstance(config, str | os.PathLike):
        nested = load_toml(Path(config))
    elif isinstance(config, Mapping):
        nested = {section: ({k: _plain(v) for k, v in table.items()}
                            if isinstance(table, Mapping) else table)
                  for section, table in config.items()}
    else:
        raise TypeError(f"config: expected a Config, a dict, a TOML file's path or None, "
                        f"got {type(config).__name__}")
    for name, value in (overrides or {}).items():
        section, dot, key = str(name).partition(".")
        if not (section and dot and key):
            raise ConfigError(f"{name!r}: expected section.key, e.g. run.robots")
        table = nested.setdefault(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"[{section}]: expected a table of keys")
        table[key] = _plain(value)
    return config_from_dict(nested)


@dataclass(frozen=True)
class RunResult:
    """What run() did: the run directory, its config, summary.json as a dict, and its files
    (recording_file is None when the run did not record)."""

    directory: Path
    config: Config = field(repr=False)
    summary: dict[str, Any] = field(repr=False)
    config_file: Path = field(repr=False)
    generations_file: Path = field(repr=False)
    pools_file: Path = field(repr=False)
    summary_file: Path = field(repr=False)
    recording_file: Path | None = field(repr=False)

    @property
    def swarm_fitness(self) -> np.ndarray:
        """F_s per generation completed by every robot."""
        return np.asarray(self.summary.get("swarm_fitness", []), dtype=np.float64)

    def load(self) -> RunData:
        """The run's records (load_run)."""
        return load_run(self.directory)


def _fresh(path: Path) -> Path:
    """`path`, or path-2, path-3, ... : the first that does not exist yet."""
    candidate, k = path, 1
    while candidate.exists():
        k += 1
        candidate = path.with_name(f"{path.name}-{k}")
    return candidate


def run(config: ConfigLike = None, out: str | os.PathLike | None = None, *,
        mode: str | None = "inline", overrides: Mapping[str, Any] | None = None,
        force: bool = False, progress: bool = False, zenoh_config: str | os.PathLike | None = None,
        listen: str | None = None) -> RunResult:
    """One run, as `swarmevo run` does it, into the run directory `out`.

    `config` and `overrides`: as make_config takes them. `mode`: "inline" (default: this
    process) or "distributed" (a process per robot, through the CLI's launcher), applied last as
    `--mode` is; None keeps the config's run.mode. `out`: default runs/<time>-<task>-<selection>
    -seed<seed> under the working directory, as the CLI names it (with -2, -3, ... if that is
    taken); an existing non-empty directory only with force=True. `progress`: show the progress
    bar on stderr. Distributed mode only: `zenoh_config` (a zenoh JSON5 file every session starts
    from) and `listen` (the router's endpoint), as the CLI's --zenoh-config and --listen.

    Raises ConfigError (naming the key) for a bad value and FileExistsError for a used `out`,
    both before anything is written; swarmevo.runner.RunFailed if a distributed run fails.
    """
    from swarmevo.cli import _endpoint, default_out

    values = dict(overrides or {})
    if mode is not None:
        if "run.mode" in values:
            raise ConfigError("run.mode: given both as mode= and in overrides; pass mode=None to "
                              "use the one in overrides")
        values["run.mode"] = mode
    resolved = make_config(config, values)
    directory = Path(out) if out is not None else _fresh(default_out(resolved))
    if directory.exists() and (not directory.is_dir() or (any(directory.iterdir()) and not force)):
        raise FileExistsError(f"out: {directory} exists and is not empty; allowed: a new or empty "
                              "directory (or force=True)")
    if zenoh_config is not None and not Path(zenoh_config).is_file():
        raise FileNotFoundError(f"zenoh_config: no such file {zenoh_config}; allowed: a zenoh "
                                "JSON5 config file")
    if listen is not None and not _endpoint(listen):
        raise ValueError(f"listen {listen!r}: allowed: a zenoh endpoint PROTOCOL/HOST:PORT, e.g. "
                         "tcp/127.0.0.1:7447")
    from swarmevo.runner import run as run_config

    summary = run_config(resolved, directory, progress=progress,
                         zenoh_config=None if zenoh_config is None else Path(zenoh_config),
                         listen=listen)
    run_dir = RunDirectory(directory)
    recording = run_dir.recording_file
    return RunResult(directory, resolved, summary, run_dir.config_file, run_dir.generations_file,
                     run_dir.pools_file, run_dir.summary_file,
                     recording if recording.is_file() else None)


@dataclass(frozen=True, eq=False)
class RunData:
    """One run directory read back: its Config (read through the validator), summary.json
    (empty while the run is unfinished: finished is False; failure holds failure.json, if the
    run failed), and, read when first used, its generations and pools as Tables."""

    directory: Path
    config: Config = field(repr=False)
    summary: dict[str, Any] = field(repr=False)
    finished: bool
    failure: dict[str, Any] | None = field(default=None, repr=False)

    @cached_property
    def generations(self) -> Table:
        """generations.csv: one row per finished generation per robot (shared/generation.py)."""
        return _read_records(RunDirectory(self.directory).generations_file, GENERATION_TYPES)

    @cached_property
    def pools(self) -> Table:
        """pools.csv: one row per entry of every local population at selection."""
        return _read_records(RunDirectory(self.directory).pools_file, POOL_TYPES)

    @cached_property
    def swarm_fitness(self) -> np.ndarray:
        """F_s per generation completed by every robot: summary.json's, or for an unfinished
        run, summed from generations.csv as the runners sum it."""
        if self.finished:
            return np.asarray(self.summary.get("swarm_fitness", []), dtype=np.float64)
        return swarm_fitness_of(self.generations, self.config.run.robots)


def swarm_fitness_of(generations: Table, robots: int) -> np.ndarray:
    """F_s per generation completed by every robot, from generations.csv's rows in file order
    (analysis.rundir.SwarmFitness; a run that restarts robots continues a robot's series)."""
    from swarmevo.analysis.rundir import SwarmFitness

    fs = SwarmFitness(robots)
    lives = "incarnation" in generations
    for robot, gen, fit in zip(generations["robot"].tolist(), generations["generation"].tolist(),
                               generations["fitness"].tolist(), strict=True):
        fs.add(robot, gen, fit, lives)
    return np.asarray(fs.values(), dtype=np.float64)


def load_run(directory: str | os.PathLike) -> RunData:
    """A run directory (finished, failed or still running) read back. FileNotFoundError if it
    has no config.toml; ConfigError if that file does not pass the validator."""
    run_dir = RunDirectory(directory)
    config = run_dir.config()
    return RunData(run_dir.path, config, run_dir.summary(), run_dir.finished,
                   run_dir.failure() or None)


# --- sweeps -----------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class SweepData:
    """Every finished run under a directory, as `swarmevo analyze` finds and groups them.

    `keys`: the condition columns (task, robots, steps, loss, then every other config key whose
    value varies among the runs, e.g. "comms.range"); every table below starts with them, then
    selection, seed and run (the run's path under `directory`), as the report's measures.csv
    does. `runs`: those paths; `skipped`: runs left out, and why (no complete generation, or
    unreadable). `summary`: one row per run (summary.json's numbers and names);
    `swarm_fitness`: one row per run and generation completed by every robot; `generations`
    (read when first used): every run's generations.csv. `report`: every CSV of the report
    directory by name (measures, tests, pressure, selection, ...), empty if it has none.
    """

    directory: Path
    keys: tuple[str, ...]
    runs: tuple[str, ...]
    skipped: tuple[str, ...] = field(repr=False)
    summary: Table = field(repr=False)
    swarm_fitness: Table = field(repr=False)
    report: dict[str, Table] = field(repr=False)
    report_dir: Path = field(repr=False)
    _labels: tuple[dict[str, Any], ...] = field(repr=False)

    @property
    def measures(self) -> Table | None:
        """measures.csv of the report: one row per run, its condition's horizon and f_t."""
        return self.report.get("measures")

    @property
    def tests(self) -> Table | None:
        return self.report.get("tests")

    @property
    def pressure(self) -> Table | None:
        """pressure.csv: selection pressure promised and realised, per condition and method."""
        return self.report.get("pressure")

    @property
    def selection(self) -> Table | None:
        """selection.csv: the Price decomposition per condition, method, generation and z."""
        return self.report.get("selection")

    @cached_property
    def generations(self) -> Table:
        return _stack([(labels, _read_records(RunDirectory(self.directory / labels["run"])
                                              .generations_file, GENERATION_TYPES))
                       for labels in self._labels])

    def run(self, path: str) -> RunData:
        """One of the runs (a path of `runs`), read back with load_run."""
        return load_run(self.directory / path)


def load_sweep(directory: str | os.PathLike, *, analyze: bool = False,
               report_dir: str | os.PathLike | None = None, horizon: int | None = None
               ) -> SweepData:
    """Every finished run under `directory` (any depth: a sweep of `swarmevo experiment`, or
    run directories of your own), with its condition, and the report's tables.

    The report is read from `report_dir` (default directory/report, where `swarmevo
    experiment` and `swarmevo analyze` write it). With analyze=True it is written there first,
    as `swarmevo analyze directory --out report_dir [--horizon horizon]` does. Raises
    FileNotFoundError when `directory` holds no usable run.
    """
    from swarmevo.analysis.offline.report import condition_keys, load_runs

    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"{directory} is not a directory")
    found, skipped = load_runs(directory)
    if not found:
        why = f"; skipped: {skipped[0]}" if skipped else ""
        raise FileNotFoundError(f"no finished run with a complete generation under {directory}{why}")
    report_dir = Path(report_dir) if report_dir is not None else directory / "report"
    if analyze:
        from swarmevo.analysis.offline.report import analyze as write_report

        write_report(directory, report_dir, horizon)
    keys = condition_keys(found)
    labels = tuple({**{k: r.value(k) for k in keys}, "selection": r.selection, "seed": r.seed,
                    "run": r.path} for r in found)
    summaries = [RunDirectory(r.directory).summary() for r in found]
    scalar = list(dict.fromkeys(k for s in summaries for k, v in s.items()
                                if isinstance(v, bool | int | float | str) and k not in labels[0]))
    summary = Table({name: _values([lab[name] for lab in labels]) for name in labels[0]}
                    | {k: _values([s.get(k) for s in summaries]) for k in scalar})
    swarm_fitness = _stack([(lab, Table(generation=np.arange(r.swarm_fitness.size),
                                        swarm_fitness=r.swarm_fitness))
                            for lab, r in zip(labels, found, strict=True)])
    report = ({p.stem: read_csv(p) for p in sorted(report_dir.glob("*.csv"))}
              if report_dir.is_dir() else {})
    return SweepData(directory, tuple(keys), tuple(r.path for r in found), tuple(skipped), summary,
                     swarm_fitness, report, report_dir, labels)
