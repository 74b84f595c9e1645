"""Who may speak for a robot: every message a robot publishes (ACT, BROADCAST, TELEMETRY) carries,
as its zenoh attachment, the first 16 bytes of HMAC-SHA256(robot key, payload), where
robot key = HMAC-SHA256(run secret, b"robot/<id>"). The launcher makes the run secret, gives it
to the world, the broker and the recorder, and gives each robot process only the keys of the
robots it hosts (a 0600 file named by --secret-file). A message on robot/<id>/... from any other
session (no tag, or a wrong one) is rejected and counted as foreign. Without --secret-file a
node neither signs nor checks (a hand-started run on a trusted network).
"""

import hashlib
import hmac
import json
import os
import secrets
from pathlib import Path

TAG_BYTES = 16


def new_secret() -> bytes:
    return secrets.token_bytes(32)


def robot_key(run_secret: bytes, robot: int) -> bytes:
    return hmac.digest(run_secret, f"robot/{robot}".encode(), hashlib.sha256)


def sign(key: bytes, payload: bytes) -> bytes:
    return hmac.digest(key, payload, hashlib.sha256)[:TAG_BYTES]


def verify(key: bytes, payload: bytes, tag: bytes) -> bool:
    return hmac.compare_digest(sign(key, payload), tag)


def write_secret_file(path: Path, *, run_secret: bytes | None = None,
                      robots: dict[int, bytes] | None = None) -> Path:
    """A file only its owner can read: the run secret, or the keys of some robots."""
    body = {"run": run_secret.hex()} if run_secret is not None else \
        {"robots": {str(i): k.hex() for i, k in (robots or {}).items()}}
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump(body, f)
    return Path(path)


class Keys:
    """The robot keys a node knows: all of them (from the run secret) or its own robots'."""

    def __init__(self, run_secret: bytes | None = None,
                 robots: dict[int, bytes] | None = None) -> None:
        self._run = run_secret
        self._robots = dict(robots or {})

    @staticmethod
    def load(path: Path | None) -> "Keys | None":
        if path is None:
            return None
        body = json.loads(Path(path).read_text())
        if "run" in body:
            return Keys(run_secret=bytes.fromhex(body["run"]))
        return Keys(robots={int(i): bytes.fromhex(k) for i, k in body["robots"].items()})

    def __call__(self, robot: int) -> bytes:
        key = self._robots.get(robot)
        if key is None:
            if self._run is None:
                raise KeyError(f"no key for robot {robot}")
            key = self._robots[robot] = robot_key(self._run, robot)
        return key
