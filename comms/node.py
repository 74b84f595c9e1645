"""The broker node: robot/*/broadcast + world/state in, robot/<id>/inbox out.

Lockstep: tick t is routed once STATE(t) (poses at t) and STATE(t + 1) (flags of t: who
broadcast, who listened) are in, together with every broadcast those flags announce; then every
robot that was listening at t gets one INBOX for t, empty or not, so it knows its deliveries are
complete. Realtime: on each STATE, pending broadcasts are routed at once and only non-empty
inboxes are sent.
"""

import sys
import time
from typing import Any

import numpy as np
import zenoh

from comms import protocol as P
from comms import runfile, streams
from comms.broker import Broker
from comms.config import CommsConfig
from comms.session import Mailbox, is_put, open_session, publisher


def genome_length(task: str) -> int:
    return (P.n_sensors(task) + 3) * 2


class BrokerNode:
    tags = ("broadcast", "state", "end", "alive-world")

    def __init__(self, session: zenoh.Session, keys: P.Keys, doc: dict, mailbox: Mailbox) -> None:
        run = doc["run"]
        self.session, self.keys = session, keys
        self.n = int(run["robots"])
        self.steps = int(run["steps"])
        self.lockstep = run.get("clock", "lockstep") == "lockstep"
        self.deadline_s = float(run.get("deadline_s", 2.0))
        self.genes = genome_length(run["task"])
        self.core = Broker(CommsConfig(**doc["comms"]), self.n, self.genes,
                           streams.broker_rng(int(run["seed"])))
        self.pending: dict[int, dict[int, P.Broadcast]] = {}
        self.poses: dict[int, np.ndarray] = {}
        self.flags: dict[int, np.ndarray] = {}
        self.next_tick = 0
        self.missing = self.malformed = self.foreign = 0
        self.sent = {"inbox": 0}
        self.received = {"broadcast": 0, "state": 0}
        self.ended = False
        self.world_gone = False
        self._waiting_since: float | None = None
        self.inbox_pubs: dict[int, zenoh.Publisher] = {}
        self.stats_pub = publisher(session, keys.stats("broker", "broker"))
        self.subs = [mailbox.subscribe(session, keys.broadcast("*"), "broadcast"),
                     mailbox.subscribe(session, keys.state, "state"),
                     mailbox.subscribe(session, keys.end, "end"),
                     mailbox.watch(session, keys.alive("world"), "alive-world")]

    def handle(self, tag: str, key: str, payload: bytes, kind: Any) -> None:
        try:
            if tag == "broadcast":
                self._on_broadcast(key, payload)
            elif tag == "state":
                self._on_state(P.State.decode(payload))
            elif tag == "end":
                P.decode_json(payload, P.Kind.END)
                self.ended = True
            elif tag == "alive-world" and not is_put(kind):
                self.world_gone = True
        except P.MalformedMessage:
            self.malformed += 1

    def _on_broadcast(self, key: str, payload: bytes) -> None:
        rid = self.keys.robot_id(key)
        b = P.Broadcast.decode(payload)
        self.received["broadcast"] += 1
        if b.sender != rid or rid >= self.n:
            self.foreign += 1
            return
        if b.genome.size != self.genes or not np.all(np.isfinite(b.genome)) \
                or not np.isfinite(b.fitness):
            self.malformed += 1
            return
        if self.lockstep and b.tick < self.next_tick:
            return
        self.pending.setdefault(b.tick if self.lockstep else 0, {})[b.sender] = b
        if self.lockstep:
            self._route_ready()

    def _on_state(self, s: P.State) -> None:
        if s.flags.size != self.n:
            self.malformed += 1
            return
        self.received["state"] += 1
        self.poses[s.tick] = s.poses[:, :2].copy()
        if s.tick >= 1:
            self.flags[s.tick - 1] = s.flags
        if self.lockstep:
            self._route_ready()
        else:
            self._route_realtime(s)

    def poll(self) -> None:
        if self.lockstep:
            self._route_ready()

    def _route_ready(self) -> None:
        while self.next_tick in self.flags and self.next_tick in self.poses:
            t = self.next_tick
            f = self.flags[t]
            counted = (f & P.ACT_RECEIVED) != 0
            broadcasting = counted & ((f & P.BROADCAST_SENT) != 0)
            got = self.pending.get(t, {})
            missing = [i for i in np.flatnonzero(broadcasting) if i not in got]
            if missing:
                now = time.monotonic()
                if self._waiting_since is None:
                    self._waiting_since = now
                if now - self._waiting_since < self.deadline_s:
                    return
                self.missing += len(missing)
                broadcasting[missing] = False
            self._waiting_since = None
            listening = counted & ((f & P.LISTENING) != 0)
            self._route(t, broadcasting, got, self.poses[t], listening, every_listener=True)
            self.pending.pop(t, None)
            self.poses.pop(t, None)
            self.flags.pop(t, None)
            self.next_tick = t + 1

    def _route_realtime(self, s: P.State) -> None:
        got = self.pending.pop(0, {})
        broadcasting = np.zeros(self.n, dtype=bool)
        broadcasting[list(got)] = True
        listening = (s.flags & P.LISTENING) != 0
        self._route(s.tick, broadcasting, got, s.poses[:, :2], listening, every_listener=False)
        self.poses.pop(s.tick, None)
        self.flags.clear()

    def _route(self, t: int, broadcasting: np.ndarray, got: dict[int, P.Broadcast],
               positions: np.ndarray, listening: np.ndarray, every_listener: bool) -> None:
        generation = np.zeros(self.n, dtype=np.int64)
        fitness = np.zeros(self.n)
        genomes = np.zeros((self.n, self.genes))
        for i, b in got.items():
            if broadcasting[i]:
                generation[i], fitness[i], genomes[i] = b.generation, b.fitness, b.genome
        d = self.core.route(t, broadcasting, generation, fitness, genomes, positions, listening)
        receivers = np.flatnonzero(listening) if every_listener else np.unique(d.receivers)
        for r in receivers:
            rows = d.receivers == r
            msg = P.Inbox(t, int(r), d.senders[rows], d.generations[rows], d.fitness[rows],
                          d.genomes[rows])
            self._inbox_pub(int(r)).put(msg.encode())
            self.sent["inbox"] += 1

    def _inbox_pub(self, r: int) -> zenoh.Publisher:
        pub = self.inbox_pubs.get(r)
        if pub is None:
            pub = self.inbox_pubs[r] = publisher(self.session, self.keys.inbox(r))
        return pub

    @property
    def done(self) -> bool:
        return self.world_gone or (self.ended and (not self.lockstep or self.next_tick >= self.steps))

    def stats(self) -> dict:
        c = self.core
        return {"role": "broker", "broadcasts": c.broadcasts, "deliveries": c.deliveries,
                "lost": c.lost, "missing_broadcasts": self.missing, "malformed": self.malformed,
                "foreign": self.foreign, "sent": self.sent, "received": self.received}

    def finish(self) -> None:
        self.stats_pub.put(P.encode_json(P.Kind.STATS, self.next_tick, self.stats()))


def main(argv: list[str] | None = None) -> int:
    args = runfile.node_parser("python -m comms", "The comms broker node.").parse_args(argv)
    runfile.exit_on_sigterm()
    doc = runfile.load(args.config)
    keys = P.Keys(args.run_id)
    session = open_session("client", args.connect, config_file=args.zenoh_config)
    try:
        mailbox = Mailbox()
        node = BrokerNode(session, keys, doc, mailbox)
        token = session.liveliness().declare_token(keys.alive("broker"))
        end_wait: float | None = None
        while not node.done:
            item = mailbox.get(0.05)
            if item is None:
                node.poll()
            else:
                node.handle(*item)
            if node.ended and end_wait is None:
                end_wait = time.monotonic() + 10.0
            if end_wait is not None and time.monotonic() > end_wait:
                print("broker: the last ticks never completed", file=sys.stderr)
                break
        if not node.world_gone:
            node.finish()
            time.sleep(0.1)
        token.undeclare()
        return 0
    finally:
        session.close()
