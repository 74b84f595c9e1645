"""What every node needs from the command line and the run's config.toml."""

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from comms.config import CommsConfig
from comms.runconfig import ConfigError, RunConfig, load_toml, sections_from_dict


def node_parser(prog: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=description)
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


def load(path: Path, **sections: type) -> dict[str, Any]:
    """The run file's sections a node reads, validated as the CLI validates them: [run] and
    [comms] always, plus `sections` (name=dataclass); ConfigError naming the key otherwise."""
    return sections_from_dict(load_toml(path),
                              {"run": RunConfig, "comms": CommsConfig, **sections})


def join(parser: argparse.ArgumentParser, args: argparse.Namespace, listen: list[str] = (),
         bounded_output: bool = False, **sections: type) -> tuple[dict[str, Any], Any, Any]:
    """What every node does first: SIGTERM -> SystemExit, read the config (`load`), open the
    session (a client of the run's router, or the router itself when `listen` is given;
    bounded_output as in session.open_session). A bad config value exits 2, an unreachable
    router (or an endpoint that cannot be listened on) exits 1, each with one line naming it.
    Returns (config sections, protocol.KeyExprs, zenoh session); close the session in `finally`."""
    import zenoh

    from comms.protocol import KeyExprs
    from comms.session import open_session

    exit_on_sigterm()
    try:
        config = load(args.config, **sections)
        keys = KeyExprs(args.run_id)
    except ConfigError as e:
        parser.exit(2, f"{parser.prog}: {e}\n")
    except ValueError as e:
        parser.exit(2, f"{parser.prog}: --run-id: {e}\n")
    try:
        security = _security(args.credentials, keys, config["run"], bool(listen))
    except ValueError as e:
        parser.exit(2, f"{parser.prog}: --credentials: {e}\n")
    try:
        session = open_session("router" if listen else "client", args.connect, listen,
                               config_file=args.zenoh_config, bounded_output=bounded_output,
                               **security)
    except zenoh.ZError:
        where = ", ".join(listen or args.connect) or f"the endpoints of {args.zenoh_config}"
        doing = "cannot listen on" if listen else "cannot reach the zenoh router at"
        parser.exit(1, f"{parser.prog}: {doing} {where}\n")
    return config, keys, session


def _security(path: Path | None, keys: Any, run: RunConfig, router: bool) -> dict[str, Any]:
    """open_session's security arguments for a credential file (comms/access.py): a client logs
    in with its one line; the router lets in every line's user, each with its role's access."""
    from comms import access

    if path is None:
        return {}
    credentials = access.read_credentials(path)
    if not router:
        if len(credentials) != 1:
            raise ValueError(f"{path}: a client's file holds one user:password line, not "
                             f"{len(credentials)}")
        return {"credential": credentials[0]}
    users = [c.user for c in credentials]
    return {"users": path.resolve(), "access_control": access.access_control(
        keys, users, run.robots, broker_in_world=run.broker_in == "world", record=run.record)}


def exit_on_sigterm() -> None:
    """Turn SIGTERM into SystemExit so `finally` blocks close the zenoh session."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
