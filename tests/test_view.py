"""`swarmevo view`: its command lines, its argument checks, and a real web viewer server on loopback."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from analysis.live import rrd_writer as R
from swarmevo import view

ROOT = Path(__file__).resolve().parents[1]


def test_command_lines_listen_on_loopback_by_default() -> None:
    exe, rec = Path("/x/rerun"), Path("run/recording.rrd")
    assert view.viewer_command(exe, rec) == ["/x/rerun", "run/recording.rrd", "--bind", "127.0.0.1",
                                             "--port", "9876"]
    assert view.server_command(exe, port=9100, data_port=9200, open_browser=False) == [
        "/x/rerun", "--serve-web", "--bind", "127.0.0.1", "--port", "9200", "--web-viewer-port", "9100"]
    assert view.server_command(exe, bind="0.0.0.0")[1:3] == ["--web-viewer", "--bind"]
    assert view.push_command(exe, rec, data_port=9200) == [
        "/x/rerun", "run/recording.rrd", "--bind", "127.0.0.1", "--port", "9200"]
    assert view.page_url("127.0.0.1", 9100, 9200) == \
        "http://127.0.0.1:9100/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9200%2Fproxy"


def test_the_rerun_binary_itself_is_used_not_its_python_wrapper() -> None:
    import rerun_cli

    assert view.find_rerun() == Path(rerun_cli.__file__).parent / "rerun"


def record(path: Path) -> None:
    """A small real recording (``swarmevo view`` refuses an empty one)."""
    with R.Recording(path, config_toml="[run]\n", walls=np.array([[0, 0, 10, 0]]),
                     robot_radius=1.0, food_radius=1.0, n_robots=2, every=1) as rec:
        rec.world_state(0, np.zeros((2, 2)), np.zeros(2), np.zeros(2, bool), None)


def run_dir(tmp_path: Path) -> Path:
    record(tmp_path / "recording.rrd")
    return tmp_path


@pytest.mark.parametrize("flag", ["--port", "--data-port"])
def test_a_busy_port_is_an_error_naming_it(tmp_path: Path, flag: str, capsys: pytest.CaptureFixture[str],
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(view.subprocess, "Popen", lambda *a, **k: pytest.fail("must not start"))
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert view.main([str(run_dir(tmp_path)), "--web", flag, str(port)]) == 2
    err = capsys.readouterr().err
    assert f"port {port} ({flag}) on 127.0.0.1 is in use" in err and f"choose another with {flag}" in err


@pytest.mark.parametrize(("args", "message"), [
    (["--port", "9300", "--data-port", "9300"], "--port and --data-port are both 9300"),
    (["--port", "0"], "--port 0 is not a port (1..65535)"),
    (["--data-port", "70000"], "--data-port 70000 is not a port"),
])
def test_bad_ports_exit_2(tmp_path: Path, args: list[str], message: str, capsys: pytest.CaptureFixture[str],
                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(view.subprocess, "Popen", lambda *a, **k: pytest.fail("must not start"))
    assert view.main([str(run_dir(tmp_path)), "--web", *args]) == 2
    assert message in capsys.readouterr().err


def test_missing_run_or_recording_exits_2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(view.subprocess, "Popen", lambda *a, **k: pytest.fail("must not start"))
    assert view.main([str(tmp_path / "nope")]) == 2
    assert "no run directory" in capsys.readouterr().err
    assert view.main([str(tmp_path)]) == 2
    assert "recording.rrd" in capsys.readouterr().err


def test_the_native_viewer_gets_the_recording_and_loopback(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []

    class Done:
        def __init__(self, cmd: list[str]) -> None:
            calls.append(cmd)

        def wait(self, timeout: float | None = None) -> int:
            return 0

    monkeypatch.setattr(view.subprocess, "Popen", Done)
    assert view.main([str(run_dir(tmp_path)), "--data-port", "9400"]) == 0
    assert calls == [view.viewer_command(view.find_rerun(), tmp_path / "recording.rrd", data_port=9400)]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening_addresses(port: int) -> set[str]:
    """Local addresses in LISTEN state on ``port`` (Linux /proc/net/tcp and tcp6)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.rsplit(":", 1)
            if state == "0A" and int(hex_port, 16) == port:
                found.add(address)
    return found


LOOPBACK = "0100007F"  # 127.0.0.1 as /proc/net/tcp writes it


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads listening sockets from /proc/net/tcp")
@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_web_serves_the_page_and_data_on_loopback_only_and_a_signal_stops_it(tmp_path: Path,
                                                                             stop: int) -> None:
    out = tmp_path / "run"
    record(out / "recording.rrd")
    port, data_port = free_port(), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "swarmevo", "view", str(out), "--web", "--no-browser",
                             "--port", str(port), "--data-port", str(data_port)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert view.page_url("127.0.0.1", port, data_port) in line, line + proc.stderr.read()
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        assert listening_addresses(port) == {LOOPBACK} and listening_addresses(data_port) == {LOOPBACK}
        proc.send_signal(stop)
        assert proc.wait(timeout=30) == 130
        deadline = time.monotonic() + 30
        while listening_addresses(port) | listening_addresses(data_port) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not listening_addresses(port) | listening_addresses(data_port)  # the server went with it
    finally:
        proc.kill()
        proc.wait(timeout=30)
