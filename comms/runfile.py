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
    p.add_argument("--zenoh-config", type=Path, help="a zenoh JSON5 config file to use instead")
    p.add_argument("--secret-file", type=Path,
                   help="the run secret or this process's robot keys (comms/auth.py)")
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
        session = open_session("router" if listen else "client", args.connect, listen,
                               config_file=args.zenoh_config, bounded_output=bounded_output)
    except zenoh.ZError:
        where = ", ".join(listen or args.connect) or f"the endpoints of {args.zenoh_config}"
        doing = "cannot listen on" if listen else "cannot reach the zenoh router at"
        parser.exit(1, f"{parser.prog}: {doing} {where}\n")
    return config, keys, session


def exit_on_sigterm() -> None:
    """Turn SIGTERM into SystemExit so `finally` blocks close the zenoh session."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
