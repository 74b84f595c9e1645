"""The robot node: hosts robots --ids (default one) on their own keys; a process of several
contiguous robots a..b exchanges their messages of a tick as bundles on robots/<a>-<b>/... instead
(comms/bundle.py).

Per tick t, once SENSE(t) has arrived for every hosted robot, and (lockstep) the INBOX for t - 1
of every robot whose SENSE says it was listening then and its command was counted: take the
deliveries, step the batch, publish TELEMETRY for finished generations, BROADCAST for evaluating
robots, then ACT for every robot, with flags saying what was sent.
"""

import os
import signal
import time
from functools import partial
from typing import Any

import numpy as np
import zenoh
from swarmevo.comms import auth, bundle, runfile
from swarmevo.comms.account import Account
from swarmevo.comms.session import Mailbox, is_put, publisher, router_lost
from swarmevo.robot.config import SMALL_PROCESS, RobotConfig
from swarmevo.robot.medea import RobotBatch
from swarmevo.shared import faults, random_streams
from swarmevo.shared import protocol as P
from swarmevo.shared.runconfig import RunConfig
from swarmevo.world.config import WorldConfig

NEED_INBOX = P.ACT_RECEIVED | P.LISTENING | P.BROKER_UP
_NO_INBOX: dict = {}


def parse_ids(text: str) -> list[int]:
    """'0-9', '3', '1,4,7-9' -> sorted unique ids."""
    ids: set[int] = set()
    for part in text.split(","):
        a, sep, b = part.strip().partition("-")
        if not a.isdigit() or (sep and not b.isdigit()):
            raise ValueError(f"--ids {text!r}: expected ids like 0-9 or 1,4,7-9")
        ids.update(range(int(a), int(b) + 1) if sep else [int(a)])
    return sorted(ids)


def receive(batch: RobotBatch, inboxes: list[P.Inbox]) -> None:
    """The deliveries of some INBOX messages into the batch, in one call."""
    inboxes = [m for m in inboxes if m.senders.size]
    if inboxes:
        batch.receive(
            np.concatenate([np.full(m.senders.size, m.receiver, dtype=np.int64) for m in inboxes]),
            np.concatenate([m.senders for m in inboxes]),
            np.concatenate([m.generations for m in inboxes]),
            np.concatenate([m.fitness for m in inboxes]),
            np.concatenate([m.genomes for m in inboxes]))


def warm(run: RunConfig, robot: RobotConfig, world: WorldConfig | None, rid: int) -> RobotBatch:
    """Load (or compile) every kernel a compiled batch's tick calls, before a node's robots say
    they are up, so that the world's clock waits for it: a kernel compiled during a lockstep
    run makes the whole process miss the world's deadline (on a cold numba cache the main job
    was late at its first tick and again at its first deliveries, and its records differed from
    a warm run's). A throwaway batch of robot `rid` on a generator of its own steps one SENSE
    and takes one INBOX through the node's own decoders and `receive`, so the kernels see the
    run's types. Returns the throwaway batch."""
    spare = RobotBatch([rid], run.task, run.selection, robot, [np.random.default_rng(0)],
                       run.robots, compiled=True, world=world)
    r = np.array([rid])
    sense = P.Sense.decoder(spare.n_sensors)(P.encode_senses(
        0, r, np.zeros(1, dtype=np.uint8), np.zeros(1, dtype=np.int64),
        np.zeros((1, spare.n_sensors)), np.zeros((1, 2)))[0])
    spare.step_rows(0, [sense.readings], [sense.collected])
    receive(spare, [P.Inbox.decode(P.encode_inboxes(
        0, r, r, r, np.zeros(1, dtype=np.int64), np.zeros(1), np.zeros((1, spare.n_genes)))[0])])
    return spare


class RobotNode:
    def __init__(self, session: zenoh.Session, keys: P.KeyExprs, run: RunConfig,
                 robot: RobotConfig, mailbox: Mailbox, ids: list[int], incarnation: int = 0,
                 signing: auth.MacKeys | None = None, world: WorldConfig | None = None) -> None:
        self.session, self.keys, self.mailbox = session, keys, mailbox
        self.ids = ids
        n = run.robots
        if not ids or ids[-1] >= n:
            raise ValueError(f"--ids must be within 0..{n - 1}")
        self.lockstep = run.lockstep
        self.batch = RobotBatch(ids, run.task, run.selection, robot,
                                [random_streams.robot_rng(run.seed, i, incarnation) for i in ids], n,
                                compiled=len(ids) > SMALL_PROCESS, world=world)
        self.incarnation = incarnation
        self.crash_at = None
        """The tick this process crashes at, before acting (shared/faults.py; one robot a
        process)."""
        if run.crash_rate > 0:
            if len(ids) != 1:
                raise ValueError("--ids: one robot a process with run.crash_rate > 0")
            schedule = faults.lives(run, ids[0])
            if incarnation >= len(schedule):
                raise ValueError(f"--incarnation {incarnation}: robot {ids[0]} has "
                                 f"{len(schedule)} lives in this run's crash schedule")
            self.crash_at = schedule[incarnation].crash
        self._keys = [signing(r) for r in ids] if signing else None
        self.local = {r: i for i, r in enumerate(ids)}
        self.senses: dict[int, list[P.Sense | None]] = {}
        self.inboxes: dict[int, dict[int, P.Inbox]] = {}
        self.account = Account(received=("sense", "inbox", "bundle"),
                               sent=("act", "broadcast", "telemetry", "bundle"))
        self.sent, self.received = self.account.sent, self.account.received
        self.steps = run.steps
        self._listened_last: list[int] = []  # the robots listening at tick steps - 1
        self.ended = self.world_gone = False
        self.last_tick = -1
        self.dropped_ticks = 0
        first, last = ids[0], ids[-1]
        self.bundled = len(ids) > 1 and ids == list(range(first, last + 1))
        """A process of contiguous robots a..b (more than one) speaks in bundles (comms/bundle.py):
        its ACTs and BROADCASTs of a tick go as one message each, and it hears its SENSEs on
        robots/<a>-<b>/sense too."""
        if self.bundled:
            self.act_pubs = [publisher(session, keys.bundle(first, last, "act"))]
            self.broadcast_pubs = [publisher(session, keys.bundle(first, last, "broadcast"))]
        else:
            self.act_pubs = [publisher(session, keys.act(r)) for r in ids]
            self.broadcast_pubs = [publisher(session, keys.broadcast(r)) for r in ids]
        self.telemetry_pubs = [publisher(session, keys.telemetry(r)) for r in ids]
        self.stats_pub = publisher(session, keys.stats("robots", f"{ids[0]}-{ids[-1]}"))
        self._decode_sense = P.Sense.decoder(self.batch.n_sensors)
        self._missing: dict[int, int] = {}
        self._complete: list[int] = []
        self._genomes: list[tuple[int, bytes]] = [(-1, b"")] * len(ids)
        self.subs = [s for i, r in enumerate(ids) for s in (
            mailbox.subscribe_payload(session, keys.sense(r), partial(self._on_sense, i)),
            mailbox.subscribe_payload(session, keys.inbox(r), partial(self._on_inbox, i)))]
        if self.bundled:
            unbundle = bundle.Unbundler(keys, "sense", n, self.account)
            sense_key = keys.bundle(first, last, "sense")

            def on_senses(payload: bytes) -> None:
                for rid, entry in unbundle(sense_key, payload):
                    self._on_sense(self.local[rid], entry)

            self.subs.append(mailbox.subscribe_payload(session, sense_key, on_senses))
        self.subs += [mailbox.subscribe(session, keys.end, "end"),
                      mailbox.watch(session, keys.alive("world"), "alive-world")]
        if self.batch.compiled:
            warm(run, robot, world, ids[0])
        # Declared after the subscribers, so whoever sees a token can already reach the robot.
        self.tokens = [session.liveliness().declare_token(keys.alive("bundle", f"{first}-{last}"))
                       ] if self.bundled else []
        self.tokens += [session.liveliness().declare_token(keys.alive("robot", r)) for r in ids]
        self.tokens.append(session.liveliness().declare_token(
            keys.alive("robots", f"{ids[0]}-{ids[-1]}")))

    def handle(self, tag: str, key: str, payload: bytes, kind: Any) -> None:
        try:
            if tag == "end":
                P.decode_json(payload, P.Kind.END)
                self.ended = True
                self.mailbox.lock.notify_all()
            elif tag == "alive-world" and not is_put(kind):
                self.world_gone = True
                self.mailbox.lock.notify_all()
        except P.MalformedMessage:
            self.account.malformed += 1

    def _on_sense(self, i: int, payload: bytes) -> None:
        """Decoded at once (protocol.Sense.decoder: no numpy, this is the hot path of a
        process); the batch steps when every hosted robot's SENSE for the tick is in."""
        self.received["sense"] += 1
        try:
            m = self._decode_sense(payload)
        except P.MalformedMessage:
            self.account.malformed += 1
            return
        if m.robot != self.ids[i]:
            self.account.foreign += 1
            return
        tick = m.tick
        if tick <= self.last_tick:
            return
        slots = self.senses.get(tick)
        if slots is None:
            slots = self.senses[tick] = [None] * len(self.ids)
            self._missing[tick] = len(self.ids)
        if slots[i] is None:
            left = self._missing[tick] = self._missing[tick] - 1
            if left == 0:
                self._complete.append(tick)
        slots[i] = m
        self._step_ready()

    def _on_inbox(self, i: int, payload: bytes) -> None:
        self.received["inbox"] += 1
        try:
            m = P.Inbox.decode(payload)
        except P.MalformedMessage:
            self.account.malformed += 1
            return
        if m.receiver != self.ids[i]:
            self.account.foreign += 1
            return
        if self.lockstep:
            if m.tick >= self.last_tick:
                self.inboxes.setdefault(m.tick, {})[m.receiver] = m
                self._step_ready()
        else:
            self._receive([m])

    def _step_ready(self) -> None:
        complete = self._complete
        while complete:
            t = min(complete) if self.lockstep else max(complete)
            senses = self.senses[t]
            if self.lockstep:
                inbox = self.inboxes.get(t - 1, _NO_INBOX)
                waiting = False
                for m in senses:
                    if m.flags & NEED_INBOX == NEED_INBOX and m.robot not in inbox:
                        waiting = True
                        break
                if waiting:
                    if t == max(complete):
                        return
                    # The world moved on without our command for t (a broker that died
                    # before sending INBOX(t - 1)): drop t, act on the newer tick.
                    self.dropped_ticks += 1
                    self.inboxes.pop(t - 1, None)
                    del self.senses[t]
                    del self._missing[t]
                    complete.remove(t)
                    continue
                if inbox:
                    self._receive([inbox[r] for r in self.ids if r in inbox])
                    del self.inboxes[t - 1]
            for old in [k for k in self.senses if k <= t]:
                del self.senses[old]
                del self._missing[old]
            self.dropped_ticks += sum(1 for k in complete if k < t)  # realtime: older ones
            complete[:] = [k for k in complete if k > t]
            self._step(t, senses)

    def _receive(self, inboxes: list[P.Inbox]) -> None:
        receive(self.batch, inboxes)

    def _step(self, t: int, senses: list[P.Sense]) -> None:
        if self.crash_at is not None and t >= self.crash_at:
            os.kill(os.getpid(), signal.SIGKILL)  # the scheduled crash (shared/faults.py)
        b = self.batch
        finished = b.step_rows(t, [m.readings for m in senses], [m.collected for m in senses])
        self.last_tick = t
        keys = self._keys
        done = set()
        for r in finished:
            i = self.local[r.robot]
            auth.put(self.telemetry_pubs[i],
                     P.Telemetry(r, self.incarnation).encode(),
                     None if keys is None else keys[i])
            done.add(i)
        self.sent["telemetry"] += len(finished)
        actions, generation, fitness, broadcasting, receiving = b.outputs()
        acts, broadcasts = [], []
        for i, r in enumerate(self.ids):
            if broadcasting[i]:
                broadcasts.append(P.encode_broadcast_raw(
                    t, r, generation[i], fitness[i], self._genome_bytes(i, generation[i])))
                flags = P.BROADCAST_SENT
            else:
                flags = P.LISTENING if receiving[i] else 0
            if i in done:
                flags |= P.GENERATION_DONE
            action = actions[i]
            acts.append(P.encode_act(t, r, flags, action[0], action[1]))
        self._publish(t, broadcasts, broadcasting, self.broadcast_pubs)
        self._publish(t, acts, None, self.act_pubs)
        self.sent["broadcast"] += len(broadcasts)
        self.sent["act"] += len(acts)
        if t == self.steps - 1:
            self._listened_last = [r for i, r in enumerate(self.ids) if receiving[i]]

    def _publish(self, t: int, payloads: list[bytes], among: Any, pubs: list) -> None:
        """Robot payloads of tick t, in id order: as one BUNDLE, or each on its robot's key
        (`among`: which robots they are of, a mask over the hosted robots; None: all)."""
        keys = self._keys
        index = range(len(self.ids)) if among is None else [i for i, m in enumerate(among) if m]
        if not self.bundled:
            for i, payload in zip(index, payloads, strict=True):
                auth.put(pubs[i], payload, None if keys is None else keys[i])
        elif payloads:
            bundle.put(pubs[0], t, payloads, None if keys is None else [keys[i] for i in index])
            self.sent["bundle"] += 1

    def _genome_bytes(self, i: int, generation: int) -> bytes:
        """Robot i's genome as BROADCAST carries it, encoded once per generation."""
        cached = self._genomes[i]
        if cached[0] != generation:
            cached = self._genomes[i] = (generation, P.genome_bytes(self.batch.genomes[i]))
        return cached[1]

    def stats(self) -> dict:
        stats = {"role": "robots", "ids": [self.ids[0], self.ids[-1]], "robots": len(self.ids),
                 "last_tick": self.last_tick, "dropped_ticks": self.dropped_ticks,
                 **self.account.stats()}
        stats["rejected"] += self.batch.rejected  # the INBOX rows its robots refused (§12.6)
        return stats

    def final_inboxes_in(self) -> bool:
        """Lockstep: INBOX(steps - 1) has come for each hosted robot that listened at its step
        steps - 1 (it may come after END, from a separate broker)."""
        if not self.lockstep or self.last_tick != self.steps - 1:
            return True
        got = self.inboxes.get(self.steps - 1, _NO_INBOX)
        return all(r in got for r in self._listened_last)


def main(argv: list[str] | None = None) -> int:
    p = runfile.node_parser("python -m swarmevo.robot", "Robot node: hosts one or more robots.")
    p.add_argument("--ids", default="0", help="robot ids to host, e.g. 0-9 (default 0)")
    p.add_argument("--incarnation", type=int, default=0,
                   help="0 for the run's first robots; k > 0 for the k-th restart (a fresh genome)")
    args = p.parse_args(argv)
    try:
        ids = parse_ids(args.ids)
    except ValueError as e:
        p.exit(2, f"{p.prog}: {e}\n")

    def check(config: dict) -> None:
        n = config["run"].robots
        if not ids or ids[-1] >= n:
            raise ValueError(f"--ids {args.ids!r}: allowed: ids within 0..{n - 1} (run.robots = {n})")

    config, keys, session = runfile.join(p, args, bounded_output=len(ids) <= SMALL_PROCESS,
                                         check=check)
    try:
        host(session, keys, config, ids, args.incarnation, auth.MacKeys.load(args.secret_file))
        time.sleep(0.05)
        return 0
    finally:
        session.close()


def host(session: zenoh.Session, keys: P.KeyExprs, config: dict, ids: list[int],
         incarnation: int = 0, signing: auth.MacKeys | None = None) -> RobotNode:
    """Host robots `ids` on an open session until END (then publish STATS) or until the world
    is gone; the node, for its counters."""
    mailbox = Mailbox(direct=True)
    with mailbox.lock:
        node = RobotNode(session, keys, config["run"], config["robot"], mailbox, ids,
                         incarnation, signing, config["world"])
        mailbox.start(lambda item: node.handle(*item))
        while not (node.ended or node.world_gone):
            if not mailbox.lock.wait(0.5) and router_lost(session):
                node.world_gone = True
        until = time.monotonic() + P.FINAL_INBOX_WAIT_S
        while node.ended and not node.final_inboxes_in() and time.monotonic() < until:
            mailbox.lock.wait(0.05)
        if node.ended:
            node.stats_pub.put(P.encode_json(P.Kind.STATS, max(0, node.last_tick),
                                             node.stats()))
    return node
