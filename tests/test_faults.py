"""Faults survived by the nodes themselves (no launcher in between): real processes, loopback."""

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

from swarmevo.analysis.rundir import GENERATION_COLUMNS
from swarmevo.comms import access
from swarmevo.comms.session import free_port, open_session
from swarmevo.shared import protocol as P

from swarmevo.config import config_from_dict
from tests.helpers import listening, wait_for


def node(module, conf, endpoint, run_id, log, *extra, listen=False):
    where = ["--listen", endpoint] if listen else ["--connect", endpoint]
    return subprocess.Popen([sys.executable, "-m", module, "--config", str(conf), "--run-id",
                             run_id, *where, *extra], stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def test_world_killed_every_other_node_exits_cleanly(tmp_path):
    cfg = config_from_dict({"run": {"robots": 4, "steps": 100_000, "broker_in": "separate",
                                    "record": False},
                            "world": {"width": 400.0, "height": 300.0, "food": 20},
                            "robot": {"evaluation_ticks": 100, "evaluation_jitter": 10,
                                      "listening_ticks": 10}})
    conf = tmp_path / "config.toml"
    conf.write_text(cfg.to_toml())
    endpoint, run_id = f"tcp/127.0.0.1:{free_port()}", "faults"
    log = open(tmp_path / "log.txt", "wb")
    procs = []
    try:
        world = node("swarmevo.world", conf, endpoint, run_id, log, listen=True)
        procs.append(world)
        wait_for(lambda: listening(endpoint), 60, "the world's router")
        others = [node("swarmevo.analysis.live.recorder", conf, endpoint, run_id, log, "--out",
                       str(tmp_path / "run")),
                  node("swarmevo.comms.broker_node", conf, endpoint, run_id, log),
                  node("swarmevo.robot", conf, endpoint, run_id, log, "--ids", "0-1"),
                  node("swarmevo.robot", conf, endpoint, run_id, log, "--ids", "2-3")]
        procs += others
        csv = tmp_path / "run" / "generations.csv"
        wait_for(lambda: csv.exists() and csv.read_text().count("\n") > 4, 60,
                 "the first generations")
        assert all(p.poll() is None for p in procs)
        os.kill(world.pid, signal.SIGKILL)
        wait_for(lambda: all(p.poll() is not None for p in others), 15,
                 "robots, broker and recorder to notice the world is gone")
        codes = [p.returncode for p in others]
        assert codes[1:] == [0, 0, 0], codes
        assert codes[0] == 1  # the recorder: records incomplete
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
        log.close()
    lines = (tmp_path / "run" / "generations.csv").read_text().splitlines()
    assert lines[0].startswith("robot,") and all(ln.count(",") == len(GENERATION_COLUMNS) - 1 for ln in lines)
    # the recorder leaves its account for a launcher; the run is not finished: no summary.json
    records = json.loads((tmp_path / "run" / "records.json").read_text())
    assert records["records_complete"] is False and records["generation_rows"] == len(lines) - 1
    assert not (tmp_path / "run" / "summary.json").exists()



def test_a_node_whose_router_is_unreachable_exits_naming_the_endpoint(tmp_path):
    conf = tmp_path / "config.toml"
    conf.write_text(config_from_dict({"run": {"robots": 2}}).to_toml())
    nowhere = f"tcp/127.0.0.1:{free_port()}"
    for module, extra in (("swarmevo.robot", ["--ids", "0-1"]), ("swarmevo.comms.broker_node", []),
                          ("swarmevo.analysis.live.recorder", ["--out", str(tmp_path / "run")])):
        r = subprocess.run([sys.executable, "-m", module, "--config", str(conf), "--run-id", "x",
                            "--connect", nowhere, *extra], capture_output=True, text=True,
                           timeout=120)
        assert (r.returncode, r.stdout, r.stderr) == (
            1, "", f"python -m {module}: cannot reach the zenoh router at {nowhere}: nothing "
                   "accepts a connection there\n")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        busy = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        r = subprocess.run([sys.executable, "-m", "swarmevo.world", "--config", str(conf), "--run-id", "x",
                            "--listen", busy], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and r.stderr.startswith(f"python -m swarmevo.world: cannot listen on {busy}")
    assert r.stderr.count("\n") == 1


def test_a_credential_that_is_bad_or_refused_exits_naming_it(tmp_path):
    conf = tmp_path / "config.toml"
    conf.write_text(config_from_dict({"run": {"robots": 2}}).to_toml())
    keys = P.KeyExprs("x")
    robots = access.new_credential("robots-0-1")
    users = access.write_credentials(tmp_path / "users.txt", [robots])
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session("router", listen=[endpoint], users=users,
                          access_control=access.access_control(keys, [robots], 2))
    try:
        def robot(credentials: Path) -> subprocess.CompletedProcess:
            return subprocess.run([sys.executable, "-m", "swarmevo.robot", "--config", str(conf),
                                   "--run-id", "x", "--connect", endpoint, "--ids", "0-1",
                                   "--credentials", str(credentials)],
                                  capture_output=True, text=True, timeout=120)

        (tmp_path / "bad.txt").write_text("robots-0-1 no colon\n")
        r = robot(tmp_path / "bad.txt")
        assert r.returncode == 2 and r.stderr.startswith("python -m swarmevo.robot: --credentials: ")
        wrong = access.write_credentials(tmp_path / "wrong.txt",
                                         [access.Credential("robots-0-1", "guess")])
        r = robot(wrong)
        assert (r.returncode, r.stderr) == (  # refused, not unreachable: the port answers
            1, f"python -m swarmevo.robot: the zenoh router at {endpoint} refused the session: it did not "
               f"accept the credential in {wrong} (--credentials), or another live session holds "
                   "it (one session per credential)\n")
    finally:
        router.close()
    (tmp_path / "strangers.txt").write_text("admin:secret\n")
    r = subprocess.run([sys.executable, "-m", "swarmevo.world", "--config", str(conf), "--run-id", "x",
                        "--listen", f"tcp/127.0.0.1:{free_port()}", "--credentials",
                        str(tmp_path / "strangers.txt")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "--credentials: user 'admin' is no role of this run" in r.stderr
