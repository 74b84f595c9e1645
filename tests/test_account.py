"""The recorder's account is complete or says it is not (issue 23): a robot process stopped
(SIGSTOP) before END and resumed (SIGCONT) after it, on real processes over loopback."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from swarmevo.analysis.live.recorder import STATS_WAIT_S
from swarmevo.comms.session import open_session
from swarmevo.shared import protocol as P

from tests.helpers import cmdline, processes_mentioning, wait_for
from tests.test_distributed import small

STEPS = 1500
STOP_AT = STEPS // 3  # the first PROGRESS (every 0.25 s) at or past this tick stops the robot


class Watch:
    """A test's own zenoh client of the run's router: the tick of the last PROGRESS, and when
    END came."""

    def __init__(self, endpoint: str, run_id: str) -> None:
        keys = P.KeyExprs(run_id)
        self.tick, self.end_at = -1, None
        self.ended = threading.Event()
        self.session = open_session("client", [endpoint])
        self.session.declare_subscriber(keys.progress, self._progress)
        self.session.declare_subscriber(keys.end, self._end)

    def _progress(self, sample) -> None:
        self.tick = P.decode_progress(sample.payload.to_bytes())[1]["tick"]

    def _end(self, sample) -> None:
        self.end_at = time.monotonic()
        self.ended.set()


def launched(out: Path) -> tuple[str, str] | None:
    """(endpoint, run id) from the launcher's logs/commands.txt, once the robots are started."""
    try:
        lines = (out / "logs" / "commands.txt").read_text().splitlines()
    except FileNotFoundError:
        return None
    robots = [ln.split() for ln in lines if " -m swarmevo.robot " in ln]
    if len(robots) < 4:
        return None
    return robots[-1][robots[-1].index("--connect") + 1], robots[-1][robots[-1].index("--run-id") + 1]


def robot_pid(out: Path, ids: str) -> int | None:
    for pid in processes_mentioning(str(out)):
        args = cmdline(pid)
        if "--ids" in args and args[args.index("--ids") + 1] == ids:
            return pid
    return None


def run_with_a_stopped_robot(tmp_path: Path, resume_after_end_s: float
                             ) -> tuple[subprocess.CompletedProcess, dict, float]:
    """A lockstep run of 4 robot processes whose robot 3 is stopped near the end and resumed
    `resume_after_end_s` after END. The router is in the launcher, so it outlives the world.
    (launcher's exit, its summary.json or failure.json, seconds from END to that file.)"""
    out = tmp_path / "run"
    cfg = small(steps=STEPS, robots=4, router_in="launcher", authenticate=False, deadline_s=0.002)
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    proc = subprocess.Popen([sys.executable, "-m", "swarmevo", "run", "--mode", "distributed",
                             "--out", str(out), "--quiet", "--config", str(conf)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    watch = pid = None
    try:
        endpoint, run_id = wait_for(lambda: launched(out), 60, "the robot processes to start")
        pid = wait_for(lambda: robot_pid(out, "3-3"), 60, "robot process 3-3")
        watch = Watch(endpoint, run_id)
        wait_for(lambda: watch.tick >= STOP_AT or watch.ended.is_set(), 120, f"tick {STOP_AT}")
        assert not watch.ended.is_set(), f"the run ended first (last progress: tick {watch.tick})"
        os.kill(pid, signal.SIGSTOP)
        assert watch.ended.wait(60), "no END"
        wait_for(lambda: time.monotonic() >= watch.end_at + resume_after_end_s,
                 resume_after_end_s + 1, "the time to resume the robot")
        try:
            os.kill(pid, signal.SIGCONT)
        except ProcessLookupError:
            pass  # the launcher stopped it already
        stdout, stderr = proc.communicate(timeout=60)
        done = time.monotonic()
    finally:
        if pid is not None:
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        proc.kill()
        if watch is not None:
            watch.session.close()
    name = "summary.json" if (out / "summary.json").exists() else "failure.json"
    return (subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr),
            json.loads((out / name).read_text()), done - watch.end_at)


def test_a_robot_whose_stats_comes_3_s_after_end_is_in_the_account(tmp_path):
    result, summary, after_end = run_with_a_stopped_robot(tmp_path, 3.0)
    assert result.returncode == 0, result.stderr
    assert summary["ok"] and summary["records_complete"] and summary["account_complete"]
    assert summary["missing_stats"] == [] and summary["unbalanced"] == {}
    assert "robots/3-3" in summary["stats_from"] and summary["late"] > 0
    assert {"sense", "telemetry", "state"} <= set(summary["balance_checked"])
    assert summary["messages"]["sense"]["sent"] == summary["messages"]["sense"]["received"]
    assert 3.0 <= after_end < 3.0 + STATS_WAIT_S


def test_a_robot_held_past_the_limit_leaves_the_run_incomplete(tmp_path):
    result, summary, after_end = run_with_a_stopped_robot(tmp_path, STATS_WAIT_S + 3.0)
    assert result.returncode == 1
    assert not summary["ok"] and summary["records_complete"]
    assert not summary["account_complete"] and summary["missing_stats"] == ["robots/3-3"]
    assert summary["unbalanced"]["sense"]["received"] < summary["unbalanced"]["sense"]["sent"]
    assert "no STATS from robots/3-3" in summary["failure"]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "no STATS from robots/3-3" in lines[0], result.stderr
    assert after_end >= STATS_WAIT_S
