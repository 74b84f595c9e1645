"""``swarmevo view RUN_DIR [--web]``: open a run's recording in the rerun viewer.

Uses the ``rerun`` executable shipped with rerun-sdk (next to this interpreter, else on
PATH). ``--web`` serves the web viewer over HTTP instead of opening a native window.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

RECORDING = "recording.rrd"


def find_rerun() -> Path | None:
    """The ``rerun`` executable next to ``sys.executable`` (the venv's bin), else the one on PATH."""
    beside = Path(sys.executable).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if beside.is_file():
        return beside
    found = shutil.which("rerun")
    return Path(found) if found else None


def viewer_command(rerun: Path, recording: Path, *, web: bool = False, port: int | None = None) -> list[str]:
    """The command line that opens ``recording``: natively, or (``web``) served to a browser."""
    cmd = [str(rerun), str(recording)]
    if web:
        cmd.append("--web-viewer")
        if port is not None:
            cmd += ["--web-viewer-port", str(port)]
    return cmd


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="swarmevo view",
                                description="Open a run's recording in the rerun viewer.")
    p.add_argument("run_dir", type=Path, help="run directory holding recording.rrd")
    p.add_argument("--web", action="store_true", help="serve the web viewer instead of opening a window")
    p.add_argument("--port", type=int, default=None,
                   help="HTTP port of the web viewer (default: rerun's, 9090)")
    return p.parse_args(argv)


def main(argv: list[str]) -> int:
    """Entry point; ``argv`` are the arguments after ``view``. Exit 2 on a missing run or recording."""
    args = parse(argv)
    recording = args.run_dir / RECORDING
    if not args.run_dir.is_dir():
        print(f"swarmevo view: no run directory {args.run_dir}", file=sys.stderr)
        return 2
    if not recording.is_file():
        print(f"swarmevo view: {args.run_dir} has no {RECORDING} (was the run made with --no-record?)",
              file=sys.stderr)
        return 2
    rerun = find_rerun()
    if rerun is None:
        print("swarmevo view: the rerun executable was not found (install rerun-sdk)", file=sys.stderr)
        return 2
    cmd = viewer_command(rerun, recording, web=args.web, port=args.port)
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 130
