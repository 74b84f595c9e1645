"""The run directory has one owner (analysis/rundir.py): its file names, its config read through
the validator, one summary schema in both modes and one finish() that writes it."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest
from swarmevo.analysis import rundir
from swarmevo.analysis.rundir import RunDirectory
from swarmevo.comms.session import free_port
from swarmevo.shared.runconfig import ConfigError, RunConfig

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from swarmevo.launcher import run_distributed
from tests.helpers import listening, stop_processes, wait_for

ROOT = Path(__file__).resolve().parents[1]
OWNER = Path("analysis", "rundir.py")
CHECKED = ("analysis", "comms", "robot", "world", "swarmevo", "bench")
"""The folders whose code must name a run directory's files through the owner (tests may spell
them out where the on-disk layout is the point)."""


def literals(source: str) -> list[tuple[int, str]]:
    """(line, text) of each string literal of a module that names a file of a run directory: one
    without whitespace that has a name of rundir.RUN_FILES as a path component ("summary.json",
    "logs/commands.txt", the "/pools.csv" of f"{out}/pools.csv"). Docstrings and other bare string
    statements are documentation, and prose (with spaces) is not a path: neither counts."""
    tree = ast.parse(source)
    prose = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)}
    found = [node for node in ast.walk(tree)
             if isinstance(node, ast.Constant) and isinstance(node.value, str)
             and id(node) not in prose and not any(c.isspace() for c in node.value)
             and set(node.value.split("/")) & set(rundir.RUN_FILES)]
    return [(node.lineno, node.value) for node in sorted(found, key=lambda n: (n.lineno, n.col_offset))]


def violations(root: Path) -> list[str]:
    """'path:line: literal' for each such literal under root's CHECKED folders, the owner aside."""
    return [f"{path.relative_to(root)}:{line}: {text!r}"
            for folder in CHECKED for path in sorted((root / folder).rglob("*.py"))
            if path.relative_to(root) != OWNER
            for line, text in literals(path.read_text(encoding="utf-8"))]


def test_no_file_name_of_a_run_directory_outside_its_owner():
    assert violations(ROOT) == []


def test_the_check_sees_each_kind_of_literal(tmp_path):
    modules = {
        "swarmevo/a.py": '"""Writes summary.json."""\nfrom pathlib import Path\n'
                         'def f(out):\n    """Reads config.toml."""\n'
                         '    return Path(out) / "summary.json", help("run dir holding recording.rrd")\n',
        "bench/b.py": 'def g(out, name):\n    return f"{out}/logs/{name}.log", out.rglob("config.toml")\n',
        "analysis/c.py": 'X = "pools.csv"\n"""the pools, written pools.csv"""\nY = "logs"\n',
        "analysis/rundir.py": 'SUMMARY = "summary.json"\n',
        "world/d.py": 'Z = "my_summary.json", "summary.json.tmp", "*.rrd"\n',
    }
    for name, source in modules.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(source)
    assert violations(tmp_path) == [
        "analysis/c.py:1: 'pools.csv'", "analysis/c.py:3: 'logs'",
        "swarmevo/a.py:5: 'summary.json'", "bench/b.py:2: '/logs/'", "bench/b.py:2: 'config.toml'"]


def test_the_names_and_the_schema_are_each_defined_once():
    assert len(set(rundir.RUN_FILES)) == len(rundir.RUN_FILES)
    parts = [rundir.COMMON_KEYS, rundir.INLINE_KEYS, rundir.DISTRIBUTED_KEYS, rundir.LAUNCHER_KEYS,
             rundir.FAILURE_KEYS]
    assert sum(map(len, parts)) == len(set().union(*parts))
    run_dir = RunDirectory("r")
    assert [p.relative_to("r").as_posix() for p in (
        run_dir.config_file, run_dir.generations_file, run_dir.pools_file, run_dir.summary_file,
        run_dir.failure_file, run_dir.records_file, run_dir.recording_file, run_dir.logs_dir,
        run_dir.commands_file, run_dir.external_file, run_dir.log_file("world"))] == [
        "config.toml", "generations.csv", "pools.csv", "summary.json", "failure.json",
        "records.json", "recording.rrd", "logs", "logs/commands.txt", "logs/external.txt",
        "logs/world.log"]  # the layout runs on disk have: never renamed


def test_a_run_directory_of_an_older_version_reads_with_the_defaults(tmp_path):
    run_dir = RunDirectory(tmp_path)
    with pytest.raises(FileNotFoundError, match="no config.toml"):
        run_dir.config()
    run_dir.config_file.write_text('[run]\nrobots = 7\nselection = "rank"\n\n[comms]\nloss = 0\n')
    config = run_dir.config()
    assert config.run.robots == 7 and config.run.selection == "rank"
    assert config.comms.loss == 0.0 and isinstance(config.comms.loss, float)
    assert config.run.steps == RunConfig.steps and config == config_from_dict(
        {"run": {"robots": 7, "selection": "rank"}})
    run_dir.config_file.write_text("[run]\nbogus = 1\n")
    with pytest.raises(ConfigError, match="run.bogus"):
        run_dir.config()


def test_finish_writes_summary_or_failure_last_in_the_one_schema(tmp_path):
    config = config_from_dict({"run": {"robots": 4, "seed": 5}})
    run_dir = RunDirectory(tmp_path / "run")
    run_dir.start(config)
    assert run_dir.config() == config and not run_dir.finished
    run_dir.write_records({"mode": "distributed", "records_complete": False})
    failed = run_dir.finish(config.run, run_dir.records(), "the records are incomplete")
    assert not run_dir.finished and not run_dir.records_file.exists()
    assert json.loads(run_dir.failure_file.read_text()) == failed == {
        **dict.fromkeys(rundir.COMMON_KEYS), "ok": False, "mode": "distributed",
        "task": config.run.task, "selection": config.run.selection, "robots": 4, "seed": 5,
        "records_complete": False, "failure": "the records are incomplete"}
    run_dir.start(config)  # the directory reused (--force): the earlier outcome goes
    assert not run_dir.failure_file.exists()
    done = run_dir.finish(config.run, {"mode": "inline", "ticks": 10})
    assert run_dir.finished and run_dir.summary() == done and done["ok"] is True
    assert list(done)[:len(rundir.COMMON_KEYS)] == list(rundir.COMMON_KEYS)
    assert RunDirectory.find(tmp_path) and RunDirectory.find(tmp_path)[0].path == run_dir.path


def small(**run):
    return config_from_dict({
        "run": {"robots": 4, "steps": 600, "seed": 3, "record": False, **run},
        "world": {"width": 400.0, "height": 300.0, "food": 20},
        "robot": {"evaluation_ticks": 100, "evaluation_jitter": 20, "listening_ticks": 20}})


SAME_VALUES = ("task", "selection", "robots", "seed", "ticks", "generations_complete",
               "generation_rows", "swarm_fitness", "broadcasts", "deliveries", "lost", "rejected",
               "food_collected")
"""The common keys whose values a lockstep run and the inline runner share (the rest are times)."""


def test_inline_and_distributed_summaries_have_one_schema(tmp_path):
    cfg = small()
    inline = run_inline(cfg, tmp_path / "inline")
    dist = run_distributed(cfg, tmp_path / "dist")
    on_disk = {mode: RunDirectory(tmp_path / mode).summary() for mode in ("inline", "dist")}
    assert on_disk == {"inline": inline, "dist": dist}
    assert set(inline) == rundir.COMMON_KEYS.keys() | rundir.INLINE_KEYS.keys()
    assert set(dist) == (rundir.COMMON_KEYS.keys() | rundir.DISTRIBUTED_KEYS.keys()
                         | rundir.LAUNCHER_KEYS.keys())
    assert inline["ok"] is True and dist["ok"] is True
    assert (inline["mode"], dist["mode"]) == ("inline", "distributed")
    assert {k: dist[k] for k in SAME_VALUES} == {k: inline[k] for k in SAME_VALUES}
    assert None not in [dist[k] for k in rundir.COMMON_KEYS]


def test_a_recorder_started_by_hand_writes_the_summary_in_the_one_schema(tmp_path):
    """No launcher: the recorder's --write-summary goes through the same finish()."""
    cfg = small(mode="distributed", authenticate=False)
    conf = tmp_path / "config.toml"
    conf.write_text(cfg.to_toml())
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    common = ["--config", str(conf), "--run-id", "byhand"]
    out = RunDirectory(tmp_path / "run")
    log = open(tmp_path / "log.txt", "wb")

    def start(*cmd: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", *cmd, *common], stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)

    procs = [start("swarmevo.host_world", "--listen", endpoint)]
    try:
        wait_for(lambda: listening(endpoint), 60, "the world's router")
        procs.append(start("swarmevo.analysis.live.recorder", "--connect", endpoint, "--out", str(out.path),
                           "--write-summary"))
        procs.append(start("swarmevo.robot", "--connect", endpoint, "--ids", "0-3"))
        wait_for(lambda: procs[1].poll() is not None, 120, "the recorder to finish")
        assert procs[1].returncode == 0, (tmp_path / "log.txt").read_text()[-2000:]
    finally:
        stop_processes(procs)
        log.close()
    summary = out.summary()
    assert set(summary) == rundir.COMMON_KEYS.keys() | rundir.DISTRIBUTED_KEYS.keys()
    assert summary["ok"] is True and summary["robots"] == 4 and summary["seed"] == 3
    assert not out.records_file.exists()
