"""`swarmevo check RUN_DIR` and the recording check `swarmevo view` makes before it serves a recording."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from swarmevo.analysis import rundir
from swarmevo.analysis.live import rrd_writer as R
from swarmevo.analysis.offline import check
from swarmevo.analysis.offline import rrd_reader as rrd

from swarmevo import cli, view
from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from tests.helpers import wait_for


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny inline run, recorded (run.record is on by default): 6 robots, 600 ticks, ~30 generations."""
    out = tmp_path_factory.mktemp("finished") / "run"
    run_inline(config_from_dict({
        "run": {"mode": "inline", "robots": 6, "steps": 600, "seed": 3, "record_every": 10},
        "world": {"width": 500.0, "height": 400.0, "food": 30},
        "robot": {"evaluation_ticks": 100, "evaluation_jitter": 20, "listening_ticks": 20},
    }), out)
    return out


@pytest.fixture
def run(finished: Path, tmp_path: Path) -> Path:
    """A copy of the finished run, to damage."""
    return Path(shutil.copytree(finished, tmp_path / "run"))


def viewer_is(monkeypatch: pytest.MonkeyPatch, viewer: Callable[..., object]) -> None:
    """``viewer`` stands for every process `swarmevo view` starts but the check's ``rerun rrd`` tools."""
    real = subprocess.Popen

    def popen(cmd: list[str], *args: object, **kwargs: object) -> object:
        return (real if cmd[1:2] == ["rrd"] else viewer)(cmd, *args, **kwargs)

    monkeypatch.setattr(view.subprocess, "Popen", popen)


def checked(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, str], str]:
    """Exit status of `swarmevo check`, its line per item (item -> rest of the line), and its verdict."""
    code = cli.main(["check", str(run_dir)])
    lines = capsys.readouterr().out.splitlines()
    items = dict(line.split(": ", 1) for line in lines[:-1])
    return code, items, lines[-1]


def test_a_finished_run_is_complete(run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, items, verdict = checked(run, capsys)
    assert code == 0, items
    assert list(items) == [rundir.GENERATIONS, rundir.POOLS, rundir.SUMMARY, rundir.RECORDING]
    assert all(line.startswith("OK") for line in items.values())
    assert items[rundir.RECORDING] == "OK (last tick 600)" and verdict == f"{run}: complete"


def test_a_recording_cut_in_half_is_shown_with_a_warning_naming_its_last_intact_tick(
        run: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    recording = run / rundir.RECORDING
    store = check.recording_state(recording, view.find_rerun())
    data = recording.read_bytes()
    recording.write_bytes(data[:len(data) // 2])

    code, items, verdict = checked(run, capsys)
    assert code == 1 and "incomplete or damaged (1 of 4 items)" in verdict
    damage = items[rundir.RECORDING]
    assert damage.startswith("is truncated or damaged (rerun: ")
    last = int(re.fullmatch(r".*; its intact part ends at tick (\d+)", damage)[1])
    assert 0 <= last <= 600 and last % 10 == 0

    opened = []

    class Viewer:  # the native viewer, which reads its files while it runs
        def __init__(self, cmd: list[str]) -> None:
            opened.append((cmd, rrd.read(Path(cmd[2])), RrdReader(cmd[2]).recordings()[0]))

        def wait(self, timeout: float | None = None) -> int:
            return 0

    viewer_is(monkeypatch, Viewer)
    assert view.main([str(run)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [f"swarmevo view: warning: {recording} {damage}; the viewer shows that part"]
    (cmd, notice, ids), = opened
    assert cmd == view.viewer_command(view.find_rerun(), recording, notice=Path(cmd[2]))
    text = notice.static[R.NOTES]["TextDocument:text"][0]
    assert text.startswith("**This recording is damaged.**") and f"ends at tick {last}" in text
    assert (ids.application_id, ids.recording_id) == (store.application_id, store.recording_id)


def record(path: Path, ticks: range) -> R.Recording:
    rec = R.Recording(path, config_toml="[run]\n", walls=np.array([[0, 0, 10, 0], [0, 10, 10, 10]]),
                      robot_radius=1.0, food_radius=1.0, n_robots=3, every=1)
    for t in ticks:
        rec.world_state(t, np.full((3, 2), t % 10, dtype=float), np.zeros(3), np.zeros(3, bool), None)
    return rec


def test_the_last_intact_tick_is_the_last_one_written_whole(tmp_path: Path) -> None:
    path = tmp_path / "whole" / rundir.RECORDING
    rec = record(path, range(20))
    rec.flush()  # ticks 0..19 are on disk
    flushed = path.stat().st_size
    for t in range(20, 40):
        rec.world_state(t, np.zeros((3, 2)), np.zeros(3), np.zeros(3, bool), None)
    rec.close()
    assert check.recording_state(path, view.find_rerun()) == check.RecordingState(
        None, True, 39, "swarmevo", check.recording_state(path, None).recording_id)
    data = path.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[:flushed])  # a writer killed after a flush: whole messages, no footer
    state = check.recording_state(cut, view.find_rerun())
    assert state.readable and state.last_tick == 19
    assert state.damage == "has no footer: its writer did not finish; its intact part ends at tick 19"
    cut.write_bytes(data[:flushed + 100])  # and killed while writing the next message
    state = check.recording_state(cut, view.find_rerun())
    assert state.readable and state.last_tick == 19 and state.damage.endswith("ends at tick 19")
    assert state.damage.startswith("is truncated or damaged (rerun: ")


@pytest.mark.parametrize(("content", "damage"), [
    (b"", "is empty (0 bytes)"),
    (np.random.default_rng(1).bytes(4096), "is not a readable RRD file (rerun: Not an RRD file"),
])
def test_an_empty_or_foreign_recording_is_refused(run: Path, content: bytes, damage: str,
                                                  capsys: pytest.CaptureFixture[str],
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    recording = run / rundir.RECORDING
    recording.write_bytes(content)
    viewer_is(monkeypatch, lambda *a, **k: pytest.fail("must not start"))
    for web in ([], ["--web", "--port", str(free_port()), "--data-port", str(free_port())]):
        assert view.main([str(run), *web]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and err[0].startswith(f"swarmevo view: {recording} {damage}"), err
    code, items, _ = checked(run, capsys)
    assert code == 1 and items[rundir.RECORDING].startswith(damage)


def drop_line(path: Path, line: int) -> str:
    lines = path.read_text().splitlines(keepends=True)
    dropped = lines.pop(line - 1)
    path.write_text("".join(lines))
    return dropped


def test_a_gap_in_a_robots_generations_is_named(run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = [ln.split(",") for ln in (run / rundir.GENERATIONS).read_text().splitlines()[1:]]
    number, row = next((i + 2, r) for i, r in enumerate(rows) if r[1] == "1"
                       and any(s[0] == r[0] and s[1] == "2" for s in rows))
    drop_line(run / rundir.GENERATIONS, number)
    later = next(i + 2 for i, r in enumerate(rows) if r[0] == row[0] and r[1] == "2") - 1
    code, items, _ = checked(run, capsys)
    assert code == 1
    assert items[rundir.GENERATIONS] == (f"line {later}: robot {row[0]}: generation 2 after 0 "
                                         "(a robot's generations must be consecutive)")
    assert "not compared" in items[rundir.POOLS] and "not compared" in items[rundir.SUMMARY]


def test_a_truncated_last_line_is_named(run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = run / rundir.GENERATIONS
    text = path.read_text()
    path.write_text(text[:-7])
    code, items, _ = checked(run, capsys)
    assert code == 1
    assert items[rundir.GENERATIONS].startswith(
        f"its last line (line {text.count(chr(10))}) is cut short (no line end): ")


def test_pools_that_do_not_match_the_generations_are_named(run: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    path = run / rundir.POOLS
    lines = path.read_text().splitlines(keepends=True)
    robot, gen, *rest = lines[1].split(",")
    path.write_text("".join([lines[0], ",".join([robot, "99", *rest]), *lines[2:]]))
    code, items, _ = checked(run, capsys)
    assert code == 1
    assert items[rundir.POOLS] == (f"1 (robot, generation) pairs match no row of generations.csv, "
                                   f"the first ({robot}, 99)")
    path.write_text("".join(ln for ln in lines if ln.split(",")[:2] != [robot, gen]))
    code, items, _ = checked(run, capsys)
    assert code == 1
    assert items[rundir.POOLS] == f"no pool for 1 rows of generations.csv, the first (robot, generation) " \
                                  f"({robot}, {gen})"


def test_a_failed_or_unfinished_run_and_a_row_count_that_differs(run: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    summary = rundir.read_json(run / rundir.SUMMARY)
    rundir.write_json_atomic(run / rundir.SUMMARY, {**summary, "generation_rows": 7})
    code, items, _ = checked(run, capsys)
    assert code == 1 and items[rundir.SUMMARY] == (
        f"generation_rows is 7, but generations.csv has {summary['generation_rows']} rows")
    (run / rundir.SUMMARY).unlink()
    code, items, _ = checked(run, capsys)
    assert code == 1 and items[rundir.SUMMARY] == "missing: the run did not finish (or is still running)"
    rundir.write_json_atomic(run / rundir.FAILURE, {"ok": False, "failure": "the recorder died"})
    code, items, _ = checked(run, capsys)
    assert code == 1 and items[rundir.SUMMARY] == "missing: the run failed (failure.json: the recorder died)"


def test_incarnations_continue_a_robots_series(tmp_path: Path) -> None:
    path = tmp_path / rundir.GENERATIONS
    header = ",".join(rundir.GENERATION_COLUMNS + (check.LIVES,)) + "\n"
    rest = (0,) * (len(rundir.GENERATION_COLUMNS) - 2)

    def rows(*pairs: tuple[int, int, int]) -> str:
        return header + "".join(rundir.format_row((robot, gen, *rest, life)) for robot, gen, life in pairs)

    path.write_text(rows((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 1, 1)))
    finding, pairs = check.generations_finding(path, robots=2)
    assert finding.problem is None and len(pairs) == 5
    path.write_text(rows((0, 0, 0), (0, 0, 0)))
    assert check.generations_finding(path, robots=2)[0].problem == \
        "line 3: robot 0 is in life 1, but its incarnation is 0"
    path.write_text(rows((2, 0, 0)))
    assert check.generations_finding(path, robots=2)[0].problem == \
        "line 2: robot 2 is not one of the run's 2 robots"


def test_no_run_directory_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["check", str(tmp_path / "nope")]) == 2
    assert capsys.readouterr().err == f"swarmevo check: no run directory {tmp_path / 'nope'}\n"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_notice_replaces_the_notes_in_what_a_server_is_sent(tmp_path: Path) -> None:
    """The web path: the recording and then the notice pushed to a rerun gRPC server (here one that saves
    what it gets, on loopback): the newer notes win."""
    path = tmp_path / "run" / rundir.RECORDING
    record(path, range(30)).close()
    data = path.read_bytes()
    path.write_bytes(data[:len(data) * 3 // 4])
    rerun, state = view.find_rerun(), check.recording_state(path, view.find_rerun())
    notice = tmp_path / "notice.rrd"
    R.write_notice(notice, state.application_id, state.recording_id, view.notice_text(path, state))
    port, saved = free_port(), tmp_path / "saved.rrd"
    server = subprocess.Popen([str(rerun), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
                               "--save", str(saved)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: view.listening("127.0.0.1", port), 30, "the rerun server")
        pushed = subprocess.run(view.push_command(rerun, path, data_port=port, notice=notice),
                                capture_output=True, env={**os.environ, "RUST_LOG": "warn"})
        assert pushed.returncode == 0, pushed.stderr

        def notes() -> str:
            try:
                return rrd.read(saved).static[R.NOTES]["TextDocument:text"][0]
            except (RuntimeError, ValueError, KeyError, OSError):
                return ""

        text = wait_for(lambda: notes().startswith("**This recording is damaged.**") and notes(), 30,
                        "the notice in what the server got")
        assert f"ends at tick {state.last_tick}" in text
    finally:
        server.terminate()
        server.wait(timeout=30)
