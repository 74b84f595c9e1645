"""Opening a recording at a chosen tick, paused, in the viewer that ``swarmevo view`` starts.

rerun 0.41 has no blueprint setting for the time cursor, and its URL fragment ``#when=`` works for
server datasets only; but a running viewer takes viewer-control requests (``ViewerControlRequest``,
protobuf, ``rerun/v1alpha1/viewer_control.proto``). The native viewer takes them over gRPC
(``rerun.experimental.ViewerClient``); the web viewer only from the page itself
(``window._handle.viewer_control(bytes)``), not through the server. So ``swarmevo view --web`` serves
rerun's web viewer page through ``PageServer``, which adds ``seek_script``: once the recording's
``tick`` timeline reaches the tick, it sends the request that puts the cursor there, paused.
"""

from __future__ import annotations

import socket
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from swarmevo.analysis.live.rrd_writer import TICK

PAUSED = 1
"""rerun.viewer_control.v1alpha1.PlayState.PLAY_STATE_PAUSED."""


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        low, n = n & 0x7F, n >> 7
        out.append(low | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited protobuf field."""
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def seek_request(tick: int, timeline: str = TICK) -> bytes:
    """ViewerControlRequest{set_time_cursor (6): SetTimeCursorRequest{timeline (2): Timeline{name (1)},
    time (3): TimelineTime{time (1)}, play_state (5): PAUSED}}, encoded."""
    if tick < 0:
        raise ValueError(f"tick must be >= 0, got {tick}")
    cursor = (_field(2, _field(1, timeline.encode())) + _field(3, _varint(1 << 3) + _varint(tick))
              + _varint(5 << 3) + _varint(PAUSED))
    return _field(6, cursor)


def fields(message: bytes) -> list[tuple[int, int | bytes]]:
    """A protobuf message's (field number, value) pairs, in order: varints as ints, length-delimited
    fields as bytes (fixed-width ones, unused here, as bytes too)."""
    out: list[tuple[int, int | bytes]] = []
    p = 0

    def varint() -> int:
        nonlocal p
        value = shift = 0
        while True:
            byte = message[p]
            p += 1
            value |= (byte & 0x7F) << shift
            shift += 7
            if byte < 0x80:
                return value

    while p < len(message):
        key = varint()
        kind, size = key & 7, 0
        if kind == 0:
            out.append((key >> 3, varint()))
            continue
        size = varint() if kind == 2 else 8 if kind == 1 else 4
        out.append((key >> 3, message[p:p + size]))
        p += size
    return out


def _values(message: bytes, number: int) -> list:
    return [v for n, v in fields(message) if n == number]


def cursors(state: bytes) -> list[tuple[str, int, int]]:
    """(timeline, time, play state) of each recording in a GetStateResponse (``viewer_state()``'s bytes):
    recordings (3), their current_time (3: timeline (1) name (1), time (3) time (1)), play_state (5)."""
    out = []
    for recording in _values(state, 3):
        for cursor in _values(recording, 3):
            name = b"".join(_values(b"".join(_values(cursor, 1)), 1)).decode()
            time_ = sum(_values(b"".join(_values(cursor, 3)), 1))
            out.append((name, time_, sum(_values(recording, 5))))
    return out


_SEEK_JS = """<script>
/* swarmevo view: open the recording at tick %(tick)d, paused (rerun's viewer-control request). */
(() => {
  const request = new Uint8Array([%(request)s]);
  const tick = %(tick)d, timeline = "%(timeline)s";
  function varint(b, p) {
    let r = 0, s = 1;
    for (;;) { const x = b[p++]; r += (x & 127) * s; s *= 128; if (x < 128) return [r, p]; }
  }
  function get(b, field) {  /* the values of one field of a protobuf message */
    const out = [];
    let p = 0, k, v, n;
    while (p < b.length) {
      [k, p] = varint(b, p);
      const type = k & 7;
      if (type === 0) [v, p] = varint(b, p);
      else if (type === 2) { [n, p] = varint(b, p); v = b.subarray(p, p + n); p += n; }
      else if (type === 1) { v = null; p += 8; }
      else if (type === 5) { v = null; p += 4; }
      else return out;
      if (Math.floor(k / 8) === field) out.push(v);
    }
    return out;
  }
  /* GetStateResponse: recordings (3), their timelines (2), name (1, 1), range end (3, 2) */
  function reached(state) {
    const text = new TextDecoder();
    return get(state, 3).some((rec) => get(rec, 2).some((tl) =>
      get(tl, 1).some((t) => get(t, 1).some((name) => text.decode(name) === timeline)) &&
      get(tl, 3).some((range) => get(range, 2).some((end) => end >= tick))));
  }
  function seek() {
    const handle = window._handle;
    if (handle === undefined || !reached(handle.viewer_state())) { setTimeout(seek, 250); return; }
    handle.viewer_control(request).catch(() => setTimeout(seek, 500));
  }
  seek();
})();
</script>
"""


def seek_script(tick: int, timeline: str = TICK) -> str:
    """The script added to rerun's web viewer page: once the viewer's recording holds ``tick`` on
    ``timeline``, put the cursor there, paused."""
    request = ", ".join(str(b) for b in seek_request(tick, timeline))
    return _SEEK_JS % {"tick": tick, "request": request, "timeline": timeline}


def with_script(page: bytes, script: str) -> bytes:
    """An HTML page with ``script`` added at the end of its body."""
    head, sep, tail = page.rpartition(b"</body>")
    if not sep:
        return page + script.encode()
    return head + script.encode() + sep + tail


class PageServer:
    """HTTP on bind:port passing requests through to rerun's web viewer server at ``upstream``
    (``http://host:port``), with ``script`` added to its page; ``start`` serves in a thread, ``stop``
    ends it."""

    def __init__(self, bind: str, port: int, upstream: str, script: str) -> None:
        handler = _handler(upstream, script)
        server_class = _IPv6Server if ":" in bind else ThreadingHTTPServer
        self.server = server_class((bind, port), handler)
        self.server.daemon_threads = True
        self._thread = threading.Thread(target=self.server.serve_forever, name="swarmevo-page", daemon=True)

    def start(self) -> PageServer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self.server.shutdown()
        self.server.server_close()


class _IPv6Server(ThreadingHTTPServer):
    address_family = socket.AF_INET6


def _handler(upstream: str, script: str) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 (http.server's name)
            try:
                with urllib.request.urlopen(upstream + self.path, timeout=60) as reply:
                    status, kind, body = reply.status, reply.headers.get("Content-Type", ""), reply.read()
            except urllib.error.HTTPError as e:
                status, kind, body = e.code, e.headers.get("Content-Type", "text/plain"), e.read()
            except OSError as e:
                self.send_error(502, f"rerun's web viewer server: {e}")
                return
            if kind.startswith("text/html"):
                body = with_script(body, script)
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: object) -> None:  # noqa: A002 (http.server's name)
            pass

    return Handler


def seek_native(url: str, tick: int, alive: Callable[[], bool], timeout: float,
                timeline: str = TICK) -> str | None:
    """Put the cursor of the native viewer at ``url`` (its gRPC address) at ``tick``, paused, once its
    recording holds that tick; None when done, else why not (the viewer ended, or did not answer)."""
    from rerun.experimental import ViewerClient

    deadline, why = time.monotonic() + timeout, "it did not show the recording"
    while time.monotonic() < deadline:
        if not alive():
            return "the viewer ended"
        try:
            client = ViewerClient.connect(url)
            state = client.get_state()
            if any(t.name == timeline and t.end is not None and t.end >= tick
                   for r in state.recordings for t in r.timelines):
                client.set_time(timeline, sequence=tick, play_state="paused")
                return None
        except Exception as e:  # not listening yet, or an older viewer already there
            why = str(e).splitlines()[0] if str(e) else type(e).__name__
        time.sleep(0.25)
    return why
