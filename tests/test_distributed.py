"""End-to-end runs of the distributed mode: real zenoh router and sessions, real OS processes,
on loopback (each run picks its own free port and run id)."""

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from swarmevo.analysis.rundir import GENERATION_COLUMNS

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from swarmevo.launcher import run_distributed
from tests.helpers import kill_one, processes_mentioning, wait_for


def small(steps=1500, loss=0.0, per_process=1, robots=10, world=None, robot=None, **run):
    return config_from_dict({
        "run": {"robots": robots, "steps": steps, "seed": 3, "selection": "tournament",
                "robots_per_process": per_process, **run},
        "world": {"width": 500.0, "height": 400.0, "food": 40, **(world or {})},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40,
                  **(robot or {})},
        "comms": {"loss": loss},
    })


def same_records(a: Path, b: Path) -> None:
    """generations.csv and pools.csv of two run directories, byte for byte."""
    for name in ("generations.csv", "pools.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.mark.parametrize("robots, per_process, loss", [
    (10, 1, 0.0), (10, 5, 0.3), (10, 1, 0.3), (10, 5, 0.0),
    (16, 16, 0.3),  # more than robot.config.SMALL_PROCESS: the compiled batch in a robot node
])
def test_lockstep_reproduces_inline_byte_for_byte(tmp_path, robots, per_process, loss):
    cfg = small(loss=loss, per_process=per_process, robots=robots)
    inline = run_inline(cfg, tmp_path / "inline")
    dist = run_distributed(cfg, tmp_path / "dist")
    a = (tmp_path / "inline" / "generations.csv").read_bytes()
    assert a.count(b"\n") > 40
    same_records(tmp_path / "inline", tmp_path / "dist")
    for key in ("broadcasts", "deliveries", "lost", "swarm_fitness", "generations_complete"):
        assert dist[key] == inline[key], key
    assert dist["ok"] and dist["late"] == 0 and dist["malformed"] == 0
    assert dist["processes"] == {"recorder": 1, "robot": robots // per_process, "world": 1}
    assert dist["messages"]["act"]["received"] == robots * 1500
    assert dist["messages"]["sense"]["sent"] == dist["messages"]["sense"]["received"]
    # a process of several robots speaks in bundles (docs/protocol.md §5, BUNDLE): each tick one
    # of its robots' SENSEs, one of their ACTs, and one of their BROADCASTs (most ticks)
    bundles = dist["messages"]["bundle"]
    processes = robots // per_process
    assert bundles["sent"] == bundles["received"]
    if per_process == 1:
        assert bundles["sent"] == 0
    else:
        assert 2 * 1500 * processes < bundles["sent"] <= 3 * 1500 * processes
        assert "bundle" in dist["balance_checked"] and dist["unbalanced"] == {}
    assert not (tmp_path / "dist" / "failure.json").exists()


@pytest.mark.parametrize("task, per_process", [("navigation", 1), ("foraging", 16)])
def test_lockstep_reproduces_inline_with_the_body_and_isolation_options(tmp_path, task,
                                                                         per_process):
    """Forward-only motors, the front ray layout, a slower turn and mEDEA's inactive isolated
    robots: the options that change the records, in both modes (per_process 1 runs the
    uncompiled batch, 16 robots in one process the compiled one)."""
    cfg = small(task=task, robots=16, per_process=per_process,
                world={"motors": "forward", "ray_layout": "front", "max_turn_deg": 10.0},
                robot={"isolated": "inactive"})
    run_inline(cfg, tmp_path / "inline")
    run_distributed(cfg, tmp_path / "dist")
    same_records(tmp_path / "inline", tmp_path / "dist")
    rows = (tmp_path / "inline" / "generations.csv").read_text().splitlines()
    assert len(rows) > 40


def test_separate_broker_and_realtime_clock(tmp_path):
    cfg = small(steps=600, broker_in="separate")
    inline = run_inline(cfg, tmp_path / "inline")
    dist = run_distributed(cfg, tmp_path / "sep")
    assert dist["processes"]["broker"] == 1
    same_records(tmp_path / "inline", tmp_path / "sep")
    assert dist["deliveries"] == inline["deliveries"]
    rt = run_distributed(small(steps=300, clock="realtime", tick_hz=100.0, per_process=5),
                         tmp_path / "rt")
    assert rt["ok"] and rt["clock"] == "realtime" and rt["ticks"] == 300
    assert 0 < rt["ticks_per_s"] <= 110
    # stale counts the (robot, tick) pairs stepped on an older command; the others were
    # stepped on that tick's own ACT, so there were no more of them than ACTs received
    fresh = 10 * 300 - rt["stale"]
    assert 0 < fresh <= rt["messages"]["act"]["received"] and rt["broadcasts"] > 0


def launch_cli(tmp_path, *args, cfg=None):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "swarmevo", "run", "--mode", "distributed", "--out", str(out),
           "--quiet", *args]
    conf = tmp_path / "c.toml"
    conf.write_text((cfg or small(steps=4000)).to_toml())
    proc = subprocess.Popen(cmd + ["--config", str(conf)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    return proc, out


def rows(out: Path) -> int:
    try:
        return (out / "generations.csv").read_text().count("\n") - 1
    except FileNotFoundError:
        return -1


def test_sigkill_of_a_robot_does_not_stop_the_run(tmp_path):
    proc, out = launch_cli(tmp_path)
    try:
        wait_for(lambda: rows(out) >= 3, 120, "the first generations")
        kill_one(str(out), "--ids 3-3")
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["ticks"] == 4000
    assert list(summary["robots_lost"]) == ["3"] and 0 < summary["robots_lost"]["3"] < 4000
    assert summary["exit_codes"] == {"robots-3-3": -signal.SIGKILL}
    assert summary["late"] <= 1
    assert summary["generations_complete"] >= 1
    assert not (out / "records.json").exists()  # the recorder's account, folded into the summary
    assert not processes_mentioning(str(out))


def test_ctrl_c_leaves_no_child_alive(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("{}")  # an earlier run's, in a directory reused by --force
    proc, out = launch_cli(tmp_path, "--force")
    try:
        wait_for(lambda: len(processes_mentioning(str(out))) >= 12, 120, "all processes")
        wait_for(lambda: rows(out) >= 1, 120, "the first generations")
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    wait_for(lambda: not processes_mentioning(str(out)), 10, "every child to be gone")
    assert not (out / "summary.json").exists()
    assert json.loads((out / "failure.json").read_text())["failure"] == "interrupted"
    lines = (out / "generations.csv").read_text().splitlines()
    assert lines[0] == ",".join(GENERATION_COLUMNS)
    assert all(ln.count(",") == len(GENERATION_COLUMNS) - 1 for ln in lines)


def test_recording_in_distributed_mode_and_a_recorder_crash(tmp_path):
    from swarmevo.analysis.live import rrd_writer as R
    from swarmevo.analysis.offline import rrd_reader as rrd

    cfg = small(steps=600, record_every=10, loss=0.25)
    dist = run_distributed(cfg, tmp_path / "rec")
    run_inline(cfg, tmp_path / "inline")
    r, inline = rrd.read(tmp_path / "rec" / "recording.rrd"), rrd.read(tmp_path / "inline" / "recording.rrd")
    ticks, pos = r.robot_positions()
    assert ticks.tolist() == list(range(0, 601, 10)) and pos.shape[1:] == (10, 2)
    np_fs = r.swarm_fitness()[1].tolist()
    assert np_fs == dist["swarm_fitness"]
    assert dist["messages"]["lost"]["sent"] == dist["messages"]["lost"]["received"] > 0
    for entity in (R.DELIVERED, R.LOST):  # each drawn in the window it happened in, as inline draws it
        for component in ("Arrows2D:origins", "Arrows2D:vectors"):
            a, b = r.points(entity, component), inline.points(entity, component)
            assert a[0].tolist() == b[0].tolist(), entity
            assert all(np.array_equal(x, y) for x, y in zip(a[1], b[1], strict=True)), entity
    assert sum(len(v) for v in r.points(R.LOST, "Arrows2D:vectors")[1]) > 0
    proc, out = launch_cli(tmp_path)
    try:
        wait_for(lambda: rows(out) >= 3, 120, "the first generations")
        kill_one(str(out), "swarmevo.analysis.live.recorder")
        proc.communicate(timeout=180)
    finally:
        proc.kill()
    assert proc.returncode == 1
    failure = json.loads((out / "failure.json").read_text())
    assert "recorder" in failure["failure"] and failure["processes"]["robot"] == 10
    assert not (out / "summary.json").exists()
    lines = (out / "generations.csv").read_text().splitlines()
    assert len(lines) >= 4 and all(ln.count(",") == len(GENERATION_COLUMNS) - 1 for ln in lines)
    assert subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify",
                           "--check-footers", "false", str(out / "recording.rrd")],
                          capture_output=True).returncode == 0
    assert not processes_mentioning(str(out))


def test_broker_killed_is_restarted_and_robots_evolve_meanwhile(tmp_path):
    proc, out = launch_cli(tmp_path, cfg=small(steps=5000, broker_in="separate"))
    try:
        wait_for(lambda: rows(out) >= 10, 120, "the first generations")
        kill_one(str(out), " -m swarmevo.comms.broker_node ")
        _, stderr = proc.communicate(timeout=240)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["ticks"] == 5000
    assert summary["restarts"] == {"broker": 1}
    assert summary["processes"]["broker"] == 2
    assert summary["deliveries"] > 0  # counted by the restarted broker: deliveries resumed
    assert summary["robots_lost"] == {}
    table = [ln.split(",") for ln in (out / "generations.csv").read_text().splitlines()[1:]]
    assert max(int(r[3]) for r in table) > 4000  # robots kept finishing generations
    assert not processes_mentioning(str(out))


def test_a_users_zenoh_config_is_passed_to_every_session(tmp_path):
    conf = tmp_path / "zenoh.json5"
    conf.write_text('{ scouting: { multicast: { enabled: false }, gossip: { enabled: false } },'
                    ' transport: { unicast: { max_links: 1 } } }')
    summary = run_distributed(small(steps=300, robots=4, per_process=2), tmp_path / "run",
                              zenoh_config=conf)
    assert summary["ok"] and summary["ticks"] == 300
    logs = (tmp_path / "run" / "logs" / "world.log").read_text()
    assert "Traceback" not in logs
    commands = (tmp_path / "run" / "logs" / "commands.txt").read_text().splitlines()
    assert len(commands) == 4  # world, recorder, 2 robot processes
    assert all(f"--zenoh-config {conf}" in c for c in commands)
    bad = subprocess.run([sys.executable, "-m", "swarmevo", "run", "--zenoh-config",
                          str(tmp_path / "missing.json5"), "--out", str(tmp_path / "x")],
                         capture_output=True, text=True, cwd=tmp_path)
    assert bad.returncode == 2 and "--zenoh-config" in bad.stderr
    assert not (tmp_path / "x").exists()


def test_restart_robots_gives_a_new_incarnation(tmp_path):
    proc, out = launch_cli(tmp_path, "--restart-robots")
    try:
        wait_for(lambda: rows(out) >= 3, 120, "the first generations")
        kill_one(str(out), "--ids 3-3")
        _, stderr = proc.communicate(timeout=180)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["restarts"] == {"robots-3-3": 1}
    lost, back = summary["robots_lost"]["3"], summary["robots_rejoined"]["3"]
    assert 0 < lost <= back < 4000
    lines = (out / "generations.csv").read_text().splitlines()
    assert lines[0] == ",".join((*GENERATION_COLUMNS, "incarnation"))
    table = [dict(zip(lines[0].split(","), map(float, ln.split(",")), strict=True))
             for ln in lines[1:]]
    reborn = [r for r in table if r["robot"] == 3 and r["incarnation"] == 1]
    assert reborn and reborn[0]["generation"] == 0 and reborn[0]["start_tick"] >= back
    assert all(r["incarnation"] == 0 for r in table if r["robot"] != 3)
