"""Zenoh session setup, secure by default: loopback only, no scouting, explicit endpoints, and
(when the run authenticates) zenoh's user/password login and access control (comms/access.py).

Nodes are clients of the run's router; only the router listens, on 127.0.0.1 unless asked
otherwise. A zenoh config file of the user's own is the base instead of the built-in settings
(TLS, scouting, buffers); mode, endpoints, credentials and access control are set over it.
"""

import ctypes
import json
import os
import queue
import socket
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh
from swarmevo.comms import auth
from swarmevo.comms.access import Credential, session_id

BLOCK = zenoh.CongestionControl.BLOCK

# zenoh runs its I/O on five tokio runtimes (rx, tx, acc, net, app) of a thread or two each, so a
# message crosses threads (socket readiness, reader, writer) and every hop is a thread wake-up.
# With one process per robot on two cores those wake-ups were the largest cost. SHARED_THREAD
# runs all of them on one worker thread (bench/bare_loop.py, 50 processes: ~240 -> ~440
# ticks/s). It is only for a session whose bursts of output are small and bounded (a robot
# process hosting a few robots): a put that waits for queue space (congestion control BLOCK)
# would stop the very thread that frees it. Measured: a process of 200 robots stalled until the
# world's deadline twice in 300 ticks, and a router under a flood of garbage stalled 5 s and
# dropped a link. Every other session keeps its writer (tx) on a thread of its own
# (WRITER_THREAD). A ZENOH_RUNTIME set by the user wins. The robot node decides
# (robot.config.SMALL_PROCESS: ~0.5 KB a robot per tick).
SHARED_THREAD = "(rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app))"
WRITER_THREAD = "(rx: (handover: app), acc: (handover: app), net: (handover: app))"
# zenoh's reader takes a zeroed buffer of the batch size for every batch it reads when none is
# free (memset was ~3 % of the world process's time with the default 64 KiB). Our messages are
# well under 16 KiB (a larger one is fragmented and put together again by zenoh); measured: the
# world's CPU per tick 1-8 % lower in 5 A/B pairs. The data queue holds 16 such batches (lazily
# allocated) instead of 2, so a tick's burst of puts fits.
BATCH_BYTES = 16384
DATA_QUEUE_BATCHES = 16


def config(mode: str = "client", connect: list[str] | tuple = (), listen: list[str] | tuple = (),
           config_file: Path | None = None, credential: Credential | None = None,
           users: Path | None = None, access_control: dict | None = None) -> zenoh.Config:
    """A zenoh Config; without config_file: multicast and gossip scouting off, 16 KiB batches,
    16 of them queued. credential: the user/password this session logs in with; users (a
    router): the credential file of everyone allowed in, access_control: what each may do. A
    credential also sets the session's id (access.session_id: one live session per credential)."""
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if credential is not None:
        conf.insert_json5("id", json.dumps(session_id(credential)))
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(credential.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(credential.password))
    if users is not None:
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users)))
    if access_control is not None:
        conf.insert_json5("access_control", json.dumps(access_control))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen or mode != "router":
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if not config_file:
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        conf.insert_json5("transport/link/tx/batch_size", str(BATCH_BYTES))
        conf.insert_json5("transport/link/rx/buffer_size", str(BATCH_BYTES))
        conf.insert_json5("transport/link/tx/queue/size/data", str(DATA_QUEUE_BATCHES))
    return conf


def open_session(mode: str = "client", connect: list[str] | tuple = (),
                 listen: list[str] | tuple = (), config_file: Path | None = None,
                 bounded_output: bool = False, **security: Any) -> zenoh.Session:
    """bounded_output: the process only ever puts a small burst per message it receives (see
    SHARED_THREAD); it then runs zenoh on one thread. The first session a process opens decides.
    security: credential, users, access_control, as for `config`."""
    zenoh.try_init_log_from_env()
    conf = config(mode, connect, listen, config_file, **security)
    if "ZENOH_RUNTIME" in os.environ:
        return zenoh.open(conf)
    # zenoh reads it once, when the process first opens a session; the environment children
    # inherit stays as it was.
    os.environ["ZENOH_RUNTIME"] = SHARED_THREAD if bounded_output else WRITER_THREAD
    try:
        return zenoh.open(conf)
    finally:
        del os.environ["ZENOH_RUNTIME"]


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago on host."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class Mailbox:
    """Where a process's subscriptions deliver: (tag, key, payload bytes, sample kind).

    Queued (default): callbacks only enqueue; the main thread takes messages with get().
    Direct: callbacks call `dispatch` at once, in zenoh's thread, under `lock` (a Condition the
    main thread waits on); this saves a thread wake-up per message, which is what limits a
    swarm of processes on few cores. Build the node, then call start(dispatch).
    """

    def __init__(self, direct: bool = False) -> None:
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self.direct = direct
        self._early: list[tuple] = []
        self.dispatch: Callable[[tuple], None] = self._early.append
        self._rlock = threading.RLock()
        self.lock = threading.Condition(self._rlock)

    def start(self, dispatch: Callable[[tuple], None]) -> None:
        """Direct mode: from now on call dispatch; first replay what arrived before (liveliness
        history comes during the subscriber's declaration)."""
        with self.lock:
            self.dispatch = dispatch
            early, self._early = self._early, []
            for item in early:
                dispatch(item)

    def handler(self, tag: str, verify: Callable[[str, bytes, bytes | None], bool] | None = None
                ) -> Callable[[zenoh.Sample], None]:
        def item(sample: zenoh.Sample) -> tuple:
            key, payload = str(sample.key_expr), sample.payload.to_bytes()
            if verify is not None:
                att = sample.attachment
                if not verify(key, payload, None if att is None else att.to_bytes()):
                    return ("rejected", key, b"", sample.kind)
            return (tag, key, payload, sample.kind)

        if not self.direct:
            put = self._q.put

            def on_sample(sample: zenoh.Sample) -> None:
                put(item(sample))

            return on_sample
        lock = self.lock

        def on_direct(sample: zenoh.Sample) -> None:
            got = item(sample)
            with lock:
                self.dispatch(got)

        return on_direct

    def subscribe_payload(self, session: zenoh.Session, key: str, fn: Callable[[bytes], None],
                          auth_key: bytes | None = None,
                          on_reject: Callable[[], None] | None = None) -> zenoh.Subscriber:
        """Direct mode's fast path: fn(payload) under the lock, for a key bound to one id.
        With auth_key, a payload whose attachment is not its tag (comms/auth.py) goes to
        on_reject instead."""
        lock = self._rlock  # the Condition's own lock, taken without its Python-level wrapper

        def on_payload(sample: zenoh.Sample) -> None:
            if not hasattr(_thread, "kept"):
                _keep_thread_state()
            payload = sample.payload.to_bytes()
            if auth_key is not None:
                tag = sample.attachment
                if tag is None or not auth.verify(auth_key, payload, tag.to_bytes()):
                    with lock:
                        if on_reject is not None:
                            on_reject()
                    return
            with lock:
                fn(payload)

        return session.declare_subscriber(key, zenoh.handlers.Callback(on_payload, indirect=False))

    def subscribe_sample(self, session: zenoh.Session, key: str,
                         fn: Callable[[str, bytes, bytes | None], None]) -> zenoh.Subscriber:
        """Like subscribe_payload, for a key expression of many keys: fn(key, payload,
        attachment or None) under the lock."""
        lock = self._rlock

        def on_sample(sample: zenoh.Sample) -> None:
            att = sample.attachment
            got = (str(sample.key_expr), sample.payload.to_bytes(),
                   None if att is None else att.to_bytes())
            with lock:
                fn(*got)

        return session.declare_subscriber(key, direct_callback(on_sample))

    def subscribe(self, session: zenoh.Session, key: str, tag: str,
                  verify: Callable[[str, bytes, bytes | None], bool] | None = None
                  ) -> zenoh.Subscriber:
        """verify(key, payload, attachment), in zenoh's thread: False -> a ("rejected", key, b"",
        kind) item instead."""
        return session.declare_subscriber(key, direct_callback(self.handler(tag, verify)))

    def watch(self, session: zenoh.Session, key: str, tag: str) -> zenoh.Subscriber:
        """Liveliness of tokens matching key, current ones included (history)."""
        return session.liveliness().declare_subscriber(key, direct_callback(self.handler(tag)),
                                                       history=True)

    def get(self, timeout: float | None) -> tuple | None:
        try:
            return self._q.get(timeout=timeout) if timeout is None or timeout > 0 \
                else self._q.get_nowait()
        except queue.Empty:
            return None

    def put(self, item: tuple) -> None:
        self._q.put(item)


class Inflow:
    """Samples of a key expression held in a zenoh ring channel until the node takes them:
    no Python call (nor interpreter lock) per message in zenoh's receiving thread, for traffic
    a node only needs at a moment of its own choosing. Beyond `capacity` waiting samples the
    oldest are dropped, so zenoh is never blocked (the broker counts such a broadcast missing)."""

    def __init__(self, session: zenoh.Session, key: str, capacity: int) -> None:
        self.subscriber = session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))
        self._try_recv = self.subscriber.handler.try_recv

    def drain(self) -> list[tuple[str, bytes, bytes | None]]:
        """Every waiting sample as (key, payload, attachment or None), oldest first."""
        out = []
        while (sample := self._try_recv()) is not None:
            att = sample.attachment
            out.append((str(sample.key_expr), sample.payload.to_bytes(),
                        None if att is None else att.to_bytes()))
        return out


_thread = threading.local()


def _keep_thread_state() -> None:
    """Give the calling zenoh thread a Python thread state for good (call it when
    `_thread.kept` is missing).

    A zenoh thread is not a Python thread: each callback into Python otherwise creates a thread
    state and destroys it on return (PyGILState_Ensure/Release), which allocates and unmaps
    memory every message; one Ensure never released keeps the state (and `_thread.kept`)."""
    ctypes.pythonapi.PyGILState_Ensure()
    _thread.kept = True


def direct_callback(fn: Callable[[zenoh.Sample], None]) -> zenoh.handlers.Callback:
    """Run the callback in zenoh's receiving thread (zenoh-python's default hands every sample
    to a Python thread of its own per subscriber: one more thread switch per message), with a
    thread state kept for that thread."""

    def call(sample: zenoh.Sample) -> None:
        if not hasattr(_thread, "kept"):
            _keep_thread_state()
        fn(sample)

    return zenoh.handlers.Callback(call, indirect=False)


def publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher that blocks rather than drops under congestion (measured: default dropped ~15 %)."""
    return session.declare_publisher(key, congestion_control=BLOCK)


def router_lost(session: zenoh.Session) -> bool:
    """True when a client session has no router any more (e.g. the world hosting it died):
    liveliness DELETEs cannot arrive then, so nodes poll this while they wait."""
    return not list(session.info.routers_zid())


def is_put(kind: zenoh.SampleKind) -> bool:
    return kind == zenoh.SampleKind.PUT
