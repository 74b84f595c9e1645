"""Per-message tags: who made a message, checked end to end (optional: run.message_tags).

zenoh's access control in the run's router (comms/access.py) already lets no session put on
another robot's keys; these tags are for a run whose messages may reach it through routers it
does not control (docs/protocol.md §1.5).

Every message a robot publishes (ACT, BROADCAST, TELEMETRY), and the world's STATE (tagged with
world key = BLAKE2b(b"world", key=run secret, digest_size=32)), carries, as its zenoh attachment, a
16-byte keyed BLAKE2b MAC of the payload, BLAKE2b(payload, key=robot key, digest_size=16), with
robot key = BLAKE2b(b"robot/<id>", key=run secret, digest_size=32). Keyed BLAKE2b is a MAC in one
pass, about half the cost of HMAC-SHA256 (0.8 vs 1.8 us here), on a robot's every message.
The launcher makes the run secret, gives it to the world, the broker and the recorder, and gives
each robot process only the keys of the robots it hosts (a 0600 file named by --secret-file).
A message on robot/<id>/... from any other session (no tag, or a wrong one) is rejected and
counted as foreign. Without --secret-file a node neither signs nor checks.
"""

import hashlib
import hmac
import json
import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any

TAG_BYTES = 16


def new_secret() -> bytes:
    return secrets.token_bytes(32)


def robot_key(run_secret: bytes, robot: int) -> bytes:
    return hashlib.blake2b(f"robot/{robot}".encode(), key=run_secret, digest_size=32).digest()


def world_key(run_secret: bytes) -> bytes:
    """The key of the world's STATE tags: known to the world, the broker and the recorder."""
    return hashlib.blake2b(b"world", key=run_secret, digest_size=32).digest()


def sign(key: bytes, payload: bytes) -> bytes:
    return hashlib.blake2b(payload, key=key, digest_size=TAG_BYTES).digest()


def verify(key: bytes, payload: bytes, tag: bytes) -> bool:
    return hmac.compare_digest(sign(key, payload), tag)


def put(publisher: Any, payload: bytes, key: bytes | None) -> None:
    """Publish payload, tagged with key when the run authenticates (key not None)."""
    if key is None:
        publisher.put(payload)
    else:
        publisher.put(payload, attachment=sign(key, payload))


def checker(key: bytes) -> Callable[[str, bytes, bytes | None], bool]:
    """check(zenoh key, payload, tag or None) for messages of one signer (Mailbox.subscribe)."""
    return lambda _key, payload, tag: tag is not None and verify(key, payload, tag)


def write_secret_file(path: Path, *, run_secret: bytes | None = None,
                      robots: dict[int, bytes] | None = None) -> Path:
    """A file only its owner can read: the run secret, or the keys of some robots."""
    body = {"run": run_secret.hex()} if run_secret is not None else \
        {"robots": {str(i): k.hex() for i, k in (robots or {}).items()}}
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump(body, f)
    return Path(path)


class MacKeys:
    """The robot keys a node knows: all of them (from the run secret) or its own robots'."""

    def __init__(self, run_secret: bytes | None = None,
                 robots: dict[int, bytes] | None = None) -> None:
        self._run = run_secret
        self._robots = dict(robots or {})

    @staticmethod
    def load(path: Path | None) -> "MacKeys | None":
        """The keys of a file of write_secret_file, or None for no file; ValueError naming the
        path if it cannot be read or holds no keys."""
        if path is None:
            return None
        try:
            body = json.loads(Path(path).read_text(encoding="utf-8"))
        except OSError as e:
            raise ValueError(f"cannot read {path}: {e.strerror or e}") from None
        except ValueError:  # not UTF-8, or not JSON
            body = None
        try:
            if "run" in body:
                return MacKeys(run_secret=bytes.fromhex(body["run"]))
            return MacKeys(robots={int(i): bytes.fromhex(k) for i, k in body["robots"].items()})
        except (TypeError, KeyError, ValueError, AttributeError):
            raise ValueError(f"{path}: expected the JSON of a secret file, {{\"run\": hex}} or "
                             "{\"robots\": {id: hex}}") from None

    def world(self) -> bytes:
        """The world's key (a node holding the run secret only)."""
        if self._run is None:
            raise KeyError("no run secret: only robot keys")
        return world_key(self._run)

    def __call__(self, robot: int) -> bytes:
        key = self._robots.get(robot)
        if key is None:
            if self._run is None:
                raise KeyError(f"no key for robot {robot}")
            key = self._robots[robot] = robot_key(self._run, robot)
        return key
