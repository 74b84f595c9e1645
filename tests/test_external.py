"""Robots from outside a launcher run (`swarmevo run --external-robots`): started from the
command lines the launcher prints, they join like any robot; one that leaves and comes back is
either kept as a new life (--restart-robots) or refused before it produces a record."""

import json
import os
import shlex
import signal
import subprocess
import sys
from pathlib import Path

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from tests.helpers import processes_mentioning, wait_for

EXTERNAL = "2"


def small(steps: int = 1500):
    return config_from_dict({
        "run": {"robots": 6, "steps": steps, "seed": 4, "robots_per_process": 3,
                "selection": "rank", "record": False},
        "world": {"width": 400.0, "height": 300.0, "food": 20},
        "robot": {"evaluation_ticks": 150, "evaluation_jitter": 40, "listening_ticks": 30}})


def launch(tmp_path: Path, cfg, *flags: str) -> tuple[subprocess.Popen, Path]:
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "swarmevo", "run", "--config", str(conf),
                             "--out", str(out), "--quiet", "--external-robots", EXTERNAL, *flags],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, out


def external_lines(out: Path) -> list[str]:
    path = out / "logs" / "external.txt"
    return wait_for(lambda: path.exists() and path.read_text().splitlines(), 60,
                    "logs/external.txt")


def start(line: str, log: Path) -> subprocess.Popen:
    with open(log, "ab") as f:
        return subprocess.Popen(shlex.split(line), stdout=f, stderr=subprocess.STDOUT,
                                start_new_session=True)


def rows(out: Path) -> int:
    path = out / "generations.csv"
    return path.read_text().count("\n") - 1 if path.exists() else -1


def finish(proc: subprocess.Popen, robots: list[subprocess.Popen]) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=180)
    finally:
        proc.kill()
        for r in robots:
            if r.poll() is None:
                os.killpg(r.pid, signal.SIGKILL)


def test_an_external_robot_from_the_printed_line_reproduces_inline(tmp_path):
    cfg = small()
    proc, out = launch(tmp_path, cfg)
    robots = []
    try:
        (line,) = external_lines(out)
        assert "--ids 2-2" in line and "--credentials" in line and "--run-id" in line
        robots.append(start(line, tmp_path / "external.log"))
    finally:
        stdout, stderr = finish(proc, robots)
    assert proc.returncode == 0, stderr
    assert line in stdout.splitlines()
    assert robots[0].wait(10) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["late"] == 0 and summary["external_robots"] == ["2-2"]
    assert summary["processes"] == {"recorder": 1, "robot": 2, "world": 1}
    assert "robots/2-2" in summary["stats_from"]
    inline = run_inline(cfg.replace("run", mode="inline"), tmp_path / "inline")
    assert (out / "generations.csv").read_bytes() == \
        (tmp_path / "inline" / "generations.csv").read_bytes()
    assert summary["deliveries"] == inline["deliveries"] > 0
    assert not processes_mentioning(str(out))


def rejoin(tmp_path: Path, *flags: str) -> tuple[dict, list[str]]:
    """Start the external robot, kill it once it has finished generations, start it again from
    the same line; the run's summary and generations.csv lines."""
    proc, out = launch(tmp_path, small(steps=3000), *flags)
    robots = []
    try:
        (line,) = external_lines(out)
        robots.append(start(line, tmp_path / "external.log"))
        wait_for(lambda: rows(out) >= 12, 120, "the first generations")
        os.killpg(robots[0].pid, signal.SIGKILL)
        robots[0].wait(10)
        robots.append(start(line, tmp_path / "external.log"))
    finally:
        _, stderr = finish(proc, robots)
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["malformed"] == 0 and list(summary["robots_lost"]) == ["2"]
    lines = (out / "generations.csv").read_text().splitlines()
    # every row a robot sent was kept: nothing dropped as out of sequence
    assert len(lines) - 1 == summary["generation_rows"] == \
        summary["messages"]["telemetry"]["received"]
    return summary, lines


def test_a_robot_that_comes_back_is_refused_before_it_produces_a_record(tmp_path):
    summary, lines = rejoin(tmp_path)
    lost = summary["robots_lost"]["2"]
    assert summary["robots_refused"] == {"2": summary["robots_refused"]["2"]} and \
        summary["robots_refused"]["2"] >= lost
    assert summary["robots_rejoined"] == {}
    assert max(int(ln.split(",")[3]) for ln in lines[1:] if ln.startswith("2,")) <= lost


def test_a_robot_that_comes_back_is_kept_as_a_new_life(tmp_path):
    summary, lines = rejoin(tmp_path, "--restart-robots")
    back = summary["robots_rejoined"]["2"]
    assert summary["robots_refused"] == {} and back >= summary["robots_lost"]["2"]
    assert lines[0].endswith(",incarnation")
    table = [[int(float(v)) for v in ln.split(",")] for ln in lines[1:]]
    reborn = [r for r in table if r[0] == 2 and r[-1] == 1]
    assert reborn and reborn[0][1] == 0 and reborn[0][2] >= back  # generation 0 from its join
    first = [r for r in table if r[0] == 2 and r[-1] == 0]
    assert [r[1] for r in first] == list(range(len(first))) and len(first) >= 1
    assert all(r[-1] == 0 for r in table if r[0] != 2)
