"""The experiment sweep: grid, seeds, shards, resume, interruption, and the report it ends with."""

import csv
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from swarmevo.analysis.offline.report import analyze
from swarmevo.analysis.rundir import GENERATION_COLUMNS

from swarmevo.config import config_from_dict
from swarmevo.experiment import (
    Cell,
    Outcome,
    cell_seed,
    foreign_run,
    grid,
    main,
    pending,
    run_dir,
    run_settings,
    shard,
    sweep,
)
from tests.helpers import wait_for

FULL_GRID = grid(("navigation", "foraging"), ("best", "rank", "tournament", "random"), {}, 30)
LOG = "SWARMEVO_TEST_RUN_LOG"
INTERRUPT = "SWARMEVO_TEST_INTERRUPT"
SLEEP = "SWARMEVO_TEST_SLEEP"


def fake_run(settings: dict, out: Path) -> dict:
    """Stands in for swarmevo.runner.run: writes a run directory the way the runner does.

    Appends `out` to the file named by $SWARMEVO_TEST_RUN_LOG; raises KeyboardInterrupt
    after writing part of the run when `out` ends with $SWARMEVO_TEST_INTERRUPT; sleeps
    $SWARMEVO_TEST_SLEEP seconds before finishing.
    """
    with open(os.environ[LOG], "a") as log:
        log.write(f"{out}\n")
    out.mkdir(parents=True)
    (out / "config.toml").write_text(config_from_dict(settings).to_toml())
    (out / "generations.csv").write_text(",".join(GENERATION_COLUMNS) + "\n")
    if os.environ.get(INTERRUPT) and str(out).endswith(os.environ[INTERRUPT]):
        (out / "partial").write_text("interrupted here")
        raise KeyboardInterrupt
    time.sleep(float(os.environ.get(SLEEP, "0")))
    run = settings["run"]
    rng = np.random.default_rng(run["seed"])
    pressure = {"best": 3.0, "rank": 2.0, "tournament": 1.5, "random": 0.2}[run["selection"]]
    g = np.arange(12 - rng.integers(0, 2))
    swarm_fitness = pressure * g + rng.normal(0, 0.3, g.size)
    summary = {"mode": "inline", "ticks": run["steps"], "wall_s": 0.0, "ticks_per_s": 0.0,
               "swarm_fitness": swarm_fitness.tolist(), "broadcasts": 0, "deliveries": 0,
               "lost": 0}
    (out / "summary.json").write_text(json.dumps(summary))
    return summary


def _jobs(root: Path, cells: list[Cell], steps: int = 1000) -> list[tuple[dict, Path]]:
    return [(run_settings(c, steps, 7, "inline"), run_dir(root, c)) for c in cells]


def _calls(log: Path) -> list[str]:
    return log.read_text().split() if log.exists() else []


def test_the_paper_grid_has_240_distinct_runs():
    assert len(FULL_GRID) == 240
    assert len({run_dir(Path("d"), c) for c in FULL_GRID}) == 240
    assert run_dir(Path("d"), FULL_GRID[0]) == Path("d/navigation/best/run-000")
    cell = Cell("foraging", "rank", (("run.robots", 50), ("comms.loss", 0.25)), 7)
    assert run_dir(Path("d"), cell) == Path("d/foraging/rank/run.robots=50/comms.loss=0.25/run-007")


@pytest.mark.parametrize("count", [1, 2, 3, 7, 240, 500])
def test_shards_partition_the_grid_exactly(count):
    parts = [shard(FULL_GRID, i, count) for i in range(1, count + 1)]
    flat = [c for part in parts for c in part]
    assert sorted(flat, key=FULL_GRID.index) == FULL_GRID  # every cell once, none twice
    sizes = [len(p) for p in parts]
    assert max(sizes) - min(sizes) <= 1


def test_shard_index_is_1_based_and_checked():
    assert shard(FULL_GRID, 1, 2)[0] == FULL_GRID[0]
    for index, count in ((0, 2), (3, 2), (1, 0)):
        with pytest.raises(ValueError):
            shard(FULL_GRID, index, count)


def test_seeds_depend_only_on_base_seed_and_cell():
    seeds = [cell_seed(7, c) for c in FULL_GRID]
    assert len(set(seeds)) == len(seeds)
    cell = Cell("navigation", "best", (), 3)
    assert cell_seed(7, cell) == seeds[FULL_GRID.index(cell)]
    assert cell_seed(8, cell) != cell_seed(7, cell)
    assert all(0 <= s < 2**32 for s in seeds)


def test_seeds_are_named_not_positional():
    base = grid(("foraging",), ("best", "rank"), {"comms.range": (40.0, 80.0)}, 3)
    seeds = {c: cell_seed(0, c) for c in base}
    # a method, a level and a run inserted before the existing ones, and an axis added
    wider = grid(("navigation", "foraging"), ("random", "best", "tournament", "rank"),
                 {"robot.tournament_k": (2, 4), "comms.range": (20.0, 40.0, 80.0)}, 5)
    by_name = {(c.task, c.selection, dict(c.axes)["comms.range"], c.run): cell_seed(0, c)
               for c in wider if dict(c.axes)["robot.tournament_k"] == 2}
    for c, seed in seeds.items():
        assert by_name[(c.task, c.selection, dict(c.axes)["comms.range"], c.run)] == seed
    # an axis at its default names the same run as no axis at all: the study's own cell
    assert cell_seed(0, Cell("foraging", "best", (("comms.range", 80.0),), 2)) == \
        cell_seed(0, Cell("foraging", "best", (), 2))
    assert cell_seed(0, Cell("foraging", "best", (("comms.range", 40.0),), 2)) != \
        cell_seed(0, Cell("foraging", "best", (), 2))
    assert len(set(seeds.values())) == len(seeds)


def test_settings_are_a_valid_config():
    cell = Cell("foraging", "tournament", (("run.robots", 20), ("comms.loss", 0.5)), 1)
    settings = run_settings(cell, 6000, 3, "inline")
    config = config_from_dict(settings)
    assert (config.run.task, config.run.selection, config.run.robots, config.run.steps,
            config.comms.loss) == ("foraging", "tournament", 20, 6000, 0.5)


def test_resume_after_an_interruption_redoes_only_the_unfinished_run(tmp_path, monkeypatch):
    root, log = tmp_path / "sweep", tmp_path / "calls.log"
    jobs = _jobs(root, grid(("navigation",), ("best",), {"run.robots": (10,)}, 3))
    first, interrupted, never_started = (path for _, path in jobs)
    monkeypatch.setenv(LOG, str(log))
    monkeypatch.setenv(INTERRUPT, interrupted.name)

    outcome = sweep(jobs, workers=1, run_one=fake_run)
    assert outcome.interrupted
    assert outcome.finished == [first]
    assert _calls(log) == [str(first), str(interrupted)]  # nothing new started after Ctrl-C
    assert (interrupted / "partial").exists() and not (interrupted / "summary.json").exists()
    assert not never_started.exists()
    kept = (first / "summary.json").stat().st_mtime_ns

    monkeypatch.delenv(INTERRUPT)
    todo = pending(jobs)
    assert [path for _, path in todo] == [interrupted, never_started]
    outcome = sweep(todo, workers=2, run_one=fake_run)
    assert not outcome.interrupted and not outcome.failed
    assert sorted(_calls(log)[2:]) == sorted([str(interrupted), str(never_started)])
    assert not (interrupted / "partial").exists()  # redone from scratch
    assert (first / "summary.json").stat().st_mtime_ns == kept
    assert pending(jobs) == []


def test_a_failing_run_is_reported_and_the_others_finish(tmp_path, monkeypatch):
    root, log = tmp_path / "sweep", tmp_path / "calls.log"
    jobs = _jobs(root, grid(("foraging",), ("rank", "random"), {"run.robots": (10,)}, 1))
    bad_settings = {**jobs[0][0], "run": {**jobs[0][0]["run"], "selection": "unknown"}}
    monkeypatch.setenv(LOG, str(log))
    outcome = sweep([(bad_settings, jobs[0][1]), jobs[1]], workers=2, run_one=fake_run)
    assert outcome.finished == [jobs[1][1]]
    assert [path for path, _ in outcome.failed] == [jobs[0][1]]
    assert "ConfigError" in outcome.failed[0][1]


def test_a_finished_run_with_other_settings_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv(LOG, str(tmp_path / "calls.log"))
    cell = Cell("navigation", "best", (("run.robots", 10),), 0)
    settings, path = _jobs(tmp_path, [cell], steps=1000)[0]
    fake_run(settings, path)
    assert foreign_run([(settings, path)]) is None
    other = _jobs(tmp_path, [cell], steps=2000)
    assert "run.steps = 1000" in foreign_run(other)


def test_the_sweeps_runs_make_every_file_of_the_report(tmp_path, monkeypatch):
    root = tmp_path / "sweep"
    monkeypatch.setenv(LOG, str(tmp_path / "calls.log"))
    cells = grid(("navigation", "foraging"), ("best", "rank", "tournament", "random"),
                 {"run.robots": (10,), "comms.loss": (0.0, 0.5)}, 2)
    outcome = sweep(_jobs(root, cells), workers=2, run_one=fake_run)
    assert len(outcome.finished) == len(cells) and not outcome.failed
    report = analyze(root)
    out = report.parent
    _check_report(out, len(cells))
    names = {p.name for p in (out / "figures").iterdir()}
    assert {"against_loss_navigation.png", "against_loss_foraging.png"} <= names


def _check_report(out: Path, runs: int) -> None:
    with open(out / "measures.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == runs
    assert {"task", "selection", "loss", "seed", "f_t", "f_c", "f_b", "g_f", "f_a"} <= set(rows[0])
    with open(out / "tests.csv") as f:
        tests = list(csv.DictReader(f))
    conditions = {(r["task"], r["robots"], r["steps"], r["loss"]) for r in rows}
    assert len(tests) == len(conditions) * 4 * 6  # measures x pairs of the 4 methods
    text = (out / "report.md").read_text()
    figures = sorted((out / "figures").glob("*.png"))
    assert len([p for p in figures if p.name.startswith(("fitness_", "measures_"))]) == \
        2 * len(conditions)
    for figure in figures:
        assert f"figures/{figure.name}" in text
    assert "every robot completed" in text


def _run_sweep_then_interrupt(tmp_path: Path, script: str, signum: int = signal.SIGINT
                              ) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, LOG: str(tmp_path / "calls.log"), SLEEP: "60",
           "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent),
                                          str(Path(__file__).parents[1])])}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    wait_for(lambda: len(_calls(tmp_path / "calls.log")) >= 2 or proc.poll() is not None, 60,
             "two runs to start")
    proc.send_signal(signum)  # to the sweep's process only, as `kill -INT` would
    out, err = proc.communicate(timeout=60)
    return proc, out + err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupting_the_sweep_stops_its_runs_and_keeps_finished_ones(tmp_path, signum):
    root = tmp_path / "sweep"
    script = f"""
import test_experiment as t
from pathlib import Path
from swarmevo import experiment
experiment.STOP_GRACE_S = 0.5
jobs = t._jobs(Path({str(root)!r}), experiment.grid(("navigation",), ("best",), {{"run.robots": (10,)}}, 4))
outcome = experiment.sweep(jobs, workers=2, run_one=t.fake_run)
print("interrupted", outcome.interrupted, len(outcome.finished))
"""
    start = time.monotonic()
    proc, output = _run_sweep_then_interrupt(tmp_path, script, signum)
    assert proc.returncode == 0, output
    assert "interrupted True 0" in output
    assert time.monotonic() - start < 30  # the 60 s runs were stopped, not waited for
    started = _calls(tmp_path / "calls.log")
    assert len(started) == 2  # nothing started after the interruption
    assert not any((Path(p) / "summary.json").exists() for p in started)
    assert "Traceback" not in output


runner_missing = importlib.util.find_spec("swarmevo.runner") is None


@pytest.mark.skipif(runner_missing, reason="swarmevo.runner (the inline runner) is not importable")
def test_quick_preset_end_to_end_produces_the_report(tmp_path, capsys):
    from swarmevo.analysis.rundir import SwarmFitness

    root = tmp_path / "quick"
    argv = ["--preset", "quick", "--runs", "2", "--steps", "5000", "--robots", "4",
            "--workers", "2", "--out", str(root)]
    assert main(argv) == 0
    _check_report(root / "report", 16)
    run = run_dir(root, Cell("foraging", "best", (("run.robots", 4),), 1))
    summary = json.loads((run / "summary.json").read_text())
    fs = SwarmFitness(4)
    with open(run / "generations.csv") as f:
        for r in csv.DictReader(f):
            fs.add(int(r["robot"]), int(r["generation"]), float(r["fitness"]))
    assert summary["swarm_fitness"] == pytest.approx(fs.values())
    assert main(argv) == 0  # everything finished: nothing is rerun, the report is remade
    assert capsys.readouterr().out == ""  # quiet when stdout is not a terminal


@pytest.mark.parametrize(("argv", "flag"), [
    (["--tasks", "swimming"], "--tasks"),
    (["--selections", "best,no-such-method"], "--selections"),
    (["--runs", "0"], "--runs"),
    (["--robots", "10,-3"], "--robots"),
    (["--loss", "0,1.5"], "--loss"),
    (["--seed", "-1"], "--seed"),
    (["--mode", "cloud"], "--mode"),
    (["--workers", "two"], "--workers"),
    (["--shard", "3/2"], "--shard"),
    (["--shard", "0/2"], "--shard"),
    (["--preset", "huge"], "--preset"),
])
def test_bad_arguments_exit_2_naming_the_flag(tmp_path, capsys, argv, flag):
    out = tmp_path / "never"
    tiny = ["--preset", "quick", "--runs", "1", "--steps", "50", "--robots", "2"]  # if not refused
    with pytest.raises(SystemExit) as exit_:
        main([*tiny, *argv, "--out", str(out)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and flag in err
    assert not out.exists()


@pytest.mark.parametrize(("vary", "named"), [
    ("comms.range=40,-5", "comms.range"),
    ("comms.rnage=40", "comms.rnage"),
    ("robot.tournament_k=2,two", "robot.tournament_k"),
    ("run.seed=1,2", "--seed"),
    ("run.selection=best", "--selections"),
])
def test_bad_vary_levels_exit_2_naming_the_key(tmp_path, capsys, vary, named):
    out = tmp_path / "never"
    assert main(["--preset", "quick", "--runs", "1", "--steps", "50", "--robots", "2",
                 "--vary", vary, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err
    assert not out.exists()


def test_vary_twice_and_malformed_vary_are_refused(tmp_path, capsys):
    out = tmp_path / "never"
    tiny = ["--preset", "quick", "--runs", "1", "--steps", "50", "--robots", "2"]  # if not refused
    assert main([*tiny, "--vary", "comms.loss=0", "--loss", "0.5", "--out", str(out)]) == 2
    assert "comms.loss" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["--preset", "quick", "--runs", "1", "--vary", "comms.range", "--out", str(out)])
    assert exit_.value.code == 2 and "--vary" in capsys.readouterr().err
    assert not out.exists()


def test_vary_makes_named_directories_and_reuse_copies_the_same_runs(tmp_path, monkeypatch):
    from swarmevo import experiment

    monkeypatch.setenv(LOG, str(tmp_path / "calls.log"))
    monkeypatch.setattr(experiment, "execute_run", fake_run)
    study = tmp_path / "study"
    common = ["--tasks", "foraging", "--selections", "best", "--runs", "2", "--steps", "1000",
              "--workers", "1"]
    monkeypatch.setattr(experiment, "sweep", lambda jobs, workers, on_update=None:
                        _serial(jobs))
    assert main([*common, "--out", str(study)]) == 0
    sens = tmp_path / "sens"
    assert main([*common, "--vary", "comms.range=40,80", "--out", str(sens),
                 "--reuse", str(study)]) == 0
    made = sorted(str(p.parent.relative_to(sens)) for p in sens.rglob("summary.json")
                  if "report" not in p.parts)
    assert made == ["foraging/best/comms.range=40/run-000", "foraging/best/comms.range=40/run-001",
                    "foraging/best/comms.range=80/run-000", "foraging/best/comms.range=80/run-001"]
    ran = _calls(tmp_path / "calls.log")
    assert len(ran) == 4 and all("comms.range=40" in r for r in ran[2:])  # the 80s were copied
    for k in ("000", "001"):
        same = sens / "foraging/best/comms.range=80" / f"run-{k}"
        assert (same / "summary.json").read_text() == \
            (study / "foraging/best" / f"run-{k}" / "summary.json").read_text()


def _serial(jobs):
    outcome = Outcome()
    for settings, path in jobs:
        fake_run(settings, path)
        outcome.finished.append(path)
    return outcome


def test_out_is_required():
    with pytest.raises(SystemExit) as exit_:
        main(["--preset", "quick"])
    assert exit_.value.code == 2



def test_a_sweep_too_short_for_a_generation_says_why_in_one_line(tmp_path, capsys):
    root = tmp_path / "short"
    argv = ["--preset", "quick", "--tasks", "foraging", "--selections", "best", "--runs", "1",
            "--steps", "50", "--robots", "3", "--workers", "1", "--out", str(root)]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "no report" in err[0] and "none usable" in err[0]
    assert "no generation completed by every robot" in err[0]
    assert (run_dir(root, Cell("foraging", "best", (("run.robots", 3),), 0)) / "summary.json").exists()
