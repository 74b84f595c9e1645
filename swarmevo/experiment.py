"""`swarmevo experiment --out DIR`: a sweep of independent runs over a grid, then its report.

The grid is tasks x selections x axes x runs (in that order). An axis is a config key and its
levels: `--robots` is the axis run.robots, `--loss` is comms.loss, and `--vary KEY=V1,V2,...`
(repeatable) adds any other key, each value validated exactly as `--set` would. Each grid cell is
one run in its own directory, named after its axes:

    DIR/<task>/<selection>/<key>=<value>/.../run-<k>/      (k = 000, 001, ...)

Seeds: a cell is named by its task, its selection method, every axis value that differs from
that key's default, and its run index k. Its seed is

    numpy.random.SeedSequence(base_seed, spawn_key=<the first 16 bytes of
        BLAKE2b("run.selection=<s>;run.task=<t>;<key>=<value>;...;run=<k>") as 4 u32, little-endian>
    ).generate_state(1)[0]                                   (a 32-bit unsigned integer)

with the keys in sorted order and the values as TOML literals (floats in repr form, e.g.
`comms.range=40.0`). So a seed depends on names and values only, never on positions in the grid:
adding a level, a method or an axis never reseeds a run already made, and a cell at the default
of every axis is the study's own run (same seed, same records) whichever sweep it belongs to.
`--reuse OTHER_DIR` copies such runs in from another sweep instead of running them again.

Resuming: a run directory holding summary.json (the runner writes it last,
atomically) is finished and skipped; one without is deleted and redone. A
finished run made with other settings stops the sweep before it starts.
Ctrl-C (or SIGTERM) stops the sweep; finished runs stay intact, the command resumes it.

Sharding: `--shard i/n` (1-based, 1 <= i <= n) runs the grid cells whose
0-based grid index is congruent to i-1 modulo n; the n shards of one grid
(same axes in every job) are disjoint and together cover it. `swarmevo analyze
DIR` merges the shards' runs.

Without --shard, the sweep ends with `swarmevo analyze DIR` into DIR/report.
Exit status: 0 done, 1 some runs failed (or none is usable for the report), 2 bad arguments,
130 interrupted.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

from swarmevo.analysis.rundir import RunDirectory
from swarmevo.config import MODES, Config, ConfigError, config_from_dict, resolve, toml_value
from swarmevo.progress import Progress
from swarmevo.shared import selection, tasks
from swarmevo.shared.runconfig import NEUTRAL_KEYS, import_plugins

STUDY_TASKS = (tasks.NAVIGATION.name, tasks.FORAGING.name)
PRESETS: dict[str, dict[str, object]] = {
    "paper": {"tasks": STUDY_TASKS, "selections": selection.STUDY, "runs": 30, "steps": 500_000,
              "axes": {}},
    # quick: 40 runs of ~25 generations, measured 30 s on 2 cores (5 runs: p can reach < 0.01)
    "quick": {"tasks": STUDY_TASKS, "selections": selection.STUDY, "runs": 5, "steps": 50_000,
              "axes": {"run.robots": (20,)}},
}
SHORT_AXES = {"robots": "run.robots", "loss": "comms.loss"}
"""Flags that are axes under another name."""
FIXED_KEYS = {"run.task": "--tasks", "run.selection": "--selections", "run.steps": "--steps",
              "run.seed": "--seed (the base seed)", "run.mode": "--mode"}
"""Keys a sweep sets itself: --vary refuses them, naming the flag to use."""
STOP_GRACE_S = 5.0  # after Ctrl-C: time for runs to stop on their own before being signalled
STOP_TIMEOUT_S = 30.0  # then time to stop on SIGTERM before being killed


@dataclass(frozen=True)
class Cell:
    """One run of the grid: its task, method, the value of each axis (key, value) and run index."""

    task: str
    selection: str
    axes: tuple[tuple[str, Any], ...]
    run: int


def grid(tasks: Sequence[str], selections: Sequence[str],
         axes: dict[str, Sequence[Any]], runs: int) -> list[Cell]:
    """Every cell, in the documented order (task, selection, each axis in order, run)."""
    keys = list(axes)
    return [Cell(t, s, tuple(zip(keys, values, strict=True)), k)
            for t in tasks for s in selections
            for values in product(*(axes[key] for key in keys)) for k in range(runs)]


def shard(cells: Sequence[Cell], index: int, count: int) -> list[Cell]:
    """The index-th (1-based) of count disjoint parts: every count-th cell from index-1."""
    if not 1 <= index <= count:
        raise ValueError(f"shard {index}/{count}: need 1 <= i <= n")
    return list(cells[index - 1::count])


_DEFAULTS = Config().to_dict()


def default_of(key: str) -> Any:
    """The configuration default of `section.name`."""
    section, _, name = key.partition(".")
    return _DEFAULTS[section][name]


def cell_name(cell: Cell) -> str:
    """What a cell's seed is derived from (module docstring): its task, method, the axis values
    that differ from their defaults, and its run index."""
    named = {"run.task": cell.task, "run.selection": cell.selection}
    named.update((k, v) for k, v in cell.axes if v != default_of(k))
    return ";".join(f"{k}={toml_value(named[k])}" for k in sorted(named)) + f";run={cell.run}"


def cell_seed(base_seed: int, cell: Cell) -> int:
    """The run's seed, derived from the base seed and the cell's name alone (module docstring)."""
    digest = hashlib.blake2b(cell_name(cell).encode(), digest_size=16).digest()
    key = tuple(int(w) for w in np.frombuffer(digest, "<u4"))
    return int(np.random.SeedSequence(base_seed, spawn_key=key).generate_state(1)[0])


def path_value(value: Any) -> str:
    """An axis value as a path component: TOML's spelling, a float without a trailing .0."""
    text = toml_value(value).strip('"')
    return text[:-2] if isinstance(value, float) and text.endswith(".0") else text


def run_dir(root: Path, cell: Cell) -> Path:
    """Where the cell's run lives under the sweep directory."""
    path = root / cell.task / cell.selection
    for key, value in cell.axes:
        path = path / f"{key}={path_value(value)}"
    return path / f"run-{cell.run:03d}"


def run_settings(cell: Cell, steps: int, base_seed: int, mode: str,
                 plugins: str = "") -> dict[str, dict[str, object]]:
    """The run's configuration as a nested dict (swarmevo.config.config_from_dict's input)."""
    settings: dict[str, dict[str, object]] = {
        "run": {"mode": mode, "task": cell.task, "selection": cell.selection, "steps": steps,
                "seed": cell_seed(base_seed, cell), "record": False}}
    if plugins:
        settings["run"]["plugins"] = plugins
    for key, value in cell.axes:
        section, _, name = key.partition(".")
        settings.setdefault(section, {})[name] = value
    return settings


def axis_levels(key: str, raw_values: Sequence[str]) -> tuple[Any, ...]:
    """The validated, typed levels of an axis; ConfigError naming the key (as --set would)."""
    if key in FIXED_KEYS:
        raise ConfigError(f"--vary {key}: set by the sweep itself; use {FIXED_KEYS[key]}")
    section, _, name = key.partition(".")
    levels: list[Any] = []
    for raw in raw_values:
        config = resolve(None, [f"{key}={raw}"])
        value = getattr(getattr(config, section), name)
        if value not in levels:
            levels.append(value)
    return tuple(levels)


def is_finished(path: Path) -> bool:
    """A run is finished when its summary.json exists (written last by the runner)."""
    return RunDirectory(path).finished


def settings_mismatch(path: Path, settings: dict[str, dict[str, object]]) -> str | None:
    """Why a finished run does not belong to this sweep (None if it does); mode is not compared.
    Its config is read through the validator: a key an older version did not write has its
    default."""
    run_dir = RunDirectory(path)
    try:
        config = run_dir.config().to_dict()
    except (OSError, ConfigError) as error:
        return f"{path}: finished, but its {run_dir.config_file.name} cannot be read ({error})"
    for section, values in settings.items():
        for key, wanted in values.items():
            if key in ("mode", "record"):
                continue
            found = config.get(section, {}).get(key)
            if not _same(found, wanted):
                return (f"{path}: finished with {section}.{key} = {found!r}, "
                        f"this sweep needs {wanted!r}")
    return None


def _same(found: object, wanted: object) -> bool:
    """Equal values; numbers compare by value (a TOML 0 equals 0.0)."""
    numbers = (int, float)
    if isinstance(found, numbers) and isinstance(wanted, numbers):
        return not isinstance(found, bool) and float(found) == float(wanted)
    return found == wanted


def pending(jobs: Sequence[tuple[dict, Path]]) -> list[tuple[dict, Path]]:
    """The jobs still to run: those whose run directory is not finished."""
    return [(settings, path) for settings, path in jobs if not is_finished(path)]


def foreign_run(jobs: Sequence[tuple[dict, Path]]) -> str | None:
    """The first finished run made with other settings than its job's, described; else None."""
    for settings, path in jobs:
        problem = is_finished(path) and settings_mismatch(path, settings)
        if problem:
            return problem
    return None


def results_key(config: dict[str, dict[str, object]]) -> str:
    """What makes two runs the same run: their whole resolved configuration, less NEUTRAL_KEYS."""
    resolved = config_from_dict(config).to_dict()
    for key in NEUTRAL_KEYS:
        section, _, name = key.partition(".")
        resolved[section].pop(name, None)
    return json.dumps(resolved, sort_keys=True)


def finished_runs(root: Path) -> dict[str, Path]:
    """The finished runs under root (any depth), by results_key; unreadable ones are left out."""
    found: dict[str, Path] = {}
    for run_dir in RunDirectory.find(root):
        try:
            found.setdefault(results_key(run_dir.config().to_dict()), run_dir.path)
        except (OSError, ConfigError):
            continue
    return found


def reuse(jobs: Sequence[tuple[dict, Path]], source: Path) -> list[tuple[dict, Path]]:
    """Copy in, from the sweep under `source`, each finished run that is the same run as a job's
    (same configuration, seed included: inline runs are bit-for-bit reproducible); returns the
    jobs that still have to run."""
    found = finished_runs(source)
    todo = []
    for settings, path in jobs:
        same = found.get(results_key(settings))
        if same is None or same.resolve() == path.resolve():
            todo.append((settings, path))
            continue
        if path.exists():
            shutil.rmtree(path)
        shutil.copytree(same, path)
    return todo


def execute_run(settings: dict[str, dict[str, object]], out: Path) -> dict:
    """One run through the project's runner (the default work of a sweep's worker)."""
    from swarmevo.runner import run

    return run(config_from_dict(settings), out, progress=False)


# --- worker processes -----------------------------------------------------------------

_busy = False


def _init_worker() -> None:
    """SIGINT/SIGTERM interrupt a run in progress; an idle worker exits quietly."""
    def stop(signum, frame):
        if _busy:
            raise KeyboardInterrupt
        raise SystemExit(0)

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)


def _call(run_one: Callable[[dict, Path], object], settings: dict, out: Path) -> None:
    global _busy
    _busy = True
    try:
        run_one(settings, out)
    finally:
        _busy = False


@dataclass
class Outcome:
    """What a sweep did: finished and failed run directories, and whether it was interrupted."""

    finished: list[Path] = field(default_factory=list)
    failed: list[tuple[Path, str]] = field(default_factory=list)
    interrupted: bool = False


def _collect(future: Future, path: Path, outcome: Outcome) -> None:
    error = future.exception()
    if error is None:
        outcome.finished.append(path)
    elif isinstance(error, KeyboardInterrupt):
        outcome.interrupted = True
    else:
        outcome.failed.append((path, f"{type(error).__name__}: {error}"))


def sweep(jobs: Sequence[tuple[dict, Path]], workers: int,
          run_one: Callable[[dict, Path], object] = execute_run,
          on_update: Callable[[Outcome], None] | None = None) -> Outcome:
    """Run the jobs (settings, run directory) in `workers` spawned processes.

    A job's directory is deleted first if it exists (an unfinished run is
    redone from scratch). `on_update` is called about every second. At most
    `workers` jobs are handed out at a time, so after Ctrl-C no new run
    starts: runs in flight get STOP_GRACE_S to stop on their own, then
    SIGTERM, then SIGKILL after STOP_TIMEOUT_S. SIGTERM to the sweep (a batch
    system's time limit, `kill`) stops it the same way.
    """
    outcome = Outcome()
    queue = list(jobs)
    if not queue:
        return outcome
    with _terminate_as_interrupt():
        return _sweep(queue, workers, run_one, on_update, outcome)


@contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """While the sweep runs, SIGTERM raises KeyboardInterrupt in it, as Ctrl-C does; without
    this the sweep would die at once and leave its workers running with no one to stop them."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _sweep(queue: list[tuple[dict, Path]], workers: int,
           run_one: Callable[[dict, Path], object],
           on_update: Callable[[Outcome], None] | None, outcome: Outcome) -> Outcome:
    running: dict[Future, Path] = {}
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(min(workers, len(queue)), mp_context=context,
                               initializer=_init_worker)
    try:
        while queue or running:
            while queue and len(running) < workers:
                settings, path = queue.pop(0)
                if path.exists():
                    shutil.rmtree(path)
                running[pool.submit(_call, run_one, settings, path)] = path
            done, _ = wait(running, timeout=1.0, return_when=FIRST_COMPLETED)
            for future in done:
                _collect(future, running.pop(future), outcome)
            if on_update:
                on_update(outcome)
            if outcome.interrupted:
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        outcome.interrupted = True
        _stop(running, outcome)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return outcome


def _stop(running: dict[Future, Path], outcome: Outcome) -> None:
    """Stop the runs in flight: wait, then SIGTERM, then SIGKILL; keep those that finished."""
    for timeout, action in ((STOP_GRACE_S, "terminate"), (STOP_TIMEOUT_S, "kill")):
        try:
            done, _ = wait(running, timeout=timeout)
        except KeyboardInterrupt:
            done = {f for f in running if f.done()}
        for future in done:
            _collect(future, running.pop(future), outcome)
        if not running:
            return
        for child in multiprocessing.active_children():
            getattr(child, action)()


# --- command line ---------------------------------------------------------------------

class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message}\n")


def _names(allowed: Sequence[str], what: str) -> Callable[[str], tuple[str, ...]]:
    def parse(text: str) -> tuple[str, ...]:
        names = tuple(dict.fromkeys(x.strip() for x in text.split(",")))
        wrong = [n for n in names if n not in allowed]
        if wrong or not names:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {', '.join(map(repr, wrong)) or repr(text)} "
                f"(allowed: comma list of {', '.join(allowed)})")
        return names
    return parse


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed (a positive integer)")
    return value


def _positives(text: str) -> tuple[int, ...]:
    return tuple(dict.fromkeys(_positive(x.strip()) for x in text.split(",")))


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed (an integer >= 0)")
    return value


def _losses(text: str) -> tuple[float, ...]:
    try:
        values = tuple(dict.fromkeys(float(x) for x in text.split(",")))
    except ValueError:
        values = (-1.0,)
    if not all(0.0 <= v <= 1.0 for v in values):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed (comma list of probabilities in [0, 1])")
    return values


def _vary(text: str) -> tuple[str, tuple[str, ...]]:
    """'section.key=v1,v2' -> (key, raw values); the values are validated in main()."""
    key, sep, values = text.partition("=")
    key = key.strip()
    section, dot, name = key.partition(".")
    raw = tuple(v.strip() for v in values.split(",")) if sep else ()
    if not (section and dot and name) or not raw or "" in raw:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed (section.key=v1,v2,... as for --set, e.g. comms.range=40,80)")
    return key, raw


def _shard(text: str) -> tuple[int, int]:
    try:
        index, count = (int(x) for x in text.split("/"))
    except ValueError:
        index, count = 0, 0
    if not 1 <= index <= count:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed (i/n with 1 <= i <= n, 1-based, e.g. 1/4)")
    return index, count


def parser() -> argparse.ArgumentParser:
    """The `swarmevo experiment` arguments; axes left unset take the preset's values."""
    p = _Parser(prog="swarmevo experiment", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="sweep directory (created; resumable)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="paper",
                   help="paper: the study (2 x 4 x 30 runs x 500000 steps, 50 robots); "
                        "quick: a small grid for trying things (default: paper)")
    p.add_argument("--tasks", type=_names(tuple(tasks.TASKS), "task"), metavar="LIST",
                   help="comma list of " + ", ".join(tasks.TASKS))
    p.add_argument("--selections", type=_names(selection.names(), "selection"), metavar="LIST",
                   help="comma list of " + ", ".join(selection.names()))
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="import MODULE (in every run's process too: run.plugins) before anything "
                        "else, e.g. your own selection method or task (repeatable)")
    p.add_argument("--runs", type=_positive, metavar="N", help="independent runs per grid cell")
    p.add_argument("--steps", type=_positive, metavar="N", help="simulation steps per run")
    p.add_argument("--robots", type=_positives, metavar="LIST",
                   help="swarm size(s), comma list (the axis run.robots)")
    p.add_argument("--loss", type=_losses, metavar="LIST",
                   help="packet loss probabilities, comma list (the axis comms.loss)")
    p.add_argument("--vary", type=_vary, action="append", default=[], metavar="KEY=V1,V2",
                   help="one more axis: a config key and its levels, each checked as --set "
                        "would (repeatable), e.g. --vary comms.range=40,80,160")
    p.add_argument("--reuse", type=Path, metavar="DIR",
                   help="copy finished runs that are the same run (same config and seed) from "
                        "the sweep under DIR instead of running them again")
    p.add_argument("--seed", type=_seed, default=0, metavar="N", help="base seed (default 0)")
    p.add_argument("--mode", choices=MODES, default="inline", help="runner mode (default inline)")
    p.add_argument("--workers", type=_positive, default=os.cpu_count() or 1, metavar="N",
                   help="runs in parallel (default: the number of cores)")
    p.add_argument("--shard", type=_shard, metavar="I/N",
                   help="run only part i of n of the grid (1-based i/n)")
    return p


def sweep_axes(args: argparse.Namespace) -> dict[str, tuple[Any, ...]]:
    """The grid's axes, in order: the preset's, then --robots, --loss and each --vary.
    ConfigError (naming the key) for a bad level or a key given twice."""
    axes: dict[str, tuple[Any, ...]] = {}
    given = [(SHORT_AXES[flag], tuple(str(v) for v in getattr(args, flag)))
             for flag in SHORT_AXES if getattr(args, flag) is not None] + list(args.vary)
    for key, raw in given:
        if key in axes:
            raise ConfigError(f"--vary {key}: this axis is given twice")
        axes[key] = axis_levels(key, raw)
    for key, levels in PRESETS[args.preset]["axes"].items():
        if key not in axes:
            axes = {key: tuple(levels), **axes}
    return axes


def plan(args: argparse.Namespace) -> list[tuple[dict, Path]]:
    """The (settings, run directory) of every cell this invocation is responsible for."""
    preset = PRESETS[args.preset]
    value = {k: getattr(args, k) if getattr(args, k) is not None else preset[k]
             for k in ("tasks", "selections", "runs", "steps")}
    cells = grid(value["tasks"], value["selections"], sweep_axes(args), value["runs"])
    if args.shard:
        cells = shard(cells, *args.shard)
    plugins = ",".join(args.plugin)
    return [(run_settings(c, value["steps"], args.seed, args.mode, plugins), run_dir(args.out, c))
            for c in cells]


def main(argv: list[str]) -> int:
    """Import the plugins, parse, validate everything before writing, run the sweep, then
    analyse it."""
    prog = "swarmevo experiment"
    first = argparse.ArgumentParser(add_help=False)
    first.add_argument("--plugin", action="append", default=[])
    try:  # before the parser is made: its --tasks and --selections allow what plugins register
        import_plugins(",".join(first.parse_known_args(argv)[0].plugin))
    except ConfigError as error:
        print(f"{prog}: --plugin: {error}", file=sys.stderr)
        return 2
    args = parser().parse_args(argv)
    if args.out.exists() and not args.out.is_dir():
        print(f"{prog}: --out: {args.out} exists and is not a directory", file=sys.stderr)
        return 2
    if args.reuse is not None and not args.reuse.is_dir():
        print(f"{prog}: --reuse: {args.reuse} is not a directory", file=sys.stderr)
        return 2
    try:
        jobs = plan(args)
        for settings, _ in jobs:
            config_from_dict(settings)
    except ConfigError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    problem = foreign_run(jobs)
    if problem:
        print(f"{prog}: --out: {problem}; use another --out", file=sys.stderr)
        return 2
    todo = pending(jobs)
    if args.reuse is not None:
        todo = reuse(todo, args.reuse)
    finished = len(jobs) - len(todo)
    tty = sys.stdout.isatty()
    label = f"runs ({finished} done before)" if finished else "runs"
    progress = Progress(len(todo), label, enabled=tty, stream=sys.stdout)

    def show(outcome: Outcome) -> None:
        elapsed = int(time.perf_counter() - progress.start)
        extra = f"elapsed {elapsed // 3600}:{elapsed // 60 % 60:02d}:{elapsed % 60:02d}"
        if outcome.failed:
            extra += f", {len(outcome.failed)} failed"
        progress.update(len(outcome.finished) + len(outcome.failed), extra, force=True)

    show(Outcome())
    outcome = sweep(todo, args.workers, on_update=show)
    progress.close()
    for path, error in outcome.failed:
        print(f"{prog}: run failed: {path}: {error}", file=sys.stderr)
    if outcome.interrupted:
        done = finished + len(outcome.finished)
        print(f"{prog}: interrupted with {done}/{len(jobs)} runs finished; "
              "the same command resumes", file=sys.stderr)
        return 130
    if outcome.failed:
        return 1
    if args.shard:
        if tty:
            i, n = args.shard
            print(f"shard {i}/{n} done; when every shard is: swarmevo analyze {args.out}")
        return 0
    from swarmevo.analysis.offline.report import analyze

    try:
        report = analyze(args.out)
    except FileNotFoundError as error:
        print(f"{prog}: no report: {error}", file=sys.stderr)
        return 1
    if tty:
        print(f"report: {report}")
    return 0
