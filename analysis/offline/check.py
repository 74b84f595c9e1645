"""Is a run directory complete and intact? Findings about its records and its recording, no printing.

``swarmevo check RUN_DIR`` prints them; ``swarmevo view`` refuses a recording that ``recording_state``
finds unreadable and warns about a damaged one. A recording is read with rerun's own reader
(``rerun.chunk.RrdReader``, which also notes a missing footer). One it cannot read whole (truncated:
a killed writer, a copy cut short) is passed through ``rerun rrd filter``, rerun's streaming decoder
(the one its viewer uses), which keeps every intact message: what that keeps says how far it goes.
"""

from __future__ import annotations

import json
import subprocess
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from rerun.chunk import RrdReader
from swarmevo.analysis import rundir
from swarmevo.analysis.live.rrd_writer import TICK
from swarmevo.shared import generation
from swarmevo.shared.runconfig import ConfigError, RunConfig

LIVES = "incarnation"
"""The last column of generations.csv in a run that restarts robots (rundir.GenerationsWriter)."""


@dataclass(frozen=True)
class Finding:
    """One item of a run directory (a file name): what is wrong with it (None: nothing), and ``note``,
    what was found."""

    item: str
    problem: str | None = None
    note: str = ""

    def line(self) -> str:
        if self.problem:
            return f"{self.item}: {self.problem}"
        return f"{self.item}: OK" + (f" ({self.note})" if self.note else "")


@dataclass(frozen=True)
class RecordingState:
    """What rerun's reader makes of an .rrd: its damage (None if intact), whether any of it can be shown,
    the last tick its intact part holds, and its recording's ids (to add a notice to that recording)."""

    damage: str | None
    readable: bool
    last_tick: int | None = None
    application_id: str = ""
    recording_id: str = ""


def complete(findings: Sequence[Finding]) -> bool:
    return all(f.problem is None for f in findings)


def check_run(run_dir: Path, rerun: Path | None) -> list[Finding]:
    """Findings on generations.csv, pools.csv, summary.json and recording.rrd, in that order. ``rerun``:
    the rerun executable (``swarmevo.view.find_rerun``), to tell how much of a truncated recording is
    intact."""
    directory = rundir.RunDirectory(run_dir)
    run = _run_config(directory)
    gens, pairs = generations_finding(directory.generations_file, None if run is None else run.robots)
    return [gens, pools_finding(directory.pools_file, pairs),
            summary_finding(directory.path, None if pairs is None else len(pairs)),
            recording_finding(directory.recording_file, rerun, (run or RunConfig()).record)]


def generations_finding(path: Path, robots: int | None) -> tuple[Finding, list[tuple[int, int]] | None]:
    """generations.csv: it parses, has the columns of shared/generation.py (+ incarnation), and each
    robot's generations are consecutive (rundir.SwarmFitness's rule); with the (robot, generation) of its
    rows, None if it is damaged. ``robots``: the run's number of robots, if known."""
    columns = generation.COLUMNS
    header, rows, problem = _csv(path, (columns, columns + (LIVES,)),
                                 f"shared/generation.py's COLUMNS (+ {LIVES})")
    if problem is None:
        problem = _series_problem(header, rows, robots)
    if problem is not None:
        return Finding(path.name, problem), None
    robot, gen = header.index("robot"), header.index("generation")
    pairs = [(row[robot], row[gen]) for row in rows]
    note = f"{len(rows)} rows, {len({p[0] for p in pairs})} robots"
    return Finding(path.name, note=note + (", with incarnations" if LIVES in header else "")), pairs


def pools_finding(path: Path, pairs: list[tuple[int, int]] | None) -> Finding:
    """pools.csv: it parses, and its (robot, generation) pairs are those of generations.csv's rows
    (``pairs``; None: not compared, generations.csv is damaged)."""
    header, rows, problem = _csv(path, (generation.POOL_COLUMNS,), "shared/generation.py's POOL_COLUMNS")
    if problem is not None:
        return Finding(path.name, problem)
    if pairs is None:
        return Finding(path.name, note=f"{len(rows)} rows; not compared with {rundir.GENERATIONS}, "
                                       "which is damaged")
    robot, gen = header.index("robot"), header.index("generation")
    theirs, ours = {(row[robot], row[gen]) for row in rows}, set(pairs)
    extra, missing = sorted(theirs - ours), sorted(ours - theirs)
    if extra:
        return Finding(path.name, f"{len(extra)} (robot, generation) pairs match no row of "
                                  f"{rundir.GENERATIONS}, the first {extra[0]}")
    if missing:
        return Finding(path.name, f"no pool for {len(missing)} rows of {rundir.GENERATIONS}, the first "
                                  f"(robot, generation) {missing[0]}")
    return Finding(path.name, note=f"{len(rows)} rows, the pairs of {rundir.GENERATIONS}")


def summary_finding(run_dir: Path, rows: int | None) -> Finding:
    """summary.json: present (failure.json instead means the run failed), ``ok`` (an inline run of an
    older version has none: ok), and its generation_rows equal to ``rows``, generations.csv's (None: not
    compared)."""
    directory = rundir.RunDirectory(run_dir)
    path, failure = directory.summary_file, directory.failure_file
    if not path.is_file():
        if failure.is_file():
            why = directory.failure().get("failure", "no reason given")
            return Finding(path.name, f"missing: the run failed ({failure.name}: {why})")
        return Finding(path.name, "missing: the run did not finish (or is still running)")
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        return Finding(path.name, f"is not JSON ({e})")
    if not isinstance(summary, dict):
        return Finding(path.name, "is not a JSON object")
    if summary.get("ok", True) is not True:
        return Finding(path.name, f"says the run failed: {summary.get('failure', 'ok is not true')}")
    expected = summary.get("generation_rows")
    if not isinstance(expected, int):
        return Finding(path.name, "has no generation_rows")
    if rows is None:
        return Finding(path.name, note=f"generation_rows {expected}, not compared with "
                                       f"{rundir.GENERATIONS}, which is damaged")
    if expected != rows:
        return Finding(path.name, f"generation_rows is {expected}, but {rundir.GENERATIONS} has {rows} rows")
    return Finding(path.name, note=f"generation_rows {expected}, as in {rundir.GENERATIONS}")


def recording_finding(path: Path, rerun: Path | None, record: bool) -> Finding:
    """recording.rrd, read by rerun: absent is fine only if the run was made without (``record`` off)."""
    if not path.is_file():
        return Finding(path.name, "missing (run.record is on)") if record else \
            Finding(path.name, note="none: run.record is off")
    state = recording_state(path, rerun)
    if state.damage:
        return Finding(path.name, state.damage)
    return Finding(path.name, note=f"last tick {state.last_tick}")


def recording_state(path: Path, rerun: Path | None) -> RecordingState:
    """Read the whole recording at ``path`` (a file) with rerun's reader; if that fails, salvage its intact
    messages with ``rerun``'s ``rrd filter`` to tell whether any of it can be shown, and up to which tick."""
    path = Path(path)
    if path.stat().st_size == 0:
        return RecordingState("is empty (0 bytes)", readable=False)
    try:
        scan = _scan(path)
    except _READ_ERRORS as e:
        reason = _reason(e, path)
    else:
        damage = None if scan.footer else f"has no footer: its writer did not finish{_ends(scan.last_tick)}"
        return RecordingState(damage, True, scan.last_tick, scan.application_id, scan.recording_id)
    if rerun is None:
        return RecordingState(f"cannot be read whole (rerun: {reason}); how much of it is intact is unknown "
                              "(no rerun executable)", readable=False)
    salvaged = _salvage(path, rerun)
    if salvaged is None:
        return RecordingState(f"is not a readable RRD file (rerun: {reason})", readable=False)
    return RecordingState(f"is truncated or damaged (rerun: {reason}){_ends(salvaged.last_tick)}", True,
                          salvaged.last_tick, salvaged.application_id, salvaged.recording_id)


class _Scan(NamedTuple):
    application_id: str
    recording_id: str
    last_tick: int | None
    footer: bool


_READ_ERRORS = (RuntimeError, ValueError, OSError)


def _scan(path: Path) -> _Scan:
    """Every chunk of the first recording store; one of _READ_ERRORS if rerun cannot read them all."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reader = RrdReader(path)
        stores = reader.recordings()
        if not stores:
            raise ValueError("no recording in it")
        ticks = [int(c.to_record_batch().column(TICK).to_numpy().max()) for c in reader.stream()
                 if TICK in c.timeline_names and c.num_rows]
    footer = not any("no footer" in str(w.message) for w in caught)
    return _Scan(stores[0].application_id, stores[0].recording_id, max(ticks, default=None), footer)


def _salvage(path: Path, rerun: Path) -> _Scan | None:
    """The intact part of ``path`` as rerun's streaming decoder keeps it; None if that holds no recording."""
    with tempfile.TemporaryDirectory() as tmp:
        intact = Path(tmp) / "intact.rrd"
        subprocess.run([str(rerun), "rrd", "filter", str(path), "-o", str(intact)], capture_output=True)
        try:
            return _scan(intact) if intact.is_file() else None
        except _READ_ERRORS:
            return None


def _reason(error: Exception, path: Path) -> str:
    """rerun's message, without its own naming of the file."""
    return str(error).strip().removeprefix(f"Failed to read RRD file at {path}: ")


def _ends(last_tick: int | None) -> str:
    return "; its intact part holds no tick" if last_tick is None else \
        f"; its intact part ends at tick {last_tick}"


def _run_config(run_dir: rundir.RunDirectory) -> RunConfig | None:
    """The run's [run] section, read through the validator; None if it has no config.toml or that does
    not pass (the records are then checked without it)."""
    try:
        return run_dir.config().run
    except (OSError, UnicodeDecodeError, ConfigError):
        return None


def _csv(path: Path, headers: Sequence[tuple[str, ...]],
         columns: str) -> tuple[tuple[str, ...], list[tuple], str | None]:
    """A CSV file as rundir.format_row writes it, with one of ``headers`` (named ``columns``): its header,
    its rows (numbers) up to the first problem, and that problem (None if none)."""
    if not path.is_file():
        return (), [], "missing"
    text = path.read_text(encoding="ascii", errors="replace")
    if not text:
        return (), [], "is empty (no header)"
    lines = text.split("\n")
    header = tuple(lines[0].split(","))
    if header not in headers:
        return header, [], f"its header is not {columns}"
    rows: list[tuple] = []
    for number, line in enumerate(lines[1:-1], start=2):
        fields = line.split(",")
        if len(fields) != len(header):
            return header, rows, f"line {number} has {len(fields)} fields, not {len(header)}"
        try:
            rows.append(tuple(_number(f) for f in fields))
        except ValueError:
            return header, rows, f"line {number} holds something that is not a number: {line[:60]!r}"
    if lines[-1]:
        return header, rows, f"its last line (line {len(lines)}) is cut short (no line end): " \
                             f"{lines[-1][:60]!r}"
    return header, rows, None


def _number(text: str) -> int | float:
    try:
        return int(text)
    except ValueError:
        return float(text)


def _series_problem(header: tuple[str, ...], rows: list[tuple], robots: int | None) -> str | None:
    """Where the rows stop continuing each robot's series of generations (with incarnations: of lives)."""
    robot_at, gen_at, fitness_at = header.index("robot"), header.index("generation"), header.index("fitness")
    lives = LIVES in header
    n = robots if robots is not None else 1 + max((r[robot_at] for r in rows), default=-1)
    if not isinstance(n, int):
        return "robot ids are not integers"
    series = rundir.SwarmFitness(n)
    for number, row in enumerate(rows, start=2):
        robot, gen = row[robot_at], row[gen_at]
        if not (isinstance(robot, int) and 0 <= robot < n):
            return f"line {number}: robot {robot} is not one of the run's {n} robots"
        if not isinstance(gen, int):
            return f"line {number}: generation {gen} is not an integer"
        try:
            life = series.add(robot, gen, float(row[fitness_at]), lives=lives)
        except ValueError as e:
            return f"line {number}: {e} (a robot's generations must be consecutive)"
        if lives and row[-1] != life:
            return f"line {number}: robot {robot} is in life {life}, but its {LIVES} is {row[-1]}"
    return None
