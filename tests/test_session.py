"""comms/session.py on real zenoh sessions over loopback (router + client, scouting off)."""

import subprocess
import sys
import threading
from pathlib import Path

import pytest
from swarmevo.comms.session import Inflow, direct_callback, free_port, open_session, publisher

from tests.helpers import wait_for


@pytest.fixture
def sessions():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session("router", listen=[endpoint])
    client = open_session("client", [endpoint])
    yield router, client
    client.close()
    router.close()


def test_direct_callbacks_keep_their_thread_state(sessions):
    """Without the kept state, every callback would run in a new Python thread state, and a
    threading.local set in one callback would be gone in the next."""
    router, client = sessions
    local, seen = threading.local(), {"new": 0, "kept": 0}

    def on_sample(sample):
        if hasattr(local, "mark"):
            seen["kept"] += 1
        else:
            local.mark = True
            seen["new"] += 1

    sub = client.declare_subscriber("t/a", direct_callback(on_sample))
    pub = publisher(router, "t/a")
    wait_for(lambda: pub.put(b"x") or seen["new"] + seen["kept"] > 0, 10, "a first sample")
    for _ in range(200):
        pub.put(b"x")
    wait_for(lambda: seen["new"] + seen["kept"] >= 200, 10, "200 samples")
    assert seen["kept"] >= 190
    assert seen["new"] <= 4  # one per zenoh receiving thread
    del sub


def test_inflow_holds_samples_in_order_until_drained(sessions):
    router, client = sessions
    inflow = Inflow(client, "t/*/b", capacity=64)
    pub = publisher(router, "t/1/b")
    wait_for(lambda: pub.put(b"probe") or bool(inflow.drain()), 10, "a first sample")
    for i in range(8):
        pub.put(bytes([i]), attachment=b"tag")
    got: list = []
    wait_for(lambda: got.extend(s for s in inflow.drain() if s[1] != b"probe") or len(got) >= 8,
             10, "8 samples")
    assert [p for _, p, _ in got] == [bytes([i]) for i in range(8)]
    assert all(k == "t/1/b" and a == b"tag" for k, _, a in got)


BURST = 2000  # x 300 B: more than the 16 queued 16 KiB batches of comms/session.py
BURSTER = """
import sys, threading
from swarmevo.comms.session import direct_callback, open_session, publisher
session = open_session("client", [sys.argv[1]], bounded_output=sys.argv[2] == "1")
pub = publisher(session, "t/burst")
fired = threading.Event()
def on_poke(sample):
    if not fired.is_set():
        fired.set()
        for _ in range(int(sys.argv[3])):
            pub.put(bytes(300))
sub = session.declare_subscriber("t/poke", direct_callback(on_poke))
print("ready", flush=True)
sys.stdin.read()
session.close()
"""


def test_a_burst_from_a_callback_outgrowing_the_queue_gets_through():
    """A put that waits for queue space inside zenoh's callback must not be the thread that
    would free it: a default session (its writer on a thread of its own) gets a burst larger
    than its queue out. With bounded_output=True this stalls until zenoh drops the link."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session("router", listen=[endpoint])
    got = [0]
    sub = router.declare_subscriber("t/burst", lambda s: got.__setitem__(0, got[0] + 1))
    child = subprocess.Popen([sys.executable, "-c", BURSTER, endpoint, "0", str(BURST)],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                             cwd=Path(__file__).resolve().parent.parent)
    try:
        assert child.stdout.readline().strip() == "ready"
        poke = publisher(router, "t/poke")
        wait_for(lambda: poke.put(b"go") or got[0] > 0, 10, "the burst to start")
        wait_for(lambda: got[0] >= BURST, 4, f"all {BURST} messages (got {got[0]})")
    finally:
        child.communicate("", timeout=10)
        del sub
        router.close()
