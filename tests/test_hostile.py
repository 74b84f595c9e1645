"""Hostile input: garbage published to every key of a running distributed run.

A real run (CLI in a subprocess) is flooded, from a separate zenoh session connected to its
router, with random, truncated, oversized, wrong-version, wrong-kind, wrong-count and
NaN/inf-carrying payloads on every key it uses. END payloads are all malformed (a valid END
would legitimately end the run). The run must complete with intact records and count the
garbage as malformed or foreign.
"""

import json
import math
import shlex
import struct
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh
from swarmevo.analysis.rundir import GENERATION_COLUMNS
from swarmevo.comms import access, runfile
from swarmevo.comms.session import BLOCK, open_session
from swarmevo.robot import node as robot_node
from swarmevo.shared import protocol as P
from swarmevo.shared.tasks import FORAGING

from swarmevo.config import config_from_dict
from tests.helpers import (
    cmdline,
    listening,
    processes_mentioning,
    telemetry,
    wait_for,
)

ROBOTS, STEPS, PER_PROCESS = 6, 2000, 3
NAN_VALUES = (math.nan, math.inf, -math.inf)


def run_endpoint(out: Path) -> tuple[str, str] | None:
    """(router endpoint, run id) from the command line of the run's world process."""
    for pid in processes_mentioning(str(out)):
        args = cmdline(pid)
        if "--listen" in args and "--run-id" in args:
            return args[args.index("--listen") + 1], args[args.index("--run-id") + 1]
    return None


def with_floats(payload: bytes, offset: int, count: int, rng: np.random.Generator) -> bytes:
    """`payload` with some of the `count` float64s at `offset` replaced by NaN or +-inf."""
    b = bytearray(payload)
    for k in rng.choice(count, size=int(rng.integers(1, count + 1)), replace=False):
        struct.pack_into("<d", b, offset + 8 * int(k), NAN_VALUES[int(rng.integers(3))])
    return bytes(b)


class Garbage:
    """Malformed payloads for each key of a run with `n` robots and `genes` genes."""

    def __init__(self, n: int, genes: int, n_sensors: int, rng: np.random.Generator) -> None:
        self.n, self.genes, self.s, self.rng = n, genes, n_sensors, rng

    def valid(self, topic: str, robot: int, tick: int) -> tuple[bytes, int, int]:
        """A well-formed payload and where (offset, count) its float64 fields lie."""
        g = self.genes
        if topic == "sense":
            p = P.Sense(tick, robot, 0, 0, (0.0,) * (self.s + 2)).encode()
            return p, 24, self.s + 2
        if topic == "act":
            return P.encode_act(tick, robot, P.LISTENING, 0.1, 0.2), 16, 2
        if topic == "broadcast":
            return P.encode_broadcast(tick, robot, 0, 1.0, np.zeros(g)), 16, 1 + g
        if topic == "inbox":
            k = int(self.rng.integers(1, 4))
            p = P.Inbox(tick, robot, np.arange(k) % self.n, np.zeros(k, dtype=np.int64),
                        np.ones(k), np.zeros((k, g))).encode()
            return p, 24, 1 + g  # the first row's fitness and genome
        if topic == "telemetry":
            return telemetry(robot, 0, 0, tick, 1.0, robot, 0, 1), 24, 1
        if topic == "lost":  # no floats: its last choices stay well-formed (ids >= N: test_recorder_node)
            ids = np.arange(int(self.rng.integers(1, 4)))
            return P.Lost(tick, ids, ids[::-1]).encode(), 0, 0
        if topic == "state":
            poses = np.zeros((self.n, 3))
            food = np.ones((4, 2))
            p = P.State(tick, np.zeros(self.n, dtype=np.uint8), poses, food).encode()
            return p, 16 + self.n + (-self.n) % 8, 3 * self.n + 8
        raise ValueError(topic)

    def json_like(self, kind: P.Kind, tick: int) -> bytes:
        """A JSON message that must be rejected (END: never a valid one)."""
        r = self.rng
        choice = int(r.integers(6))
        body = json.dumps({"tick": "x", "malformed": "many", "sent": 3, "received": [1],
                           "alive": None, "ticks": math.nan}).encode()
        if choice == 0:
            return P.HEADER.pack(P.VERSION + 1 + int(r.integers(200)), kind, 0, tick) + body
        if choice == 1:
            return P.HEADER.pack(P.VERSION, kind, 0, tick) + b"{\"ticks\": "
        if choice == 2:
            return P.HEADER.pack(P.VERSION, kind, 0, tick) + b"[1, 2, 3]"
        if choice == 3:
            return P.HEADER.pack(P.VERSION, kind, 0, tick) + bytes(r.integers(0, 256, 40,
                                                                             dtype=np.uint8))
        if choice == 4:
            return P.HEADER.pack(P.VERSION, (kind % 9) + 1, 0, tick) + b"{}"
        if kind == P.Kind.END:  # a valid header and a JSON object would be a real END
            return P.HEADER.pack(P.VERSION, kind, 0, tick)[:5]
        return P.HEADER.pack(P.VERSION, kind, 0, tick) + body  # well-formed, wrong types

    def binary(self, topic: str, robot: int, tick: int) -> bytes:
        r = self.rng
        payload, offset, count = self.valid(topic, robot, tick)
        choice = int(r.integers(8))
        if choice == 0:
            return bytes(r.integers(0, 256, int(r.integers(0, 300)), dtype=np.uint8))
        if choice == 1:
            return payload[:int(r.integers(0, len(payload)))]
        if choice == 2:
            extra = int(r.integers(1, 64)) if r.random() < 0.98 else 1 << 20
            return payload + bytes(r.integers(0, 256, extra, dtype=np.uint8))
        if choice == 3:
            return bytes([(P.VERSION + int(r.integers(1, 255))) % 256]) + payload[1:]
        if choice == 4:
            return payload[:1] + bytes([int(r.integers(10, 256))]) + payload[2:]
        if choice == 5:
            return payload[:2] + struct.pack("<H", int(r.integers(0, 65536))) + payload[4:]
        return with_floats(payload, offset, count, r) if count else payload

    def bundle(self, topic: str, robots: range, tick: int) -> bytes:
        """A BUNDLE that does not split, or one whose entries are each garbage of `binary`."""
        r = self.rng
        whole = P.encode_bundle(tick, [self.binary(topic, i, tick) for i in robots])
        choice = int(r.integers(4))
        if choice == 0:
            return P.HEADER.pack(P.VERSION, P.Kind.BUNDLE, int(r.integers(0, 65536)), tick) + \
                bytes(r.integers(0, 256, int(r.integers(0, 300)), dtype=np.uint8))
        if choice == 1:
            return whole[:int(r.integers(0, len(whole)))]
        return whole

    def messages(self, keys: P.KeyExprs, tick: int) -> Iterator[tuple[str, bytes]]:
        """One round over every key of the run (ticks around the current one)."""
        t = max(0, tick + int(self.rng.integers(-2, 4)))
        for i in range(self.n):
            for topic in ("sense", "act", "broadcast", "inbox", "telemetry"):
                yield keys.robot(i, topic), self.binary(topic, i, t)
        for robots in (range(0, 3), range(3, 6)):
            for topic in ("sense", "act", "broadcast"):
                yield keys.bundle(robots[0], robots[-1], topic), self.bundle(topic, robots, t)
        yield keys.robot("x7", "telemetry"), self.binary("telemetry", 1, t)
        yield keys.robot(self.n + 5, "telemetry"), self.binary("telemetry", self.n + 5, t)
        yield keys.state, self.binary("state", 0, t)
        yield keys.lost, self.binary("lost", 0, t)
        yield keys.end, self.json_like(P.Kind.END, t)
        yield keys.progress, self.json_like(P.Kind.PROGRESS, t)
        for name in ("world/world", "broker/broker", "robots/0-2", "robots/3-5", "junk/x"):
            yield f"{keys.root}/stats/{name}", self.json_like(P.Kind.STATS, t)


def external_credential(out: Path) -> access.Credential:
    """The credential of the external robot process the run at `out` waits for."""
    listed = out / "logs" / "external.txt"
    wait_for(lambda: listed.exists(), 60, "logs/external.txt")
    args = shlex.split(listed.read_text().splitlines()[0])
    return access.read_credentials(Path(args[args.index("--credentials") + 1]))[0]


def flood(session: zenoh.Session, run_id: str, genes: int, n_sensors: int,
          done: Callable[[], bool], min_messages: int, as_robot: bool,
          own: dict[str, int] | None = None) -> int:
    """Publish garbage from the run's first tick (every node is up then) until `done()` and at
    least `min_messages` are out; paced by the run's own progress (a round per report seen:
    world/progress, or as_robot, the session of robots 0-2, every 25th SENSE bundle of robots 0-2).
    Returns the number published; `own` counts those put on robots 0-2's SENSE and INBOX keys by
    topic (as_robot: they reach robots 0-2's own subscribers in this session, not the router)."""
    keys = P.KeyExprs(run_id)
    mine = {k for i in range(3) for k in (keys.sense(i), keys.inbox(i))}
    # As robots 0-2's process, garbage on its own SENSE bundle key would reach only its own
    # subscriber (the router drops it: only the world puts there); left out, so `own` stays exact.
    skip = {keys.bundle(0, 2, "sense")} if as_robot else set()
    bundled = {keys.bundle(0, 2, topic) for topic in ("act", "broadcast")}
    credential = as_robot
    tick = [0]
    advanced = threading.Event()

    def on_progress(sample) -> None:
        payload = sample.payload.to_bytes()
        try:
            tick[0] = P.peek_tick(payload) if credential else P.decode_progress(payload)[1]["tick"]
        except P.MalformedMessage:
            return
        if not credential or tick[0] % 25 == 0:  # SENSE comes every tick: a round per 25
            advanced.set()

    garbage = Garbage(ROBOTS, genes, n_sensors, np.random.default_rng(1234))
    sent = 0
    try:
        subscriber = session.declare_subscriber(
            keys.bundle(0, 2, "sense") if credential else keys.progress, on_progress)
        while not (advanced.wait(0.1) or done()):
            pass
        while not done():
            for _ in range(4):
                for key, payload in garbage.messages(keys, tick[0]):
                    if key in skip:
                        continue
                    session.put(key, payload, congestion_control=BLOCK)
                    sent += 1
                    if own is not None and key in mine:
                        topic = key.rsplit("/", 1)[1]
                        own[topic] = own.get(topic, 0) + 1
                    if own is not None and key in bundled:  # at most its header's count of
                        entries = int.from_bytes(payload[2:4], "little")  # entries, any robot
                        own["bundle entries"] = own.get("bundle entries", 0) + max(1, entries)
            session.delete(keys.broadcast(int(garbage.rng.integers(ROBOTS))))
            if sent >= min_messages:
                advanced.clear()
                advanced.wait(1.0)  # enough sent: from now on one burst per progress report
    finally:
        subscriber.undeclare()
    return sent


@pytest.mark.parametrize("security", ["open", "robot-credential"])
def test_garbage_on_every_key_is_counted_and_survived(tmp_path: Path, security: str) -> None:
    """open: no login, no access control, no tags: the garbage reaches every node's decoders.
    robot-credential: the default security, the flood from robots 0-2's own process (external
    robots, hosted by this test on the session that floods: one session per credential): the
    router lets through only what lands on those robots' own keys."""
    open_run = security == "open"
    cfg = config_from_dict({
        "run": {"robots": ROBOTS, "steps": STEPS, "seed": 5, "robots_per_process": PER_PROCESS,
                "selection": "tournament", "record_every": 50, "authenticate": not open_run,
                "message_tags": False},
        "world": {"width": 500.0, "height": 400.0, "food": 40},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40},
    })
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarmevo", "run", "--mode", "distributed", "--config", str(conf),
         "--out", str(out), "--quiet", *([] if open_run else ["--external-robots", "0-2"])],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        found: list[tuple[str, str]] = []
        wait_for(lambda: bool(found.append(run_endpoint(out)) or found[-1]), 60, "the router")
        endpoint, run_id = found[-1]
        wait_for(lambda: listening(endpoint), 60, "the router to listen")
        own: dict[str, int] = {}
        session = open_session("client", [endpoint], **({} if open_run else {
            "credential": external_credential(out)}))
        try:
            hosted = None
            if not open_run:  # this session is robots 0-2's process: it hosts them and floods
                hosted = threading.Thread(target=robot_node.host, args=(
                    session, P.KeyExprs(run_id), runfile.load(out / "config.toml"), [0, 1, 2]),
                    daemon=True)
                hosted.start()
            sent = flood(session, run_id, FORAGING.genome_size, FORAGING.n_sensors,
                         lambda: proc.poll() is not None or not (
                             hosted is None or hosted.is_alive()), min_messages=3000,
                         as_robot=not open_run, own=own)
            _, stderr = proc.communicate(timeout=120)
            if hosted is not None:
                hosted.join(timeout=30)
        finally:
            session.close()
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    assert sent >= 3000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["ticks"] == STEPS and summary["records_complete"]
    assert summary["exit_codes"] == {}
    m = summary["messages"]
    if open_run:  # the garbage reached the decoders (TELEMETRY and STATE count only what
        # decodes as received, the rest as malformed)
        assert summary["malformed"] > 1000
        for k in ("sense", "act", "broadcast", "inbox"):
            assert m[k]["received"] > m[k]["sent"] + 100, k
    else:  # only robots 0-2's ACT, BROADCAST, TELEMETRY and STATS got through the router;
        # what is foreign can only be the entries of its own bundles naming other robots
        assert summary["malformed"] > 300
        assert summary["foreign"] <= own["bundle entries"]
        assert m["sense"]["received"] == m["sense"]["sent"] + own["sense"]
        # the robots' and the recorder's (a recorded run), and what this session put on its own
        assert m["inbox"]["received"] == 2 * m["inbox"]["sent"] + own["inbox"]
        assert m["state"]["received"] == 2 * m["state"]["sent"]
        assert m["act"]["received"] > m["act"]["sent"] + 100
    assert summary["generations_complete"] >= 5
    for log in (out / "logs").iterdir():
        text = log.read_text(errors="replace")
        assert "Traceback" not in text and "rror" not in text, (log.name, text[-2000:])
    lines = (out / "generations.csv").read_text().splitlines()
    assert lines[0] == ",".join(GENERATION_COLUMNS)
    assert len(lines) - 1 == summary["generation_rows"] > 5 * ROBOTS
    seen: dict[int, int] = {}
    for line in lines[1:]:
        robot, gen, start, end, fitness, parent, heard, chosen_rank = line.split(",")[:8]
        r = int(robot)
        assert 0 <= r < ROBOTS and 0 <= int(parent) < ROBOTS and int(heard) >= 1
        assert 1 <= int(chosen_rank) <= int(heard)
        assert int(gen) == seen.get(r, -1) + 1  # no row injected, none skipped
        seen[r] = int(gen)
        assert 0 <= int(start) <= int(end) < STEPS and math.isfinite(float(fitness))
    assert not processes_mentioning(str(out))
