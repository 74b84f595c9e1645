"""``swarmevo view RUN_DIR [--web]``: open a run's recording in the rerun viewer.

Uses the ``rerun`` executable shipped with rerun-sdk. ``--web`` serves the web viewer over HTTP
instead of opening a native window: a ``rerun --serve-web`` server (data over gRPC on ``--data-port``,
its own page on a spare port, both on ``--bind``, 127.0.0.1 unless asked) to which the recording is then
pushed, and on ``--port`` that page passed through ``viewer_page.PageServer``. The server is fed this
way, not given the file, because ``rerun FILE --web-viewer`` keeps a core busy once the file is read
(rerun 0.41); fed by a client it idles.

The recording opens paused (its blueprint says so) at its busiest tick
(``analysis.offline.rrd_reader.busiest_tick``): the web page, or the native viewer over gRPC, is told
where to put the time cursor (``viewer_page``), since a blueprint cannot say it in rerun 0.41.

The recording is first read with rerun's own reader (``analysis.offline.check.recording_state``): an
empty or foreign file is refused (exit 2, one line naming it and what is wrong). A damaged one
(truncated: a killed writer, a copy cut short) is shown, with a warning on stderr naming the last tick
of its intact part and the same warning in the viewer, in place of the "how to read" notes: its intact
part is what is left of the run, often just what one wants to look at after a crash.
"""

from __future__ import annotations

import argparse
import errno
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import webbrowser
from collections.abc import Callable
from pathlib import Path
from typing import IO

from swarmevo import viewer_page
from swarmevo.analysis.live import rrd_writer
from swarmevo.analysis.offline import rrd_reader
from swarmevo.analysis.offline.check import RecordingState, recording_state
from swarmevo.analysis.rundir import RECORDING, RunDirectory

WEB_PORT, DATA_PORT, BIND = 9090, 9876, "127.0.0.1"
SERVER_START_S = 30.0


def find_rerun() -> Path | None:
    """The rerun binary of the installed rerun-sdk (not its Python wrapper, which would leave the
    binary running when stopped), else ``rerun`` next to ``sys.executable``, else the one on PATH."""
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
        if binary.is_file():
            return binary
    except ImportError:
        pass
    beside = Path(sys.executable).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if beside.is_file():
        return beside
    found = shutil.which("rerun")
    return Path(found) if found else None


def viewer_command(rerun: Path, recording: Path, *, bind: str = BIND, data_port: int = DATA_PORT,
                   notice: Path | None = None) -> list[str]:
    """The command line of the native viewer on ``recording`` (and ``notice``, loaded after it): its own
    gRPC server on bind:data_port, or, if a viewer already listens there, the files handed to that one."""
    return [str(rerun), *_files(recording, notice), "--bind", bind, "--port", str(data_port)]


def server_command(rerun: Path, *, bind: str = BIND, port: int = WEB_PORT,
                   data_port: int = DATA_PORT) -> list[str]:
    """The web viewer server: its page on bind:port (passed through on ``--port``), the data on
    bind:data_port. It never opens a browser itself: that would open its own page."""
    return [str(rerun), "--serve-web", "--bind", bind, "--port", str(data_port),
            "--web-viewer-port", str(port)]


def push_command(rerun: Path, recording: Path, *, bind: str = BIND, data_port: int = DATA_PORT,
                 notice: Path | None = None) -> list[str]:
    """Streams ``recording`` (then ``notice``) to the server listening at bind:data_port, then exits."""
    return [str(rerun), *_files(recording, notice), "--bind", bind, "--port", str(data_port)]


def _files(recording: Path, notice: Path | None) -> list[str]:
    return [str(recording)] + ([str(notice)] if notice is not None else [])


def notice_text(recording: Path, state: RecordingState) -> str:
    """What the viewer shows, in place of the "how to read" notes, of a damaged recording."""
    return "\n".join((
        f"**This recording is damaged.** `{recording}` {state.damage}.",
        "",
        "The views show its intact part only; what was written after it is lost. "
        f"`swarmevo check {recording.parent}` checks the whole run directory.",
        "",
        "(This note replaces the usual \"how to read\" notes: see the README, section Recordings.)",
    ))


def connect_host(bind: str) -> str:
    """The address to reach a server listening on ``bind`` (loopback for every interface), URL-ready."""
    host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
    return f"[{host}]" if ":" in host else host


def data_url(bind: str, data_port: int) -> str:
    """The rerun gRPC address of the recording (the server's, or the native viewer's own)."""
    return f"rerun+http://{connect_host(bind)}:{data_port}/proxy"


def page_url(bind: str, port: int, data_port: int) -> str:
    """The address to open in a browser: the page, told where the data is."""
    data = urllib.parse.quote(data_url(bind, data_port), safe="")
    return f"http://{connect_host(bind)}:{port}/?url={data}"


def opening_tick(recording: Path) -> int | None:
    """Where the viewer opens: the recording's busiest tick, or None (no transfer in it, or it cannot be
    read whole, as a damaged one: it then opens paused at its first tick)."""
    try:
        return rrd_reader.busiest_tick(recording)
    except (OSError, RuntimeError, ValueError):
        return None


def free_port(bind: str) -> int:
    """A port nothing listens on at ``bind``, for the web viewer's own page."""
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((bind, 0))
        return s.getsockname()[1]


def port_problem(bind: str, port: int) -> str | None:
    """Why ``port`` cannot be listened on at ``bind`` (in use, not allowed), or None if it can."""
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((bind, port))
        except OSError as e:
            return "is in use" if e.errno == errno.EADDRINUSE else f"cannot be used ({e.strerror})"
    return None


def listening(bind: str, port: int, timeout: float = 0.5) -> bool:
    host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="swarmevo view",
                                description="Open a run's recording in the rerun viewer.")
    p.add_argument("run_dir", type=Path, help=f"run directory holding {RECORDING}")
    p.add_argument("--web", action="store_true", help="serve the web viewer instead of opening a window")
    p.add_argument("--port", type=int, default=WEB_PORT,
                   help=f"HTTP port of the web viewer page ({WEB_PORT})")
    p.add_argument("--data-port", type=int, default=DATA_PORT,
                   help=f"gRPC port the viewer gets the recording from ({DATA_PORT})")
    p.add_argument("--bind", default=BIND,
                   help=f"address the viewer's servers listen on ({BIND}; 0.0.0.0 for every interface)")
    p.add_argument("--no-browser", action="store_true", help="with --web: do not open a browser")
    return p.parse_args(argv)


def _check(args: argparse.Namespace) -> str | None:
    """What is wrong with the arguments (one line), or None."""
    if not args.run_dir.is_dir():
        return f"no run directory {args.run_dir}"
    if not RunDirectory(args.run_dir).recording_file.is_file():
        return f"{args.run_dir} has no {RECORDING} (was the run made with --no-record?)"
    ports = [("--data-port", args.data_port)] + ([("--port", args.port)] if args.web else [])
    for flag, port in ports:
        if not 1 <= port <= 65535:
            return f"{flag} {port} is not a port (1..65535)"
    if not args.web:  # the native viewer hands the recording to a viewer already on --data-port
        return None
    if args.port == args.data_port:
        return f"--port and --data-port are both {args.port}: they must differ"
    for flag, port in ports:
        problem = port_problem(args.bind, port)
        if problem:
            return f"port {port} ({flag}) on {args.bind} {problem}: choose another with {flag}"
    return None


def main(argv: list[str]) -> int:
    """Entry point; ``argv`` are the arguments after ``view``. Exit 2 on a bad argument, a busy port or a
    recording with nothing to show; Ctrl-C, SIGTERM or SIGHUP stop the viewer or server too (exit 130)."""
    args = parse(argv)
    problem = _check(args)
    if problem is None and find_rerun() is None:
        problem = "the rerun executable was not found (install rerun-sdk)"
    if problem:
        print(f"swarmevo view: {problem}", file=sys.stderr)
        return 2
    rerun, recording = find_rerun(), RunDirectory(args.run_dir).recording_file
    state = recording_state(recording, rerun)
    if not state.readable:
        print(f"swarmevo view: {recording} {state.damage}", file=sys.stderr)
        return 2
    if state.damage:
        print(f"swarmevo view: warning: {recording} {state.damage}; the viewer shows that part",
              file=sys.stderr)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _interrupt)
    tick = opening_tick(recording)
    with tempfile.TemporaryDirectory() as tmp:  # the notice lives as long as the viewer may read it
        notice = None
        if state.damage:
            notice = Path(tmp) / "notice.rrd"
            rrd_writer.write_notice(notice, state.application_id, state.recording_id,
                                    notice_text(recording, state))
        if not args.web:
            viewer = subprocess.Popen(viewer_command(rerun, recording, bind=args.bind,
                                                     data_port=args.data_port, notice=notice))
            return _until_stopped(viewer, lambda: _seek_native(viewer, args, tick))
        return _serve_web(args, rerun, recording, notice, tick)


def _serve_web(args: argparse.Namespace, rerun: Path, recording: Path, notice: Path | None,
               tick: int | None) -> int:
    """The web viewer server fed with the recording, its page on --port, until stopped."""
    inner = free_port(args.bind)
    page = viewer_page.PageServer(args.bind, args.port, f"http://{connect_host(args.bind)}:{inner}",
                                  viewer_page.seek_script(tick) if tick is not None else "").start()
    try:
        with tempfile.TemporaryFile("w+") as log:  # the server's log, read only if it fails to start
            server = subprocess.Popen(server_command(rerun, bind=args.bind, port=inner,
                                                     data_port=args.data_port),
                                      stdout=subprocess.DEVNULL, stderr=log)
            return _until_stopped(server, lambda: _feed(server, log, args, rerun, recording, notice,
                                                        tick, inner))
    finally:
        page.stop()


def _feed(server: subprocess.Popen, log: IO[str], args: argparse.Namespace, rerun: Path,
          recording: Path, notice: Path | None = None, tick: int | None = None,
          inner: int | None = None) -> bool:
    """Wait for the server (its gRPC port and, if given, its own page's port ``inner``), push the recording
    into it, open a browser unless asked not to; False (with a message) if the server or the push fails."""
    deadline = time.monotonic() + SERVER_START_S
    while not all(listening(args.bind, port) for port in (args.data_port, inner) if port is not None):
        if server.poll() is not None or time.monotonic() > deadline:
            log.seek(0)
            lines = log.read().strip().splitlines()
            print(f"swarmevo view: the web viewer server did not start{': ' + lines[-1] if lines else ''}",
                  file=sys.stderr)
            return False
        time.sleep(0.05)
    pushed = subprocess.run(push_command(rerun, recording, bind=args.bind, data_port=args.data_port,
                                         notice=notice), capture_output=True, text=True)
    if pushed.returncode != 0:
        print(f"swarmevo view: could not send {recording} to the server: {pushed.stderr.strip()}",
              file=sys.stderr)
        return False
    url = page_url(args.bind, args.port, args.data_port)
    print(f"swarmevo view: {recording} at {url} ({_opens(tick)}; Ctrl-C stops)", flush=True)
    if not args.no_browser:
        webbrowser.open(url)
    return True


def _opens(tick: int | None) -> str:
    return "paused" if tick is None else f"paused at tick {tick}, the busiest"


def _seek_native(viewer: subprocess.Popen, args: argparse.Namespace, tick: int | None) -> bool:
    """Put the native viewer's cursor at ``tick``; a failure only warns (the viewer still shows the run)."""
    if tick is None:
        return True
    why = viewer_page.seek_native(data_url(args.bind, args.data_port), tick, lambda: viewer.poll() is None,
                                  SERVER_START_S)
    if why is not None and viewer.poll() is None:
        print(f"swarmevo view: warning: could not open the viewer at tick {tick}: {why}", file=sys.stderr)
    return True


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _until_stopped(proc: subprocess.Popen, start: Callable[[], bool] | None = None) -> int:
    """Run ``start`` (if any), then wait for ``proc``; stop it on an interrupt or if ``start`` fails."""
    try:
        if start is not None and not start():
            _stop(proc)
            return 1
        return proc.wait()
    except KeyboardInterrupt:
        _stop(proc)
        return 130


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
