"""Every class of bad payload lands in the counter docs/protocol.md §3 and §3.1 name, on every
node, exactly.

A real distributed run (CLI in a subprocess, lockstep, open: no login, no access control, no
tags, so every payload reaches the decoders) gets, once it is ticking, a known number of
payloads of each class of the fuzz suite (tests/test_hostile.py) on robot 1's keys and on
STATE, from a separate session. Each node's STATS (captured by the test) and the recorder's own
counts (the summary's totals less every STATS) must then be what the documented rules give:
- malformed: shorter than the header, truncated, oversized, another version, another kind,
  another count, a non-finite float (an INBOX row's is the robot's to refuse, §12.6: not here);
- foreign: a valid payload whose id differs from its key's;
- rejected: an ACT for a tick the world has not reached (world), a TELEMETRY out of its robot's
  sequence (recorder).
Only classes whose verdict does not depend on timing are sent (a valid BROADCAST(t) from a
forger would be the first of its tick or not).
"""

import json
import math
import struct
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
from swarmevo.comms import account
from swarmevo.comms.session import BLOCK, open_session
from swarmevo.shared import protocol as P
from swarmevo.shared.tasks import NAVIGATION

from swarmevo.config import config_from_dict
from tests.helpers import run_router, telemetry

ROBOTS, STEPS = 4, 3000
G, S = NAVIGATION.genome_size, NAVIGATION.n_sensors
MALFORMED = ("short", "truncated", "oversized", "version", "kind", "count", "non-finite")
COPIES = 2  # payloads of each (topic, class)


def valid(topic: str, tick: int, robot: int) -> tuple[bytes, int]:
    """A well-formed payload of `topic` for `robot`, and the offset of a float it carries."""
    if topic == "act":
        return P.encode_act(tick, robot, P.LISTENING, 0.1, 0.2), 16
    if topic == "sense":
        return P.Sense(tick, robot, 0, 0, (0.0,) * (S + 2)).encode(), 24
    if topic == "broadcast":
        return P.encode_broadcast(tick, robot, 0, 1.0, np.zeros(G)), 16
    if topic == "inbox":
        return P.Inbox(tick, robot, np.array([0]), np.zeros(1, dtype=np.int64), np.ones(1),
                       np.zeros((1, G))).encode(), 24
    if topic == "telemetry":
        return telemetry(robot, 0, 0, tick, 1.0, robot, 1, 1), 24
    if topic == "state":
        poses = np.zeros((ROBOTS, 3))
        return P.State(tick, np.zeros(ROBOTS, dtype=np.uint8), poses,
                       np.ones((3, 2))).encode(), 16 + 8
    raise ValueError(topic)


def bad(topic: str, flaw: str, tick: int) -> bytes:
    """A payload of `topic` on robot 1's key (or STATE) with one flaw."""
    payload, float_at = valid(topic, tick, 1)
    b = bytearray(payload)
    if flaw == "short":
        return bytes(b[:5])
    if flaw == "truncated":
        return bytes(b[:-8])
    if flaw == "oversized":
        return bytes(b) + bytes(8)
    if flaw == "version":
        b[0] = P.VERSION + 1
    elif flaw == "kind":
        b[1] = P.Kind.END
    elif flaw == "count":
        struct.pack_into("<H", b, 2, struct.unpack_from("<H", b, 2)[0] + 1)
    elif flaw == "non-finite":
        struct.pack_into("<d", b, float_at, math.nan)
    elif flaw == "id":  # well-formed, robot 2's payload on robot 1's key
        return valid(topic, tick, 2)[0]
    return bytes(b)


def plan(tick: int) -> list[tuple[str, str, bytes]]:
    """(topic, flaw, payload), COPIES of each class, for ticks from `tick` on."""
    sent = []
    for topic in ("act", "sense", "broadcast", "inbox", "telemetry", "state"):
        flaws = [*MALFORMED, *(["id"] if topic != "state" else [])]
        for flaw in flaws:
            if topic == "inbox" and flaw == "non-finite":
                continue
            for k in range(COPIES):
                sent.append((topic, flaw, bad(topic, flaw, tick + 40 + k)))
    sent.append(("act", "ahead", P.encode_act(STEPS - 1, 1, P.LISTENING, 0.1, 0.2)))
    sent.append(("telemetry", "out-of-sequence", telemetry(1, 10_000, 0, 0, 1.0, 1, 1, 1)))
    return sent


def expected(sent: list[tuple[str, str, bytes]]) -> dict[str, dict[str, int]]:
    """What each node must count, from the documented rules (§3, §3.1)."""
    def n(topics: tuple[str, ...], flaws: tuple[str, ...]) -> int:
        return sum(1 for t, f, _ in sent if t in topics and f in flaws)

    return {
        "world": {"malformed": n(("act",), MALFORMED), "foreign": n(("act",), ("id",)),
                  "rejected": n(("act",), ("ahead",))},
        "broker": {"malformed": n(("broadcast", "state"), MALFORMED),
                   "foreign": n(("broadcast",), ("id",)), "rejected": 0},
        "robots-0-1": {"malformed": n(("sense", "inbox"), MALFORMED),
                       "foreign": n(("sense", "inbox"), ("id",)), "rejected": 0},
        "robots-2-3": {"malformed": 0, "foreign": 0, "rejected": 0},
        # the recorder reads TELEMETRY, STATE and, recording, every INBOX's senders
        "recorder": {"malformed": n(("telemetry", "state", "inbox"), MALFORMED),
                     "foreign": n(("telemetry", "inbox"), ("id",)),
                     "rejected": n(("telemetry",), ("out-of-sequence",))},
    }


def test_the_counters_are_the_documented_ones():
    """The code's table of counters is the doc's (§3.1), name by name."""
    doc = (Path(__file__).parents[1] / "docs" / "protocol.md").read_text()
    table = doc[doc.index("### 3.1 The counters"):doc.index("## 4. Flags")]
    names = [line.split("|")[1].strip().strip("`") for line in table.splitlines()
             if line.startswith("| `")]
    assert names == list(account.COUNTERS)


def test_every_bad_payload_lands_in_its_documented_counter_on_every_node(tmp_path: Path) -> None:
    cfg = config_from_dict({
        "run": {"robots": ROBOTS, "steps": STEPS, "seed": 8, "robots_per_process": 2,
                "record_every": 100, "authenticate": False, "message_tags": False,
                "task": "navigation"},
        "world": {"width": 400.0, "height": 300.0},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40},
    })
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarmevo", "run", "--mode", "distributed", "--config", str(conf),
         "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    stats: dict[str, dict] = {}
    try:
        run_id, endpoint = run_router(out)
        keys = P.KeyExprs(run_id)
        session = open_session("client", [endpoint])
        try:
            ticking = threading.Event()
            tick = [0]

            def on_progress(sample) -> None:
                tick[0] = P.decode_progress(sample.payload.to_bytes())[1]["tick"]
                if tick[0] >= 10:
                    ticking.set()

            session.declare_subscriber(keys.progress, on_progress)
            session.declare_subscriber(keys.stats_all, lambda s: stats.__setitem__(
                str(s.key_expr).rsplit("/", 1)[-1], json.loads(s.payload.to_bytes()[8:])))
            assert ticking.wait(60), "the run did not start ticking"
            assert tick[0] < STEPS - 500, "the run is too fast for this test"
            sent = plan(tick[0])
            for topic, _, payload in sent:
                key = keys.state if topic == "state" else keys.robot(1, topic)
                session.put(key, payload, congestion_control=BLOCK)
            _, stderr = proc.communicate(timeout=240)
        finally:
            session.close()
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["records_complete"], summary.get("failure")
    got = {name.replace("0-1", "robots-0-1").replace("2-3", "robots-2-3"): {
        k: body.get(k, 0) for k in ("malformed", "foreign", "rejected")}
        for name, body in stats.items()}
    got["recorder"] = {k: summary[k] - sum(v[k] for v in got.values())
                       for k in ("malformed", "foreign", "rejected")}
    assert got == expected(sent)
    m = summary["messages"]
    injected = {t: sum(1 for topic, _, _ in sent if topic == t) for t in
                ("act", "sense", "broadcast", "inbox", "telemetry", "state")}
    # received counts every payload on arrival, whatever becomes of it
    assert m["act"]["received"] == m["act"]["sent"] + injected["act"]
    assert m["sense"]["received"] == m["sense"]["sent"] + injected["sense"]
    assert m["telemetry"]["received"] == m["telemetry"]["sent"] + injected["telemetry"]
    assert m["broadcast"]["received"] == m["broadcast"]["sent"] + injected["broadcast"]
    assert m["inbox"]["received"] == 2 * (m["inbox"]["sent"] + injected["inbox"])
    assert m["state"]["received"] == 2 * (m["state"]["sent"] + injected["state"])
