"""What the end-to-end tests share: condition waits and looking at real processes."""

import json
import os
import signal
import socket
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import zenoh
from swarmevo.comms import access
from swarmevo.comms.session import config as session_config
from swarmevo.shared import protocol as P
from swarmevo.shared.generation import GenerationRecord


def wait_for(condition: Callable[[], object], timeout: float, what: str) -> object:
    """Poll `condition` until it returns something true (returned); fail after `timeout`
    seconds naming `what`."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if value := condition():
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def stop_processes(procs: list[subprocess.Popen], grace: float = 10.0) -> None:
    """SIGTERM the process group of each process still running, SIGKILL any not gone after
    `grace` seconds."""
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(grace)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


def cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().removesuffix("\0").split("\0")
    except OSError:
        return []


def processes_mentioning(text: str) -> list[int]:
    """Pids (other than ours) whose command line contains `text`."""
    return [int(e.name) for e in Path("/proc").iterdir()
            if e.name.isdigit() and int(e.name) != os.getpid()
            and text in " ".join(cmdline(int(e.name)))]


def listening(endpoint: str) -> bool:
    """True when something accepts TCP connections at tcp/HOST:PORT."""
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    try:
        with socket.create_connection((host, int(port)), timeout=0.2):
            return True
    except OSError:
        return False


def run_router(out: Path) -> tuple[str, str]:
    """(run id, endpoint) of the launcher run writing `out`, once its world's router listens
    (from the world's line in logs/commands.txt)."""
    commands = out / "logs" / "commands.txt"
    wait_for(lambda: commands.exists() and commands.read_text().count("\n"), 60,
             "the world's command line")
    first = commands.read_text().split()
    run_id, endpoint = first[first.index("--run-id") + 1], first[first.index("--listen") + 1]
    wait_for(lambda: listening(endpoint), 60, "the world's router")
    return run_id, endpoint


def node_process(out: Path, module: str, ids: str | None = None) -> tuple[int, list[str]]:
    """(pid, command line) of the running node `python -m module` (the robot process --ids
    `ids`) of the run writing `out`."""
    def found() -> tuple[int, list[str]] | None:
        for pid in processes_mentioning(str(out)):
            args = cmdline(pid)
            if args[1:3] == ["-m", module] and (ids is None or (
                    "--ids" in args and args[args.index("--ids") + 1] == ids)):
                return pid, args
        return None
    return wait_for(found, 60, f"{module} {ids or ''}")


def connected(pid: int, endpoint: str) -> bool:
    """Whether process `pid` holds an established TCP connection to tcp/HOST:PORT (it has joined
    the router there)."""
    port = int(endpoint.rsplit(":", 1)[1])
    try:
        inodes = {os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")}
    except OSError:
        return False
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "01" and int(f[2].rsplit(":", 1)[1], 16) == port and \
                    f"socket:[{f[9]}]" in inodes:
                return True
    return False


def node_credential(out: Path, module: str, ids: str | None = None) -> access.Credential:
    """The credential of a running node of the run writing `out`, from its command line (a
    test playing a node that went rogue)."""
    _, args = node_process(out, module, ids)
    return access.read_credentials(Path(args[args.index("--credentials") + 1]))[0]


def twin(endpoint: str, credential: access.Credential, zid: str) -> zenoh.Session:
    """A session that logs in with `credential` under the session id `zid` (not its own)."""
    conf = session_config("client", [endpoint], credential=credential)
    conf.insert_json5("id", json.dumps(zid))
    return zenoh.open(conf)


def robot_credential(out: Path, ids: str) -> access.Credential:
    """The credential of the robot process --ids `ids` of the run writing `out`."""
    return node_credential(out, "robot", ids)


def kill_one(text: str, part: str, sig: int = signal.SIGKILL) -> int:
    """Send `sig` to the one process mentioning both `text` and `part`; its pid."""
    pids = [p for p in processes_mentioning(text) if part in " ".join(cmdline(p))]
    assert len(pids) == 1, f"{len(pids)} processes match {part!r}"
    os.kill(pids[0], sig)
    return pids[0]


def telemetry(robot: int, generation: int, start_tick: int, end_tick: int, fitness: float,
              parent: int, heard: int, chosen_rank: int, incarnation: int = 0) -> bytes:
    """A TELEMETRY payload with these fields, an empty pool and zero behaviour descriptors."""
    return P.Telemetry(GenerationRecord(robot, generation, start_tick, end_tick, fitness, parent,
                                        heard, chosen_rank, generation, *(0.0,) * 7),
                       incarnation).encode()
