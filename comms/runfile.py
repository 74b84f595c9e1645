"""What every node needs from the command line and the run's config.toml: the run file read
through the one validator (shared/config.py config_from_dict), and node start-up (node_parser,
join)."""

import argparse
import json
import re
import signal
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from swarmevo.shared.config import config_from_dict
from swarmevo.shared.runconfig import SECTION_NAMES, ConfigError, RunConfig, load_toml

REFUSED_RETRY_S = 2.0
"""How long a client retries a router that is up but refuses the session: a restarted node
takes its credential's session id (comms/access.session_id), which the router refuses until it
has seen the previous session's connection close (measured: up to 25 ms after a SIGKILL)."""


class NodeParser(argparse.ArgumentParser):
    """A node's flags; a missing or bad flag is one line on stderr and exit status 2 (argparse
    would print the usage first: --help has it)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message}\n")


def node_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """The flags every node takes (docs/protocol.md §1); a node adds its own."""
    p = NodeParser(prog=prog, description=description)
    p.add_argument("--config", type=Path, required=True, help="the run's resolved config.toml")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh router endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--run-id", required=True, help="the run's id: every key is under swarmevo/<id>/")
    p.add_argument("--zenoh-config", type=Path,
                   help="a zenoh JSON5 config file to start from instead of the built-in settings "
                        "(TLS, buffers, scouting); mode, endpoints and credentials are set over it")
    p.add_argument("--credentials", type=Path, metavar="FILE",
                   help="zenoh user/password login, lines user:password (comms/access.py): a "
                        "client's own line; for the router (--listen) every node's, from whose "
                        "usernames it derives each node's access control")
    p.add_argument("--secret-file", type=Path,
                   help="message tags (run.message_tags): the run secret, or this process's "
                        "robot keys (comms/auth.py)")
    return p


def load(path: Path) -> dict[str, Any]:
    """Every section of the run file by name, validated as `swarmevo run` validates it
    (config_from_dict: every section and key, run.selection against the registry); ConfigError
    naming the key otherwise."""
    config = config_from_dict(load_toml(path))
    return {name: getattr(config, name) for name in SECTION_NAMES}


def join(parser: argparse.ArgumentParser, args: argparse.Namespace, listen: list[str] = (),
         bounded_output: bool = False, check: Callable[[dict[str, Any]], None] | None = None
         ) -> tuple[dict[str, Any], Any, Any]:
    """What every node does first: SIGTERM -> SystemExit, validate the whole run file (`load`),
    the credential and secret files and the endpoints, then open the session (a client of the
    run's router, or the router itself when `listen` is given; bounded_output as in
    session.open_session). check(config) may raise ValueError for the node's own flags. Bad
    input exits 2, an unreachable or refusing router (or an endpoint that cannot be listened
    on) exits 1, each with one line naming it. Returns (config sections, protocol.KeyExprs,
    zenoh session); close the session in `finally`."""
    import zenoh
    from swarmevo.comms import auth
    from swarmevo.comms.session import config as zenoh_config
    from swarmevo.comms.session import open_session
    from swarmevo.shared.protocol import KeyExprs

    def fail(code: int, message: str) -> NoReturn:
        parser.exit(code, f"{parser.prog}: {message}\n")

    exit_on_sigterm()
    try:
        config = load(args.config)
    except ConfigError as e:
        fail(2, str(e))
    try:
        keys = KeyExprs(args.run_id)
    except ValueError as e:
        fail(2, f"--run-id: {e}")
    try:
        security = _security(args.credentials, keys, config["run"], bool(listen))
    except ValueError as e:
        fail(2, f"--credentials: {e}")
    try:
        auth.MacKeys.load(args.secret_file)
    except ValueError as e:
        fail(2, f"--secret-file: {e}")
    if check is not None:
        try:
            check(config)
        except ValueError as e:
            fail(2, str(e))
    base = None
    if args.zenoh_config is not None:
        try:
            base = zenoh.Config.from_file(str(args.zenoh_config))
        except zenoh.ZError as e:
            fail(2, f"--zenoh-config: {args.zenoh_config}: {_zenoh_text(e)}")
    try:
        zenoh_config("router" if listen else "client", args.connect, listen, args.zenoh_config,
                     **security)
    except zenoh.ZError as e:
        fail(2, f"{'--listen' if listen else '--connect'}: {_zenoh_text(e)}")
    if listen:
        endpoints = list(listen)
    else:
        endpoints = list(args.connect) or _endpoints(base, "connect/endpoints")
        if not endpoints:
            alt = " (or --listen, to be the router)" if hasattr(args, "listen") else ""
            where = f"; --zenoh-config {args.zenoh_config} names no connect endpoint" if base else ""
            fail(2, f"--connect: required{alt}: the run's zenoh router, e.g. tcp/127.0.0.1:7447"
                    f"{where}")
    retry_until = time.monotonic() + REFUSED_RETRY_S
    while True:
        try:
            session = open_session("router" if listen else "client", args.connect, listen,
                                   config_file=args.zenoh_config, bounded_output=bounded_output,
                                   **security)
            break
        except zenoh.ZError as e:
            if listen:
                fail(1, f"cannot listen on {', '.join(endpoints)}: {_zenoh_text(e)}")
            if time.monotonic() > retry_until or not any(_listening(e) for e in endpoints):
                fail(1, _not_joined(endpoints, args.credentials))
            time.sleep(0.05)
    return config, keys, session


def _zenoh_text(e: Exception) -> str:
    """A zenoh error's message without the Rust source locations it carries."""
    text = str(e)
    inner = re.search(r'msg: "(.*?)"', text)
    if inner:
        text = inner.group(1)
    return re.sub(r"\s+at \S+\.rs:\d+\.?", "", text).strip()


def _endpoints(conf: Any, key: str) -> list[str]:
    """The endpoints a zenoh Config lists at key (a list, or lists by role)."""
    if conf is None:
        return []
    found = json.loads(conf.get_json(key) or "[]")
    if isinstance(found, dict):
        return [e for v in found.values() for e in (v if isinstance(v, list) else [v])]
    return list(found) if isinstance(found, list) else []


def _listening(endpoint: str) -> bool | None:
    """Whether something accepts a TCP connection at a tcp/ or tls/ endpoint; None for another
    protocol (not probed)."""
    proto, _, address = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        return None
    host, _, port = re.split(r"[?#]", address, maxsplit=1)[0].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=2.0):
            return True
    except (OSError, ValueError):
        return False


def _not_joined(endpoints: list[str], credentials: Path | None) -> str:
    """Why a client session did not open. zenoh 1.10 raises the same error ("Unable to connect
    to any of [...]") whether nothing listens at the endpoint or the router there refused the
    login, so a TCP connection to the endpoint tells the two apart."""
    where = ", ".join(endpoints)
    probed = [_listening(e) for e in endpoints]
    up = [e for e, ok in zip(endpoints, probed, strict=True) if ok]
    if up:
        why = f"it did not accept the credential in {credentials} (--credentials), or another " \
              "live session holds it (one session per credential)" if credentials \
            else "it asks for a credential (--credentials) or its transport settings differ"
        return f"the zenoh router at {', '.join(up)} refused the session: {why}"
    if all(ok is False for ok in probed):
        return f"cannot reach the zenoh router at {where}: nothing accepts a connection there"
    login = f", or it refused the credential in {credentials}" if credentials else \
        ", or it refused the session"
    return f"cannot reach the zenoh router at {where}{login}"


def _security(path: Path | None, keys: Any, run: RunConfig, router: bool) -> dict[str, Any]:
    """open_session's security arguments for a credential file (comms/access.py): a client logs
    in with its one line; the router lets in every line's user, each with its role's access."""
    from swarmevo.comms import access

    if path is None:
        return {}
    credentials = access.read_credentials(path)
    if not router:
        if len(credentials) != 1:
            raise ValueError(f"{path}: a client's file holds one user:password line, not "
                             f"{len(credentials)}")
        return {"credential": credentials[0]}
    return {"users": path.resolve(), "access_control": access.access_control(
        keys, credentials, run.robots, broker_in_world=run.broker_in == "world", record=run.record)}


def exit_on_sigterm() -> None:
    """Turn SIGTERM into SystemExit so `finally` blocks close the zenoh session."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
