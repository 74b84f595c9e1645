"""Robots on another host: robot processes in their own network namespace, joined to the run's
router in the root namespace over a veth pair (the project's own test hosts, 10.213.7.0/24).
Skipped, with the reason, where network namespaces cannot be made."""

import json
import os
import subprocess
import sys

import pytest
from swarmevo.comms import access
from swarmevo.comms.session import free_port

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from tests.helpers import listening, stop_processes, wait_for

HOST, GUEST = "10.213.7.1", "10.213.7.2"


def sh(*cmd: str) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True)


@pytest.fixture
def guest_host():
    tag = str(os.getpid() % 100000)
    ns, host_if, guest_if = f"swe{tag}", f"vh{tag}", f"vg{tag}"
    made = sh("ip", "netns", "add", ns)
    if made.returncode != 0:
        pytest.skip(f"cannot make a network namespace here: {made.stderr.strip()}")
    try:
        steps = [("ip", "link", "add", host_if, "type", "veth", "peer", "name", guest_if),
                 ("ip", "link", "set", guest_if, "netns", ns),
                 ("ip", "addr", "add", f"{HOST}/24", "dev", host_if),
                 ("ip", "link", "set", host_if, "up"),
                 ("ip", "netns", "exec", ns, "ip", "addr", "add", f"{GUEST}/24", "dev", guest_if),
                 ("ip", "netns", "exec", ns, "ip", "link", "set", guest_if, "up"),
                 ("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")]
        for cmd in steps:
            r = sh(*cmd)
            if r.returncode != 0:
                pytest.skip(f"cannot wire the test host ({' '.join(cmd)}): {r.stderr.strip()}")
        yield ns
    finally:
        sh("ip", "link", "del", host_if)
        sh("ip", "netns", "del", ns)






def test_robots_in_another_network_namespace_join_the_run(tmp_path, guest_host):
    cfg = config_from_dict({
        "run": {"mode": "distributed", "robots": 4, "steps": 800, "seed": 9, "record": False},
        "world": {"width": 400.0, "height": 300.0, "food": 20},
        "robot": {"evaluation_ticks": 100, "evaluation_jitter": 20, "listening_ticks": 20}})
    conf = tmp_path / "config.toml"
    conf.write_text(cfg.to_toml())
    endpoint, run_id = f"tcp/{HOST}:{free_port(HOST)}", "multihost"
    common = ["--config", str(conf), "--run-id", run_id]
    # the credentials of docs/protocol.md §1.3: the router's file of them all, one file a node
    creds = {u: access.new_credential(u) for u in ("recorder", "robots-0-1", "robots-2-3")}
    users = access.write_credentials(tmp_path / "users.txt", creds.values())

    def login(user: str) -> list[str]:
        return ["--credentials", str(access.write_credentials(tmp_path / f"{user}.txt",
                                                              [creds[user]]))]
    log = open(tmp_path / "log.txt", "wb")
    out = tmp_path / "run"

    def start(cmd):
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    procs = [start([sys.executable, "-m", "swarmevo.host_world", *common, "--listen", endpoint,
                    "--credentials", str(users)])]
    try:
        wait_for(lambda: listening(endpoint), 60, "the world's router")
        procs.append(start([sys.executable, "-m", "swarmevo.analysis.live.recorder", *common, "--connect",
                            endpoint, "--out", str(out), "--write-summary", *login("recorder")]))
        for ids in ("0-1", "2-3"):
            procs.append(start(["ip", "netns", "exec", guest_host, sys.executable, "-m", "swarmevo.robot",
                                *common, "--connect", endpoint, "--ids", ids,
                                *login(f"robots-{ids}")]))
        wait_for(lambda: procs[1].poll() is not None, 120, "the recorder to finish")
        assert procs[1].returncode == 0, (tmp_path / "log.txt").read_text()[-2000:]
    finally:
        stop_processes(procs)
        log.close()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["records_complete"] and summary["late"] == 0
    inline = run_inline(cfg.replace("run", mode="inline"), tmp_path / "inline")
    assert (out / "generations.csv").read_bytes() == \
        (tmp_path / "inline" / "generations.csv").read_bytes()
    assert summary["deliveries"] == inline["deliveries"] > 0
