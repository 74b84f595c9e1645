"""The broker node (`python -m swarmevo.comms.broker_node`): robot/*/broadcast (and bundles of them,
robots/*/broadcast) + world/state in, robot/<id>/inbox out.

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
from swarmevo.comms import auth, bundle, runfile
from swarmevo.comms.account import Account
from swarmevo.comms.broker import Broker
from swarmevo.comms.config import CommsConfig
from swarmevo.comms.session import Inflow, Mailbox, is_put, publisher, router_lost
from swarmevo.shared import protocol as P
from swarmevo.shared import random_streams, tasks
from swarmevo.shared.runconfig import RunConfig


class BrokerNode:
    tags = ("state", "rejected", "end", "alive-world")

    def __init__(self, session: zenoh.Session, keys: P.KeyExprs, run: RunConfig,
                 comms: CommsConfig, mailbox: Mailbox, signing: auth.MacKeys | None = None) -> None:
        self.session, self.keys = session, keys
        self.lock = mailbox.lock
        self.n = run.robots
        self.steps = run.steps
        self.lockstep = run.lockstep
        self.deadline_s = run.deadline_s
        self.genes = tasks.task(run.task).genome_size
        self.core = Broker(comms, self.n, self.genes, random_streams.broker_rng(run.seed))
        self.pending: dict[int, dict[int, bytes]] = {}
        self.poses: dict[int, np.ndarray] = {}
        self.flags: dict[int, np.ndarray] = {}
        self.next_tick: int | None = None
        self.missing = 0
        self.account = Account(received=("broadcast", "state", "bundle"), sent=("inbox",))
        self.sent, self.received = self.account.sent, self.account.received
        self.ended = False
        self.world_gone = False
        self._waiting_since: float | None = None
        self.inbox_pubs: dict[int, zenoh.Publisher] = {}
        self.stats_pub = publisher(session, keys.stats("broker", "broker"))
        self._generation = np.zeros(self.n, dtype=np.int64)
        self._fitness = np.zeros(self.n)
        self._genomes = np.zeros((self.n, self.genes))
        self.broadcasts = Inflow(session, keys.broadcast("*"), 64 * self.n + 1024)
        self.bundles = Inflow(session, keys.bundle("*", topic="broadcast"), 4 * self.n + 64)
        self._sender_by_key = {keys.broadcast(i): i for i in range(self.n)}
        self._robot_keys = [signing(i) for i in range(self.n)] if signing else None
        self._unbundle = bundle.Unbundler(keys, "broadcast", self.n, self.account,
                                          self._robot_keys.__getitem__ if signing else None)
        # a recorded run: the pairs lost in each recorded window, for the recorder (P.Lost)
        self.record_every = run.record_every if run.record else 0
        if self.record_every:
            self._lost = np.zeros((self.n, self.n), dtype=bool)
            self.lost_pub = publisher(session, keys.lost)
            self.sent["lost"] = 0
        self.subs = [self.broadcasts.subscriber, self.bundles.subscriber,
                     mailbox.subscribe(session, keys.state, "state",
                                       auth.checker(signing.world()) if signing else None),
                     mailbox.subscribe(session, keys.end, "end"),
                     mailbox.watch(session, keys.alive("world"), "alive-world")]

    def take_broadcasts(self) -> None:
        """Broadcasts wait in a zenoh channel (no Python call per message in the receiving
        thread) and are taken here, when a tick is about to be routed: one tight loop, since
        ~N of them come every tick. Each is kept raw in its tick's slot until that tick is
        routed, then decoded with the others at once."""
        sender_of, keys, verify = self._sender_by_key, self._robot_keys, auth.verify
        taken = forged = 0
        checked = []
        for key, payload, tag in self.broadcasts.drain():
            taken += 1
            rid = sender_of.get(key)
            if rid is None:  # a key of no robot of the run
                forged += 1
            elif keys is not None and (tag is None or not verify(keys[rid], payload, tag)):
                forged += 1
            else:
                checked.append((rid, payload))
        for key, payload, tag in self.bundles.drain():
            got = self._unbundle(key, payload, tag)
            taken += len(got)
            checked += got
        self.received["broadcast"] += taken
        self.account.foreign += forged
        self._hold(checked)

    def _hold(self, broadcasts: list[tuple[int, bytes]]) -> None:
        """Each (sender, payload) whose key and tag are its sender's, in its tick's slot."""
        pending, lockstep, floor, peek = self.pending, self.lockstep, self.next_tick or 0, P.peek_tick
        malformed = 0
        for rid, payload in broadcasts:
            tick = peek(payload)
            if tick < 0:
                malformed += 1
                continue
            if not lockstep:
                tick = 0
            elif tick < floor:  # for a tick already routed: checked, then dropped
                self.account.count(self._verdict(rid, payload))
                continue
            slot = pending.get(tick)
            if slot is None:
                slot = pending[tick] = {}
            old = slot.get(rid)
            if old is None:
                slot[rid] = payload
            else:
                self._settle(slot, rid, old, payload)
        self.account.malformed += malformed

    def handle(self, tag: str, key: str, payload: bytes, kind: Any) -> None:
        try:
            if tag == "state":
                self.received["state"] += 1
                self._on_state(P.State.decode(payload))
            elif tag == "rejected":  # a STATE not from the world
                self.received["state"] += 1
                self.account.foreign += 1
            elif tag == "end":
                P.decode_json(payload, P.Kind.END)
                self.ended = True
            elif tag == "alive-world" and not is_put(kind):
                self.world_gone = True
        except P.MalformedMessage:
            self.account.malformed += 1
        self.lock.notify_all()

    def _settle(self, slot: dict[int, bytes], rid: int, old: bytes, new: bytes) -> None:
        """A second payload in robot rid's slot. The one kept is valid if either is; each one
        let go is counted once: by its verdict, or, if valid, as rejected (lockstep: the first
        BROADCAST(t) counts) or not at all (realtime: the newer one replaces the older)."""
        v_old, v_new = self._verdict(rid, old), self._verdict(rid, new)
        if v_old is None and v_new is None:
            if self.lockstep:
                self.account.rejected += 1
            else:
                slot[rid] = new
            return
        if v_old is not None:
            self.account.count(v_old)
            if v_new is None:
                slot[rid] = new
            else:
                self.account.count(v_new)
                del slot[rid]
        else:
            self.account.count(v_new)

    def _verdict(self, rid: int, payload: bytes) -> str | None:
        """None for a valid BROADCAST of robot rid; else the counter it goes to."""
        try:
            b = P.Broadcast.decode(payload, self.genes)
        except P.MalformedMessage:
            return "malformed"
        return None if b.sender == rid else "foreign"

    def _decode_broadcasts(self, got: dict[int, bytes], wanted: np.ndarray) -> np.ndarray:
        """Check every payload of a slot (the verdicts counted); fill generation/fitness/genomes
        rows of the valid ones `wanted` announces (a valid one it does not announce is of a late
        robot: dropped); returns who broadcast."""
        senders = sorted(got)
        rec, index = P.decode_broadcasts([got[i] for i in senders], self.genes)
        ids = np.asarray(senders, dtype=np.int64)[index]
        ok = rec["sender"] == ids
        self.account.foreign += int((~ok).sum())
        self.account.malformed += len(senders) - len(index)
        ok &= wanted[ids]
        ids = ids[ok]
        self._generation[ids] = rec["generation"][ok]
        self._fitness[ids] = rec["fitness"][ok]
        self._genomes[ids] = rec["genome"][ok]
        broadcasting = np.zeros(self.n, dtype=bool)
        broadcasting[ids] = True
        return broadcasting

    def _on_state(self, s: P.State) -> None:
        if s.flags.size != self.n:
            self.account.malformed += 1
            return
        self.take_broadcasts()
        if self.next_tick is None:  # routing starts at the first tick seen (a restarted broker)
            self.next_tick = s.tick
        self.poses[s.tick] = s.poses[:, :2].copy()
        if s.tick >= 1:
            self.flags[s.tick - 1] = s.flags
        if self.lockstep:
            self._route_ready()
        else:
            self._route_realtime(s)

    def poll(self) -> None:
        self.take_broadcasts()
        if self.lockstep:
            self._route_ready()

    def _route_ready(self) -> None:
        while self.next_tick in self.flags and self.next_tick in self.poses:
            t = self.next_tick
            f = self.flags[t]
            counted = (f & P.ACT_RECEIVED) != 0
            broadcasting = counted & ((f & P.BROADCAST_SENT) != 0)
            got = self.pending.get(t, {})
            missing = [i for i in np.flatnonzero(broadcasting).tolist() if i not in got]
            if missing:
                now = time.monotonic()
                if self._waiting_since is None:
                    self._waiting_since = now
                if now - self._waiting_since < self.deadline_s:
                    return
                self.missing += len(missing)
            self._waiting_since = None
            broadcasting = self._decode_broadcasts(got, broadcasting)
            listening = counted & ((f & P.LISTENING) != 0)
            self._route(t, broadcasting, self.poses[t], listening, every_listener=True)
            self.pending.pop(t, None)
            self.poses.pop(t, None)
            self.flags.pop(t, None)
            self.next_tick = t + 1

    def _route_realtime(self, s: P.State) -> None:
        got = self.pending.pop(0, {})
        broadcasting = self._decode_broadcasts(got, np.ones(self.n, dtype=bool))
        listening = (s.flags & P.LISTENING) != 0
        self._route(s.tick, broadcasting, s.poses[:, :2], listening, every_listener=False)
        self.poses.pop(s.tick, None)
        self.flags.clear()

    def _route(self, t: int, broadcasting: np.ndarray, positions: np.ndarray,
               listening: np.ndarray, every_listener: bool) -> None:
        d = self.core.route(t, broadcasting, self._generation, self._fitness, self._genomes,
                            positions, listening)
        receivers = np.flatnonzero(listening) if every_listener else np.unique(d.receivers)
        payloads = P.encode_inboxes(t, receivers, d.receivers, d.senders, d.generations,
                                    d.fitness, d.genomes)
        for r, payload in zip(receivers.tolist(), payloads, strict=True):
            self._inbox_pub(r).put(payload)
        self.sent["inbox"] += len(payloads)
        if self.record_every:
            self._report_lost(t)

    def _report_lost(self, t: int) -> None:
        """Note tick t's dropped pairs; after the last tick of a recorded window (the ticks before a
        recorded tick) or of the run, send the window's distinct pairs, if any."""
        senders, receivers = self.core.lost_pairs
        if senders.size:
            self._lost[senders, receivers] = True
        if (t + 1) % self.record_every == 0 or t + 1 >= self.steps:
            senders, receivers = np.nonzero(self._lost)
            if senders.size:
                self._lost[senders, receivers] = False
                for payload in P.encode_lost(t, senders, receivers):
                    self.lost_pub.put(payload)
                    self.sent["lost"] += 1

    def _inbox_pub(self, r: int) -> zenoh.Publisher:
        pub = self.inbox_pubs.get(r)
        if pub is None:
            pub = self.inbox_pubs[r] = publisher(self.session, self.keys.inbox(r))
        return pub

    def caught_up(self, ticks: int) -> bool:
        return not self.lockstep or (self.next_tick or 0) >= ticks

    @property
    def done(self) -> bool:
        return self.world_gone or (self.ended and (not self.lockstep or (self.next_tick or 0) >= self.steps))

    def stats(self) -> dict:
        c = self.core
        return {"role": "broker", "broadcasts": c.broadcasts, "deliveries": c.deliveries,
                "lost": c.lost, "missing_broadcasts": self.missing, **self.account.stats()}

    def finish(self) -> None:
        """Check what is still pending (never routed: counted by verdict), publish STATS."""
        self.take_broadcasts()
        for slot in self.pending.values():
            self._decode_broadcasts(slot, np.zeros(self.n, dtype=bool))
        self.pending.clear()
        self.stats_pub.put(P.encode_json(P.Kind.STATS, self.next_tick or 0, self.stats()))


def main(argv: list[str] | None = None) -> int:
    parser = runfile.node_parser("python -m swarmevo.comms.broker_node", "The comms broker node.")
    args = parser.parse_args(argv)
    config, keys, session = runfile.join(parser, args)
    try:
        mailbox = Mailbox(direct=True)
        with mailbox.lock:
            node = BrokerNode(session, keys, config["run"], config["comms"], mailbox,
                              auth.MacKeys.load(args.secret_file))
            mailbox.start(lambda item: node.handle(*item))
            token = session.liveliness().declare_token(keys.alive("broker"))
            end_wait: float | None = None
            while not node.done:
                if not mailbox.lock.wait(0.05):
                    node.poll()
                    if router_lost(session):
                        node.world_gone = True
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


if __name__ == "__main__":
    sys.exit(main())
