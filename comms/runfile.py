"""What every node needs from the command line and the run's config.toml."""

import argparse
import signal
import sys
import tomllib
from pathlib import Path
from typing import Any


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


def load(path: Path) -> dict[str, Any]:
    """The run's config as a dict of sections (already validated by the launcher)."""
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    for section in ("run", "world", "robot", "comms"):
        doc.setdefault(section, {})
    return doc


def join(args: argparse.Namespace, listen: list[str] = (),
         bounded_output: bool = False) -> tuple[dict[str, Any], Any, Any]:
    """What every node does first: SIGTERM -> SystemExit, read the config, open the session
    (a client of the run's router, or the router itself when `listen` is given; bounded_output
    as in session.open_session). Returns (config dict, protocol.KeyExprs, zenoh session); close the
    session in `finally`."""
    from comms.protocol import KeyExprs
    from comms.session import open_session

    exit_on_sigterm()
    doc = load(args.config)
    keys = KeyExprs(args.run_id)
    session = open_session("router" if listen else "client", args.connect, listen,
                           config_file=args.zenoh_config, bounded_output=bounded_output)
    return doc, keys, session


def exit_on_sigterm() -> None:
    """Turn SIGTERM into SystemExit so `finally` blocks close the zenoh session."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
