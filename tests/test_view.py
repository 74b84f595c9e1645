"""`swarmevo view`: its command lines, its argument checks, and a real web viewer server on loopback."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from swarmevo.analysis.live import rrd_writer as R

from swarmevo import view, viewer_page
from tests.helpers import wait_for

ROOT = Path(__file__).resolve().parents[1]


def test_command_lines_listen_on_loopback_by_default() -> None:
    exe, rec = Path("/x/rerun"), Path("run/recording.rrd")
    assert view.viewer_command(exe, rec) == ["/x/rerun", "run/recording.rrd", "--bind", "127.0.0.1",
                                             "--port", "9876"]
    assert view.server_command(exe, port=9100, data_port=9200) == [
        "/x/rerun", "--serve-web", "--bind", "127.0.0.1", "--port", "9200", "--web-viewer-port", "9100"]
    assert view.server_command(exe, bind="0.0.0.0")[1:4] == ["--serve-web", "--bind", "0.0.0.0"]
    assert view.push_command(exe, rec, data_port=9200) == [
        "/x/rerun", "run/recording.rrd", "--bind", "127.0.0.1", "--port", "9200"]
    assert view.page_url("127.0.0.1", 9100, 9200) == \
        "http://127.0.0.1:9100/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9200%2Fproxy"


def test_the_seek_request_is_rerun_s_set_time_cursor_paused() -> None:
    """ViewerControlRequest.set_time_cursor (6): timeline (2) name (1), time (3) time (1), play_state (5)."""
    fields = viewer_page.fields
    [(number, cursor)] = fields(viewer_page.seek_request(123_456))
    parts = dict(fields(cursor))
    assert number == 6
    assert fields(parts[2]) == [(1, b"tick")] and fields(parts[3]) == [(1, 123_456)]
    assert parts[5] == viewer_page.PAUSED == 1
    script = viewer_page.seek_script(2550)
    assert ", ".join(map(str, viewer_page.seek_request(2550))) in script and "window._handle" in script
    page = viewer_page.with_script(b"<html><body><p>x</p></body></html>", script)
    # what the viewer answers to viewer_state(): a recording (3) whose cursor (3) is on tick 7, paused (5)
    cursor = viewer_page._field(1, viewer_page._field(1, b"tick")) + viewer_page._field(3, bytes([8, 7]))
    state = viewer_page._field(3, viewer_page._field(3, cursor) + bytes([5 << 3, 1]))
    assert viewer_page.cursors(state) == [("tick", 7, viewer_page.PAUSED)]
    assert page.startswith(b"<html><body><p>x</p><script>") and page.endswith(b"</script>\n</body></html>")


def test_the_page_server_passes_rerun_s_page_through_with_the_script(tmp_path: Path) -> None:
    (tmp_path / "index.html").write_text("<html><body>rerun</body></html>")
    (tmp_path / "re_viewer.js").write_text("let wasm;")
    upstream = subprocess.Popen([sys.executable, "-m", "http.server", "--bind", "127.0.0.1", "--directory",
                                 str(tmp_path), str(inner := free_port())], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    page = viewer_page.PageServer("127.0.0.1", port := free_port(), f"http://127.0.0.1:{inner}",
                                  "<script>seek()</script>").start()
    try:
        wait_for(lambda: view.listening("127.0.0.1", inner), 30, "the stand-in for rerun's page")
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/?url=x", timeout=30) as reply:
            assert reply.read() == b"<html><body>rerun<script>seek()</script></body></html>"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/re_viewer.js", timeout=30) as reply:
            assert reply.read() == b"let wasm;"  # anything else as it is
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/nothing", timeout=30)
    finally:
        page.stop()
        upstream.terminate()
        upstream.wait(timeout=30)


def test_the_native_viewer_is_put_at_the_tick_once_it_holds_it(monkeypatch: pytest.MonkeyPatch) -> None:
    import rerun.experimental as rre

    calls, ends = [], iter([None, 1000, 3000])

    class Client:
        @classmethod
        def connect(cls, url: str) -> Client:
            calls.append(("connect", url))
            return cls()

        def get_state(self) -> SimpleNamespace:
            timeline = SimpleNamespace(name="tick", end=next(ends))
            return SimpleNamespace(recordings=[SimpleNamespace(timelines=[timeline])])

        def set_time(self, timeline: str, **kw: object) -> None:
            calls.append(("set_time", timeline, kw))

    monkeypatch.setattr(rre, "ViewerClient", Client)
    assert viewer_page.seek_native("rerun+http://h:1/proxy", 2550, lambda: True, 30) is None
    assert calls[-1] == ("set_time", "tick", {"sequence": 2550, "play_state": "paused"})
    assert calls.count(("connect", "rerun+http://h:1/proxy")) == 3  # until it held tick 2550
    assert viewer_page.seek_native("u", 1, lambda: False, 30) == "the viewer ended"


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


def test_the_native_viewer_is_told_the_busiest_tick(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seeks = []

    class Viewer:
        def __init__(self, cmd: list[str]) -> None:
            pass

        def poll(self) -> None:
            return None

        def wait(self, timeout: float | None = None) -> int:
            return 0

    monkeypatch.setattr(view.subprocess, "Popen", Viewer)
    monkeypatch.setattr(view.viewer_page, "seek_native",
                        lambda url, tick, alive, timeout: seeks.append((url, tick)))
    monkeypatch.setattr(view, "opening_tick", lambda recording: 2550)
    assert view.main([str(run_dir(tmp_path)), "--data-port", "9400"]) == 0
    assert seeks == [("rerun+http://127.0.0.1:9400/proxy", 2550)]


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
