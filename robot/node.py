"""The robot node: hosts robots --ids (default one) on their own keys.

Per tick t, once SENSE(t) has arrived for every hosted robot, and (lockstep) the INBOX for t - 1
of every robot whose SENSE says it was listening then and its command was counted: take the
deliveries, step the batch, publish TELEMETRY for finished generations, BROADCAST for evaluating
robots, then ACT for every robot, with flags saying what was sent.
"""

import sys
import time
from typing import Any

import numpy as np
import zenoh

from comms import protocol as P
from comms import runfile, streams
from comms.session import Mailbox, is_put, open_session, publisher
from robot.config import RobotConfig
from robot.medea import RobotBatch

NEED_INBOX = P.ACT_RECEIVED | P.LISTENING


def parse_ids(text: str) -> list[int]:
    """'0-9', '3', '1,4,7-9' -> sorted unique ids."""
    ids: set[int] = set()
    for part in text.split(","):
        a, sep, b = part.strip().partition("-")
        if not a.isdigit() or (sep and not b.isdigit()):
            raise ValueError(f"--ids {text!r}: expected ids like 0-9 or 1,4,7-9")
        ids.update(range(int(a), int(b) + 1) if sep else [int(a)])
    return sorted(ids)


class RobotNode:
    def __init__(self, session: zenoh.Session, keys: P.Keys, doc: dict, mailbox: Mailbox,
                 ids: list[int]) -> None:
        run = doc["run"]
        self.session, self.keys, self.mailbox = session, keys, mailbox
        self.ids = ids
        n = int(run["robots"])
        if not ids or ids[-1] >= n:
            raise ValueError(f"--ids must be within 0..{n - 1}")
        self.lockstep = run.get("clock", "lockstep") == "lockstep"
        seed = int(run["seed"])
        self.batch = RobotBatch(ids, P.n_sensors(run["task"]), run["task"], run["selection"],
                                RobotConfig(**doc["robot"]),
                                [streams.robot_rng(seed, i) for i in ids], n)
        self.local = {r: i for i, r in enumerate(ids)}
        self.senses: dict[int, dict[int, P.Sense]] = {}
        self.inboxes: dict[int, dict[int, P.Inbox]] = {}
        self.malformed = self.foreign = 0
        self.sent = {"act": 0, "broadcast": 0, "telemetry": 0}
        self.received = {"sense": 0, "inbox": 0}
        self.ended = self.world_gone = False
        self.last_tick = -1
        self.act_pubs = [publisher(session, keys.act(r)) for r in ids]
        self.broadcast_pubs = [publisher(session, keys.broadcast(r)) for r in ids]
        self.telemetry_pubs = [publisher(session, keys.telemetry(r)) for r in ids]
        self.stats_pub = publisher(session, keys.stats("robots", f"{ids[0]}-{ids[-1]}"))
        self.subs = [s for r in ids for s in (
            mailbox.subscribe(session, keys.sense(r), "sense"),
            mailbox.subscribe(session, keys.inbox(r), "inbox"))]
        self.subs += [mailbox.subscribe(session, keys.end, "end"),
                      mailbox.watch(session, keys.alive("world"), "alive-world")]
        # Declared after the subscribers, so whoever sees a token can already reach the robot.
        self.tokens = [session.liveliness().declare_token(keys.alive("robot", r)) for r in ids]
        self.tokens.append(session.liveliness().declare_token(
            keys.alive("robots", f"{ids[0]}-{ids[-1]}")))

    def handle(self, tag: str, key: str, payload: bytes, kind: Any) -> None:
        try:
            if tag == "sense":
                self._on_sense(key, P.Sense.decode(payload))
            elif tag == "inbox":
                self._on_inbox(key, P.Inbox.decode(payload))
            elif tag == "end":
                P.decode_json(payload, P.Kind.END)
                self.ended = True
            elif tag == "alive-world" and not is_put(kind):
                self.world_gone = True
        except P.MalformedMessage:
            self.malformed += 1

    def _on_sense(self, key: str, s: P.Sense) -> None:
        self.received["sense"] += 1
        if s.robot != self.keys.robot_id(key) or s.robot not in self.local:
            self.foreign += 1
            return
        if s.sensors.size != self.batch.n_sensors or not np.all(np.isfinite(s.sensors)) \
                or not np.all(np.isfinite(s.odometry)):
            self.malformed += 1
            return
        if s.tick > self.last_tick:
            self.senses.setdefault(s.tick, {})[s.robot] = s
            self._step_ready()

    def _on_inbox(self, key: str, m: P.Inbox) -> None:
        self.received["inbox"] += 1
        if m.receiver != self.keys.robot_id(key) or m.receiver not in self.local:
            self.foreign += 1
            return
        if self.lockstep:
            if m.tick >= self.last_tick:
                self.inboxes.setdefault(m.tick, {})[m.receiver] = m
                self._step_ready()
        else:
            self._receive([m])

    def _step_ready(self) -> None:
        while self.senses:
            complete = [t for t, got in self.senses.items() if len(got) == len(self.ids)]
            if not complete:
                return
            t = max(complete) if not self.lockstep else min(complete)
            got = self.senses[t]
            if self.lockstep:
                inbox = self.inboxes.get(t - 1, {})
                need = [r for r in self.ids if got[r].flags & NEED_INBOX == NEED_INBOX]
                if any(r not in inbox for r in need):
                    return
                self._receive([inbox[r] for r in self.ids if r in inbox])
                self.inboxes.pop(t - 1, None)
            for old in [k for k in self.senses if k <= t]:
                del self.senses[old]
            self._step(t, [got[r] for r in self.ids])

    def _receive(self, inboxes: list[P.Inbox]) -> None:
        inboxes = [m for m in inboxes if m.senders.size]
        if not inboxes:
            return
        self.batch.receive(
            np.concatenate([np.full(m.senders.size, m.receiver, dtype=np.int64) for m in inboxes]),
            np.concatenate([m.senders for m in inboxes]),
            np.concatenate([m.generations for m in inboxes]),
            np.concatenate([m.fitness for m in inboxes]),
            np.concatenate([m.genomes for m in inboxes]))

    def _step(self, t: int, senses: list[P.Sense]) -> None:
        b = self.batch
        sensors = np.array([s.sensors for s in senses])
        odometry = np.array([s.odometry for s in senses])
        collected = np.array([s.collected for s in senses], dtype=np.int64)
        finished = b.step(t, sensors, odometry, collected)
        self.last_tick = t
        done = set()
        for rec in finished:
            i = self.local[rec.robot]
            self.telemetry_pubs[i].put(P.Telemetry(*rec).encode())
            done.add(i)
        self.sent["telemetry"] += len(finished)
        for i, r in enumerate(self.ids):
            flags = 0
            if b.evaluating[i]:
                self.broadcast_pubs[i].put(P.Broadcast(
                    t, r, int(b.generation[i]), float(b.fitness[i]), b.genomes[i]).encode())
                self.sent["broadcast"] += 1
                flags |= P.BROADCAST_SENT
            else:
                flags |= P.LISTENING
            if i in done:
                flags |= P.GENERATION_DONE
            self.act_pubs[i].put(P.Act(t, r, flags, float(b.actions[i, 0]),
                                       float(b.actions[i, 1])).encode())
        self.sent["act"] += len(self.ids)

    def stats(self) -> dict:
        return {"role": "robots", "ids": [self.ids[0], self.ids[-1]], "robots": len(self.ids),
                "last_tick": self.last_tick, "rejected": self.batch.rejected,
                "malformed": self.malformed, "foreign": self.foreign,
                "sent": self.sent, "received": self.received}


def main(argv: list[str] | None = None) -> int:
    p = runfile.node_parser("python -m robot", "Robot node: hosts one or more robots.")
    p.add_argument("--ids", default="0", help="robot ids to host, e.g. 0-9 (default 0)")
    args = p.parse_args(argv)
    try:
        ids = parse_ids(args.ids)
    except ValueError as e:
        p.error(str(e))
    runfile.exit_on_sigterm()
    doc = runfile.load(args.config)
    keys = P.Keys(args.run_id)
    session = open_session("client", args.connect, config_file=args.zenoh_config)
    try:
        mailbox = Mailbox()
        node = RobotNode(session, keys, doc, mailbox, ids)
        while not (node.ended or node.world_gone):
            item = mailbox.get(0.5)
            if item is not None:
                node.handle(*item)
        if node.ended:
            node.stats_pub.put(P.encode_json(P.Kind.STATS, node.last_tick, node.stats()))
            time.sleep(0.05)
        return 0
    except ValueError as e:
        print(f"robot: {e}", file=sys.stderr)
        return 2
    finally:
        session.close()
