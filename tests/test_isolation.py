"""Isolation and exposure: two runs at once never exchange a message; routers listen on loopback
only; multicast scouting is off by default."""

import json
import socket
import subprocess
import sys
import threading
from pathlib import Path

from swarmevo.comms.session import config as zenoh_config
from swarmevo.comms.session import open_session

from swarmevo.config import config_from_dict
from tests.helpers import cmdline, processes_mentioning, wait_for


def router_of(out: Path) -> tuple[str, str] | None:
    """(listen endpoint, run id) of the run writing `out`, once its router accepts connections."""
    for pid in processes_mentioning(str(out)):
        args = cmdline(pid)
        if "--listen" in args and "--run-id" in args:
            endpoint = args[args.index("--listen") + 1]
            host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
            try:
                with socket.create_connection((host, int(port)), timeout=0.2):
                    return endpoint, args[args.index("--run-id") + 1]
            except OSError:
                return None
    return None


def listening_addresses(port: int) -> set[str]:
    """Local addresses of TCP sockets in LISTEN state on `port` (IPv4 and IPv6)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            local, state = row.split()[1], row.split()[3]
            addr, hexport = local.split(":")
            if state == "0A" and int(hexport, 16) == port:
                found.add(addr)
    return found


def test_default_session_config_has_no_multicast_scouting() -> None:
    conf = zenoh_config("client", ["tcp/127.0.0.1:1"])
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False
    assert json.loads(conf.get_json("listen/endpoints")) == []


def test_two_runs_at_once_never_cross(tmp_path: Path) -> None:
    cfg = config_from_dict({
        # access control off: it would deny the sniffing sessions below their swarmevo/**
        # subscription (tests/test_access.py covers it)
        "run": {"robots": 3, "steps": 2500, "seed": 9, "robots_per_process": 3, "record": False,
                "authenticate": False},
        "world": {"width": 500.0, "height": 400.0, "food": 40},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40},
    })
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    outs = [tmp_path / "a", tmp_path / "b"]
    procs = [subprocess.Popen([sys.executable, "-m", "swarmevo", "run", "--mode", "distributed",
                               "--config", str(conf), "--out", str(o), "--quiet"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for o in outs]
    seen: list[list[str]] = [[], []]
    sessions = []
    try:
        routers = [wait_for(lambda o=o: router_of(o), 60, f"the router of {o.name}") for o in outs]
        assert routers[0][1] != routers[1][1] and routers[0][0] != routers[1][0]
        lock = threading.Lock()
        for k, (endpoint, _) in enumerate(routers):
            port = int(endpoint.rsplit(":", 1)[1])
            assert listening_addresses(port) == {"0100007F"}  # 127.0.0.1 only
            s = open_session("client", [endpoint])
            sessions.append(s)

            def on_sample(sample, k=k) -> None:
                with lock:
                    seen[k].append(str(sample.key_expr))

            s.declare_subscriber("swarmevo/**", on_sample)
        results = [p.communicate(timeout=180) for p in procs]
    finally:
        for s in sessions:
            s.close()
        for p in procs:
            p.kill()
    for p, (_, err) in zip(procs, results, strict=True):
        assert p.returncode == 0, err
    for k, (_, run_id) in enumerate(routers):
        assert len(seen[k]) > 1000  # the subscriber really saw this run's traffic
        foreign = [key for key in seen[k] if not key.startswith(f"swarmevo/{run_id}/")]
        assert foreign == []
        summary = json.loads((outs[k] / "summary.json").read_text())
        assert summary["ok"] and summary["malformed"] == 0 and summary["foreign"] == 0
