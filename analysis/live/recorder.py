"""The recorder node: writes generations.csv from telemetry, and its account of the run.

Lockstep: the rows of tick t are written, in robot order, once STATE(t + 1) (whose flags say
which robots finished a generation at t) and all those TELEMETRY messages are in, so the file
is the same as the inline runner's. Realtime: rows are written as they arrive. After the world's
END and the other nodes' STATS (or a timeout) it writes its account of the run, atomically, to
records.json, which the launcher completes into summary.json (the one process that writes it:
a run is finished exactly when summary.json exists); without a launcher, --write-summary.
A rerun recording, when enabled, is fed from the same messages (see analysis/live/rrd_writer.py).
"""

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from swarmevo.analysis.rundir import (
    RECORDS,
    SUMMARY,
    GenerationsWriter,
    RunDirectory,
    SwarmFitness,
    account_failure,
)
from swarmevo.comms import auth, runfile
from swarmevo.comms.account import Account
from swarmevo.comms.session import Mailbox, is_put, router_lost
from swarmevo.shared import protocol as P
from swarmevo.shared import tasks
from swarmevo.shared.generation import GenerationRecord
from swarmevo.shared.runconfig import RunConfig

STATS_WAIT_S = P.STATS_WAIT_S
"""How long after END the recorder waits for the STATS of every node alive at END (§8 step 9)."""
BOTH_CLOCKS = ("sense", "telemetry", "state")
LOCKSTEP_ONLY = ("act", "broadcast", "inbox", "bundle")
"""The message kinds whose counts must balance (docs/protocol.md §8.2); state, broadcast and
inbox only with the broker in the world, act, broadcast and inbox only in lockstep."""
_NONE = np.zeros(0, dtype=np.int64)


class RecorderNode:
    def __init__(self, session: zenoh.Session, keys: P.KeyExprs, run: RunConfig, mailbox: Mailbox,
                 out: Path, observer: Any = None, signing: auth.MacKeys | None = None) -> None:
        self.keys, self.out = keys, Path(out)
        self.n = run.robots
        self.steps = run.steps
        self.lockstep = run.lockstep
        self.broker_hosted = run.broker_in == "world"
        self.observer = observer
        self.foraging = tasks.task(run.task).food
        self.incarnations = run.lives
        self.writer = GenerationsWriter(self.out, lives=self.incarnations)
        self.swarm = SwarmFitness(self.n)
        self.rows: dict[int, dict[int, GenerationRecord]] = {}
        self.expected: dict[int, set[int]] = {}
        self.written_through = -1
        self.end: dict | None = None
        self.stats: dict[str, dict] = {}
        self.robot_processes: set[str] = set()
        self.awaited: set[str] | None = None  # the nodes alive at END, whose STATS it waits for
        self.world_gone = False
        self.account = Account(received=("telemetry", "state"))
        self.received = self.account.received
        self.signing = signing
        self.drawn_later: P.State | None = None  # a recorded STATE, see _draw
        self.subs = [mailbox.subscribe(session, keys.telemetry("*"), "telemetry",
                                       self._authentic if signing else None),
                     mailbox.subscribe(session, keys.state, "state",
                                       auth.checker(signing.world()) if signing else None),
                     mailbox.subscribe(session, keys.end, "end"),
                     mailbox.subscribe(session, keys.stats_all, "stats"),
                     mailbox.watch(session, keys.alive("robots", "*"), "alive-robots"),
                     mailbox.watch(session, keys.alive("world"), "alive-world")]
        if observer is not None:
            self.subs.append(mailbox.subscribe(session, keys.inbox("*"), "inbox"))
            self.subs.append(mailbox.subscribe(session, keys.lost, "lost"))
            self.received["inbox"] = self.received["lost"] = 0

    def _authentic(self, key: str, payload: bytes, tag: bytes | None) -> bool:
        """Runs in zenoh's thread: only reads the keys."""
        try:
            robot = self.keys.robot_id(key)
        except P.MalformedMessage:
            return False
        return tag is not None and 0 <= robot < self.n and auth.verify(self.signing(robot),
                                                                       payload, tag)

    def handle(self, tag: str, key: str, payload: bytes, kind: Any) -> None:
        if tag == "rejected":  # a TELEMETRY not from its robot, or a STATE not from the world
            self.received["state" if key == self.keys.state else "telemetry"] += 1
            self.account.foreign += 1
            return
        if tag in self.received:
            self.received[tag] += 1
        try:
            if tag == "telemetry":
                self._on_telemetry(key, P.Telemetry.decode(payload).record)
            elif tag == "state":
                self._on_state(payload)
            elif tag == "inbox":
                tick, receiver, senders = P.Inbox.senders_of(payload)
                if receiver != self._robot_of(key) or receiver >= self.n \
                        or (senders >= self.n).any():
                    self.account.foreign += 1
                elif self.observer is not None and senders.size:
                    self.observer.deliveries(tick, senders, np.full(senders.size, receiver),
                                             _NONE, _NONE)
            elif tag == "lost":
                lost = P.Lost.decode(payload)
                if (lost.senders >= self.n).any() or (lost.receivers >= self.n).any():
                    self.account.foreign += 1
                elif self.observer is not None:
                    self.observer.deliveries(lost.tick, _NONE, _NONE, lost.senders, lost.receivers)
            elif tag == "end":
                self.end = P.decode_json(payload, P.Kind.END)[1]
                self.awaited = self._alive_now()
                self._draw()
            elif tag == "stats":
                body = P.decode_stats(payload)[1]
                self.stats[key.rsplit("/stats/", 1)[-1]] = body
            elif tag == "alive-robots":
                name = key.rsplit("/", 1)[-1]
                if is_put(kind):
                    self.robot_processes.add(name)
                else:
                    self.robot_processes.discard(name)
            elif tag == "alive-world" and not is_put(kind):
                self.world_gone = True
        except P.MalformedMessage:
            self.account.malformed += 1

    def _robot_of(self, key: str) -> int:
        """The robot id a key names; -1 for a key of no robot (its payload is then foreign)."""
        try:
            return self.keys.robot_id(key)
        except P.MalformedMessage:
            return -1

    def _on_telemetry(self, key: str, t: GenerationRecord) -> None:
        if t.robot != self._robot_of(key) or t.robot >= self.n:
            self.account.foreign += 1
            return
        if not self.lockstep:
            self._write([t])
            return
        if t.end_tick > self.written_through:
            self.rows.setdefault(t.end_tick, {})[t.robot] = t
            self._flush()
        else:  # its tick is written already (its ACT was late, so the flags did not announce
            self._write([t])  # it): kept, after that tick's rows

    def _on_state(self, payload: bytes) -> None:
        """Flags every tick (for completion); poses and food only on the ticks recorded."""
        tick, flags = P.State.decode_flags(payload)
        if flags.size != self.n:
            self.account.malformed += 1
            return
        if self.observer is not None:
            if self.drawn_later is not None and tick > self.drawn_later.tick:
                self._draw()
            if tick % self.observer.every == 0:
                self.drawn_later = P.State.decode(payload)
        if self.lockstep and tick >= 1:
            done = np.flatnonzero(flags & P.GENERATION_DONE)
            self.expected[tick - 1] = set(done.tolist()) if done.size else set()
            self._flush()

    def _draw(self) -> None:
        """Hand the recorded STATE held back to the observer. It is held until a later STATE (or END):
        by then the broker has sent the deliveries and losses of the tick before it, which belong to
        the window drawn with it."""
        s, self.drawn_later = self.drawn_later, None
        if s is not None and self.observer is not None:
            self.observer.world_state(s.tick, s.poses[:, :2], s.poses[:, 2], (s.flags & P.LISTENING) != 0,
                                      s.food if self.foraging else None)

    def _flush(self) -> None:
        while self.written_through + 1 in self.expected:
            t = self.written_through + 1
            got = self.rows.get(t, {})
            if not self.expected[t] <= got.keys():
                return
            self._write([got[r] for r in sorted(got)])
            self.rows.pop(t, None)
            del self.expected[t]
            self.written_through = t

    def _write(self, records: list[GenerationRecord]) -> None:
        accepted, lives = [], []
        for r in records:  # a row out of its robot's sequence is garbage: never written
            try:
                life = self.swarm.add(r.robot, r.generation, r.fitness, lives=self.incarnations)
            except ValueError:  # out of its robot's sequence
                self.account.rejected += 1
                continue
            accepted.append(r)
            lives.append(life)
        if not accepted:
            return
        self.writer.write(accepted, lives if self.incarnations else ())
        for r in accepted:
            if self.observer is not None:
                self.observer.generation(r.robot, r.generation, r.end_tick, r.fitness)
        for g, value in self.swarm.new_values():
            if self.observer is not None:
                self.observer.swarm_fitness(g, value, records[-1].end_tick)

    @property
    def complete(self) -> bool:
        """Every record of the run is written (lockstep) or the world has ended (realtime)."""
        if self.end is None:
            return False
        return not self.lockstep or self.written_through >= self.steps - 1

    def _alive_now(self) -> set[str]:
        return {"world/world", "broker/broker"} | {f"robots/{p}" for p in self.robot_processes}

    def missing_stats(self) -> list[str]:
        """The nodes alive at END (or now, before END) whose STATS is not in. A process whose
        token goes after END (it exited, or its lease lapsed while it was stopped) stays awaited:
        its STATS may still come, and the account is not complete without it."""
        need = self.awaited if self.awaited is not None else self._alive_now()
        return sorted(need - self.stats.keys())

    def stats_complete(self) -> bool:
        return not self.missing_stats()

    def unbalanced(self, messages: dict[str, dict[str, int]]) -> tuple[list[str], dict]:
        """(the kinds checked, {kind: {"sent", "received"}} of those that do not balance).

        Checked only when every robot id is in a STATS or an awaited process's name, no robot was
        lost or refused and no node counted anything malformed or foreign (otherwise counts
        legitimately differ): received == sent times `receivers(kind)`, for sense, telemetry,
        state (hosted broker) and, lockstep with no late robot, act, broadcast, inbox and bundle
        (hosted broker)."""
        end = self.end or {}
        ids: set[int] = set()
        for name in self.stats.keys() | (self.awaited or set()):
            if name.startswith("robots/"):
                a, _, b = name.removeprefix("robots/").partition("-")
                if a.isdigit() and b.isdigit():
                    ids.update(range(int(a), int(b) + 1))
        counts = [self.account.malformed, self.account.foreign,
                  *(int(v.get(k, 0)) for v in self.stats.values() for k in ("malformed", "foreign"))]
        if self.end is None or not set(range(self.n)) <= ids or any(counts) \
                or end.get("robots_lost") or end.get("robots_refused"):
            return [], {}
        kinds = ["sense", "telemetry"] + (["state"] if self.broker_hosted else [])
        if self.lockstep and not end.get("late"):
            kinds += ["act"] + (["broadcast", "inbox", "bundle"] if self.broker_hosted else [])
        bad = {}
        for kind in kinds:
            c = messages.get(kind, {"sent": 0, "received": 0})
            sent, received = c["sent"], c["received"]
            ok = received == sent * self.receivers(kind)
            if not ok:
                bad[kind] = {"sent": sent, "received": received}
        return kinds, bad

    def receivers(self, kind: str) -> int:
        """How many nodes receive each payload of a kind: its addressee, and the recorder too
        for STATE (besides the broker) and, in a recorded run, INBOX."""
        return 2 if kind == "state" or (kind == "inbox" and self.observer is not None) else 1

    def summary(self, wall_total: float) -> dict:
        end = self.end or {}
        world = self.stats.get("world/world", {})
        broker = self.stats.get("broker/broker", {})
        robots = [v for k, v in self.stats.items() if k.startswith("robots/")]
        messages: dict[str, dict[str, int]] = {}
        for node in [world, broker, *robots, {"received": self.received}]:
            for direction in ("sent", "received"):
                for key, count in node.get(direction, {}).items():
                    entry = messages.setdefault(key, {"sent": 0, "received": 0})
                    entry[direction] += count
        malformed = self.account.malformed + sum(int(n.get("malformed", 0)) for n in
                                          [world, broker, *robots])
        foreign = self.account.foreign + sum(int(n.get("foreign", 0)) for n in [world, broker, *robots])
        missing = self.missing_stats()
        checked, unbalanced = self.unbalanced(messages)
        return {
            "mode": "distributed", "clock": end.get("clock"),
            "ticks": end.get("ticks"), "wall_s": end.get("wall_s"),
            "ticks_per_s": end.get("ticks_per_s"), "wall_total_s": wall_total,
            "generations_complete": self.swarm.complete, "generation_rows": self.writer.rows,
            "swarm_fitness": self.swarm.values(),
            "broadcasts": broker.get("broadcasts"), "deliveries": broker.get("deliveries"),
            "lost": broker.get("lost"), "missing_broadcasts": broker.get("missing_broadcasts"),
            "rejected": self.account.rejected + sum(int(n.get("rejected", 0))
                                                    for n in [world, broker, *robots]),
            "late": end.get("late"), "stale": end.get("stale"),
            "malformed": malformed, "foreign": foreign, "intruders": world.get("intruders", 0),
            "robots_lost": end.get("robots_lost", {}),
            "robots_rejoined": end.get("robots_rejoined", {}),
            "robots_refused": end.get("robots_refused", {}),
            "food_collected": end.get("food_collected"),
            "records_complete": self.complete,
            "stats_from": sorted(self.stats),
            "messages": messages,
            "account_complete": self.end is not None and not missing and not unbalanced,
            "missing_stats": missing, "unbalanced": unbalanced, "balance_checked": checked,
        }

    def close(self) -> None:
        self.writer.close()
        if self.observer is not None:
            self._draw()
            self.observer.close()


def main(argv: list[str] | None = None) -> int:
    p = runfile.node_parser("python -m swarmevo.analysis.live.recorder", "The recorder node.")
    p.add_argument("--out", type=Path, required=True, help="the run directory")
    p.add_argument("--write-summary", action="store_true",
                   help=f"for a run without the launcher: write its {SUMMARY} (failure.json "
                        f"if the records are incomplete) yourself, instead of {RECORDS}")
    args: argparse.Namespace = p.parse_args(argv)
    config, keys, session = runfile.join(p, args)
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    node = None
    try:
        mailbox = Mailbox()
        observer = None
        run, world = config["run"], config["world"]
        if run.record:
            from swarmevo.analysis.live.rrd_writer import open_recording
            from swarmevo.world.arena import walls

            observer = open_recording(run, world, args.config.read_text(), walls(world), args.out)
        node = RecorderNode(session, keys, run, mailbox, args.out, observer,
                            auth.MacKeys.load(args.secret_file))
        token = session.liveliness().declare_token(keys.alive("recorder"))
        stop_at: float | None = None
        while True:
            item = mailbox.get(0.1)
            if item is not None:
                node.handle(*item)
            if node.end is not None and stop_at is None:
                stop_at = time.monotonic() + STATS_WAIT_S
            if node.complete and node.stats_complete():
                break
            if stop_at is not None and time.monotonic() > stop_at:
                print(f"recorder: no STATS from {', '.join(node.missing_stats()) or 'nobody'} "
                      f"{STATS_WAIT_S:g} s after END", file=sys.stderr)
                break
            if item is None and node.end is not None and router_lost(session):
                print("recorder: the router went away after END; no STATS from "
                      f"{', '.join(node.missing_stats()) or 'nobody'}", file=sys.stderr)
                break  # nothing more can arrive
            if item is None and node.end is None and router_lost(session):
                node.world_gone = True
            if node.world_gone and node.end is None:
                print("recorder: the world went away before the end of the run", file=sys.stderr)
                break
        summary = node.summary(time.perf_counter() - start)
        node.close()
        run_dir = RunDirectory(args.out)
        if args.write_summary:
            run_dir.finish(run, summary, "the records are incomplete"
                           if not node.complete else account_failure(summary))
        else:
            run_dir.write_records(summary)
        token.undeclare()
        return 0 if node.complete else 1
    finally:
        if node is not None:
            node.close()
        session.close()


if __name__ == "__main__":
    sys.exit(main())
