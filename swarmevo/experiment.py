"""`swarmevo experiment --out DIR`: a sweep of independent runs over a grid, then its report.

The grid is tasks x selections x robots x loss levels x runs (in that order);
each grid cell is one run in its own directory

    DIR/<task>/<selection>/robots-<N>/loss-<p>/run-<k>/      (k = 000, 001, ...)

Seeds: cell (task, selection, robots, loss, k) runs with seed
    numpy.random.SeedSequence(base_seed, spawn_key=(task index in robot.fitness.TASKS,
        selection index in robot.selection.SELECTIONS, robots, round(loss * 10**6), k)
    ).generate_state(1)[0]                                   (a 32-bit unsigned integer)
so a run's seed depends only on the base seed and its own cell: adding runs,
loss levels or methods never changes the runs already made.

Resuming: a run directory holding summary.json (the runner writes it last,
atomically) is finished and skipped; one without is deleted and redone. A
finished run made with other settings stops the sweep before it starts.
Ctrl-C stops the sweep; finished runs stay intact, the command resumes it.

Sharding: `--shard i/n` (1-based, 1 <= i <= n) runs the grid cells whose
0-based grid index is congruent to i-1 modulo n; the n shards of one grid
(same axes in every job) are disjoint and together cover it. `swarmevo analyze
DIR` merges the shards' runs.

Without --shard, the sweep ends with `swarmevo analyze DIR` into DIR/report.
Exit status: 0 done, 1 some runs failed, 2 bad arguments, 130 interrupted.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import shutil
import signal
import sys
import time
import tomllib
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robot.fitness import TASKS
from robot.selection import SELECTIONS
from swarmevo.config import MODES, ConfigError, config_from_dict
from swarmevo.progress import Progress

PRESETS: dict[str, dict[str, object]] = {
    "paper": {"tasks": TASKS, "selections": SELECTIONS, "runs": 30, "steps": 500_000,
              "robots": (50,), "loss": (0.0,)},
    # quick: 40 runs of ~25 generations, measured 30 s on 2 cores (5 runs: p can reach < 0.01)
    "quick": {"tasks": TASKS, "selections": SELECTIONS, "runs": 5, "steps": 50_000,
              "robots": (20,), "loss": (0.0,)},
}
STOP_GRACE_S = 5.0  # after Ctrl-C: time for runs to stop on their own before being signalled
STOP_TIMEOUT_S = 30.0  # then time to stop on SIGTERM before being killed


@dataclass(frozen=True)
class Cell:
    """One run of the grid."""

    task: str
    selection: str
    robots: int
    loss: float
    run: int


def grid(tasks: Sequence[str], selections: Sequence[str], robots: Sequence[int],
         losses: Sequence[float], runs: int) -> list[Cell]:
    """Every cell, in the documented order (task, selection, robots, loss, run)."""
    return [Cell(t, s, n, p, k) for t in tasks for s in selections for n in robots
            for p in losses for k in range(runs)]


def shard(cells: Sequence[Cell], index: int, count: int) -> list[Cell]:
    """The index-th (1-based) of count disjoint parts: every count-th cell from index-1."""
    if not 1 <= index <= count:
        raise ValueError(f"shard {index}/{count}: need 1 <= i <= n")
    return list(cells[index - 1::count])


def cell_seed(base_seed: int, cell: Cell) -> int:
    """The run's seed, derived from the base seed and the cell alone (module docstring)."""
    key = (TASKS.index(cell.task), SELECTIONS.index(cell.selection), cell.robots,
           round(cell.loss * 1_000_000), cell.run)
    return int(np.random.SeedSequence(base_seed, spawn_key=key).generate_state(1)[0])


def run_dir(root: Path, cell: Cell) -> Path:
    """Where the cell's run lives under the sweep directory."""
    return (root / cell.task / cell.selection / f"robots-{cell.robots}"
            / f"loss-{cell.loss:g}" / f"run-{cell.run:03d}")


def run_settings(cell: Cell, steps: int, base_seed: int, mode: str) -> dict[str, dict[str, object]]:
    """The run's configuration as a nested dict (swarmevo.config.config_from_dict's input)."""
    return {
        "run": {"mode": mode, "task": cell.task, "selection": cell.selection,
                "robots": cell.robots, "steps": steps, "seed": cell_seed(base_seed, cell),
                "record": False},
        "comms": {"loss": cell.loss},
    }


def is_finished(path: Path) -> bool:
    """A run is finished when its summary.json exists (written last by the runner)."""
    return (path / "summary.json").is_file()


def settings_mismatch(path: Path, settings: dict[str, dict[str, object]]) -> str | None:
    """Why a finished run does not belong to this sweep (None if it does); mode is not compared."""
    try:
        config = tomllib.loads((path / "config.toml").read_text())
    except (OSError, tomllib.TOMLDecodeError) as error:
        return f"{path}: finished, but its config.toml cannot be read ({error})"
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
    SIGTERM, then SIGKILL after STOP_TIMEOUT_S.
    """
    outcome = Outcome()
    queue = list(jobs)
    if not queue:
        return outcome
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
    p.add_argument("--tasks", type=_names(TASKS, "task"), metavar="LIST",
                   help="comma list of " + ", ".join(TASKS))
    p.add_argument("--selections", type=_names(SELECTIONS, "selection"), metavar="LIST",
                   help="comma list of " + ", ".join(SELECTIONS))
    p.add_argument("--runs", type=_positive, metavar="N", help="independent runs per grid cell")
    p.add_argument("--steps", type=_positive, metavar="N", help="simulation steps per run")
    p.add_argument("--robots", type=_positives, metavar="LIST", help="swarm size(s), comma list")
    p.add_argument("--loss", type=_losses, metavar="LIST", help="packet loss probabilities, comma list")
    p.add_argument("--seed", type=_seed, default=0, metavar="N", help="base seed (default 0)")
    p.add_argument("--mode", choices=MODES, default="inline", help="runner mode (default inline)")
    p.add_argument("--workers", type=_positive, default=os.cpu_count() or 1, metavar="N",
                   help="runs in parallel (default: the number of cores)")
    p.add_argument("--shard", type=_shard, metavar="I/N",
                   help="run only part i of n of the grid (1-based i/n)")
    return p


def plan(args: argparse.Namespace) -> list[tuple[dict, Path]]:
    """The (settings, run directory) of every cell this invocation is responsible for."""
    axes = {k: getattr(args, k) if getattr(args, k) is not None else v
            for k, v in PRESETS[args.preset].items()}
    cells = grid(axes["tasks"], axes["selections"], axes["robots"], axes["loss"], axes["runs"])
    if args.shard:
        cells = shard(cells, *args.shard)
    return [(run_settings(c, axes["steps"], args.seed, args.mode), run_dir(args.out, c))
            for c in cells]


def main(argv: list[str]) -> int:
    """Parse, validate everything before writing, run the sweep, then analyse it."""
    args = parser().parse_args(argv)
    prog = "swarmevo experiment"
    if args.out.exists() and not args.out.is_dir():
        print(f"{prog}: --out: {args.out} exists and is not a directory", file=sys.stderr)
        return 2
    jobs = plan(args)
    try:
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
    from analysis.offline.report import analyze

    report = analyze(args.out)
    if tty:
        print(f"report: {report}")
    return 0
