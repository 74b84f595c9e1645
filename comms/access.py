"""Who may join a run's zenoh router, and what each node may say and hear there.

zenoh enforces both, in the router: user/password authentication (`transport/auth/usrpwd`)
refuses a session without a listed credential, and access control (`access_control`, default
deny) lets each authenticated user put, subscribe and declare liveliness only on its own keys.
A node's username names its role, so the router derives every permission from the usernames in
its credential file and the run's config: `world`, `broker`, `recorder`, `launcher`, and
`robots-<a>-<b>` for a robot process hosting robots a..b (a single robot: `robots-3-3`).

A credential file is zenoh's usrpwd dictionary format: one `user:password` line per credential,
ASCII. A client's file holds its own line; the router's holds every node's. Files are written
0600 (comms/access.write_credentials).

One live session per credential: a credential logs in under one zenoh session id, derived from
it (`session_id`), and the router's access control lets that user act only from that id. zenoh
refuses a session whose id is already connected, so a second session with a live node's
credential is refused if it takes the node's id, and can say and hear nothing if it takes
another (`unpinned`, which the router's host polls and counts: docs/protocol.md §1.3).
"""

import hashlib
import os
import re
import secrets
import sys
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmevo.shared.protocol import KeyExprs

ROLES = ("world", "broker", "recorder", "launcher")
"""The usernames of the nodes that are not robot processes."""

_ROBOTS_USER = re.compile(r"robots-(\d+)-(\d+)")
_USER_CHARS = re.compile(r"[A-Za-z0-9_.-]+")
_PASSWORD_CHARS = re.compile(r"[\x21-\x7e]+")


@dataclass(frozen=True)
class Credential:
    user: str
    password: str

    def line(self) -> str:
        return f"{self.user}:{self.password}"


def session_id(credential: Credential) -> str:
    """The zenoh session id (zid) a credential logs in under: "1" and the first 31 hex digits of
    SHA-256 of its `user:password` line (the leading "1": zenoh prints a zid without leading
    zeros, so every id prints as these 32 digits)."""
    return "1" + hashlib.sha256(credential.line().encode("ascii")).hexdigest()[:31]


def unpinned(session: Any, pinned: set[str]) -> set[str]:
    """The ids of the client sessions connected to a router (`session` is the router's own)
    that are not one of the `pinned` session ids: sessions that logged in with a run credential
    under another id, whose every message its access control denies."""
    me = str(session.info.zid())
    found = set()
    for reply in session.get(f"@/{me}/session/transport/unicast/*", timeout=1.0):
        if reply.ok is not None:
            zid = str(reply.ok.key_expr).rsplit("/", 1)[-1]
            if zid not in pinned:
                found.add(zid)
    return found


class SessionWatch:
    """In the router's host: polls `unpinned` every `every_s` seconds, from a daemon thread, and
    names each such session once on stderr; `seen` is every one found. A session that comes and
    goes between two polls is missed, but could not have said anything."""

    def __init__(self, session: Any, credentials: Iterable[Credential], every_s: float = 0.5
                 ) -> None:
        self.session, self.every_s = session, every_s
        self.pinned = {session_id(c) for c in credentials}
        self.seen: set[str] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="session-watch", daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.wait(self.every_s):
            try:
                found = unpinned(self.session, self.pinned)
            except Exception:  # the session is closing
                return
            for zid in sorted(found - self.seen):
                print(f"router: session {zid} logged in with a run credential under another "
                      "session id: its messages are denied (docs/protocol.md §1.3)",
                      file=sys.stderr, flush=True)
            self.seen |= found

    def stop(self) -> int:
        """Stop polling (one last poll first); the number of such sessions seen."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        try:
            self.seen |= unpinned(self.session, self.pinned)
        except Exception:
            pass
        return len(self.seen)


def robots_user(first: int, last: int) -> str:
    """The username of a robot process hosting robots first..last."""
    return f"robots-{first}-{last}"


def robot_ids(user: str) -> range | None:
    """The robots a `robots-<a>-<b>` user speaks for (None for any other name)."""
    m = _ROBOTS_USER.fullmatch(user)
    return range(int(m[1]), int(m[2]) + 1) if m else None


def new_credential(user: str) -> Credential:
    return Credential(user, secrets.token_hex(16))


def write_credentials(path: Path, credentials: Iterable[Credential]) -> Path:
    """A credential file only its owner can read (0600)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.writelines(c.line() + "\n" for c in credentials)
    return Path(path)


def read_credentials(path: Path) -> list[Credential]:
    """The credentials of a file; ValueError naming the line if one is not `user:password`."""
    try:
        text = Path(path).read_text(encoding="ascii")
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not ASCII text; expected lines user:password") from None
    found = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        user, sep, password = line.partition(":")
        if not (sep and _USER_CHARS.fullmatch(user) and _PASSWORD_CHARS.fullmatch(password)):
            raise ValueError(f"{path} line {n}: expected user:password (user of letters, digits, "
                             "_ . -; password of printable ASCII, no spaces)")
        found.append(Credential(user, password))
    if not found:
        raise ValueError(f"{path}: no user:password line")
    return found


def check_user(user: str, robots: int) -> None:
    """ValueError naming the user if it is no role of a run of `robots` robots."""
    ids = robot_ids(user)
    if user in ROLES or (ids is not None and len(ids) and ids.stop <= robots):
        return
    raise ValueError(f"user {user!r} is no role of this run; allowed: {', '.join(ROLES)}, "
                     f"robots-<a>-<b> with 0 <= a <= b <= {robots - 1}")


def permissions(keys: KeyExprs, user: str, robots: int, broker_in_world: bool = True,
                record: bool = True) -> dict[tuple[str, str], list[str]]:
    """{(zenoh ACL message, flow): key expressions} the router allows `user`.

    Every user may learn of every subscription in the run (egress declare_subscriber on the run's
    keys): a zenoh client puts only on keys it knows a subscriber for. Nothing else is allowed
    beyond what the node's role uses (docs/protocol.md §2)."""
    check_user(user, robots)
    allow: dict[tuple[str, str], list[str]] = {("declare_subscriber", "egress"): [f"{keys.root}/**"]}

    def add(message: str, flow: str, *exprs: str) -> None:
        allow.setdefault((message, flow), []).extend(exprs)

    def hears(*exprs: str, each: Iterable[str] = ()) -> None:
        """Subscribes to exprs and receives puts on them (or on the keys `each`, exact keys
        being faster for zenoh to match than a wildcard)."""
        add("declare_subscriber", "ingress", *exprs)
        add("put", "egress", *(list(each) or exprs))

    def watches(*exprs: str) -> None:
        add("declare_liveliness_subscriber", "ingress", *exprs)
        add("liveliness_token", "egress", *exprs)

    everyone = range(robots)
    ids = robot_ids(user)
    if ids is not None:
        first, last = ids[0], ids[-1]
        add("put", "ingress", *(k for r in ids for k in (keys.act(r), keys.broadcast(r),
                                                          keys.telemetry(r))),
            keys.bundle(first, last, "act"), keys.bundle(first, last, "broadcast"),
            keys.stats("robots", f"{first}-{last}"))
        add("declare_subscriber", "ingress", *(k for r in ids for k in (keys.sense(r),
                                                                          keys.inbox(r))),
            keys.bundle(first, last, "sense"), keys.end)
        add("put", "egress", *(k for r in ids for k in (keys.sense(r), keys.inbox(r))),
            keys.bundle(first, last, "sense"), keys.end)
        add("liveliness_token", "ingress", *(keys.alive("robot", r) for r in ids),
            keys.alive("robots", f"{first}-{last}"), keys.alive("bundle", f"{first}-{last}"))
        watches(keys.alive("world"))
    elif user == "world":
        add("put", "ingress", *(keys.sense(r) for r in everyone), keys.bundle("*", topic="sense"),
            keys.state, keys.end, keys.progress, keys.stats("world", "world"))
        hears(*(keys.act(r) for r in everyone))
        hears(keys.bundle("*", topic="act"))
        add("liveliness_token", "ingress", keys.alive("world"))
        watches(keys.alive("robot", "*"), keys.alive("bundle", "*"), keys.alive("recorder"),
                keys.alive("broker"))
        if broker_in_world:
            for (message, flow), exprs in permissions(keys, "broker", robots,
                                                      record=record).items():
                add(message, flow, *exprs)
    elif user == "broker":
        add("put", "ingress", *(keys.inbox(r) for r in everyone), keys.stats("broker", "broker"),
            *([keys.lost] if record else []))
        hears(keys.broadcast("*"), each=[keys.broadcast(r) for r in everyone])
        hears(keys.bundle("*", topic="broadcast"))
        hears(keys.state, keys.end)
        add("liveliness_token", "ingress", keys.alive("broker"))
        watches(keys.alive("world"))
    elif user == "recorder":
        hears(keys.telemetry("*"), each=[keys.telemetry(r) for r in everyone])
        hears(keys.state, keys.end, keys.stats_all)
        if record:
            hears(keys.inbox("*"), each=[keys.inbox(r) for r in everyone])
            hears(keys.lost)
        add("liveliness_token", "ingress", keys.alive("recorder"))
        watches(keys.alive("robots", "*"), keys.alive("world"))
    elif user == "launcher":
        hears(keys.progress)
    return allow


def access_control(keys: KeyExprs, credentials: Iterable[Credential], robots: int,
                   broker_in_world: bool = True, record: bool = True) -> dict[str, Any]:
    """zenoh's `access_control` section for a router whose clients hold `credentials`: default
    deny, one subject (the user, from its session id only) and one policy per credential, one
    rule per (message, flow) it is allowed."""
    rules, subjects, policies = [], [], []
    by_user: dict[str, Credential] = {}
    for c in credentials:
        by_user.setdefault(c.user, c)
    for u, (user, credential) in enumerate(by_user.items()):
        allowed = permissions(keys, user, robots, broker_in_world, record)
        ids = []
        for k, ((message, flow), exprs) in enumerate(allowed.items()):
            ids.append(f"u{u}r{k}")
            rules.append({"id": ids[-1], "messages": [message], "flows": [flow],
                          "permission": "allow", "key_exprs": list(dict.fromkeys(exprs))})
        subjects.append({"id": f"u{u}", "usernames": [user], "zids": [session_id(credential)]})
        policies.append({"id": f"p{u}", "subjects": [f"u{u}"], "rules": ids})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
