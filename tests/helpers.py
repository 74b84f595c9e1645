"""What the end-to-end tests share: condition waits and looking at real processes."""

import os
import signal
import socket
import time
from collections.abc import Callable
from pathlib import Path

from comms import access
from comms import protocol as P
from comms.generation import GenerationRecord


def wait_for(condition: Callable[[], object], timeout: float, what: str) -> object:
    """Poll `condition` until it returns something true (returned); fail after `timeout`
    seconds naming `what`."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if value := condition():
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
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


def robot_credential(out: Path, ids: str) -> access.Credential:
    """The credential of the robot process --ids `ids` of the run writing `out`, from its
    command line (a test playing a robot process that went rogue)."""
    def path() -> str | None:
        for pid in processes_mentioning(str(out)):
            args = cmdline(pid)
            if "--ids" in args and args[args.index("--ids") + 1] == ids:
                return args[args.index("--credentials") + 1]
        return None
    return access.read_credentials(Path(wait_for(path, 60, f"robots {ids}")))[0]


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
