"""The world node: steps the physics and talks to robots over zenoh.

Lockstep: publish world/state (poses at t, flags of t - 1) and robot/<id>/sense for every live
robot, wait for each live robot's robot/<id>/act for t (until the deadline; a robot that misses
it commands zero and is counted late; a robot whose liveliness token goes away is skipped at
once), then step. Realtime: tick at tick_hz with the latest command held from each robot.
Guests (the broker, when hosted here) get every message that is not the world's.
"""

import sys
import time
from typing import Any, Protocol

import numpy as np
import zenoh

from comms import protocol as P
from comms import runfile, streams
from comms.session import Mailbox, is_put, open_session, publisher
from world.config import WorldConfig
from world.core import World

PROGRESS_EVERY_S = 0.25


class Guest(Protocol):
    tags: tuple[str, ...]

    def handle(self, tag: str, key: str, payload: bytes, kind: Any) -> None: ...

    def poll(self) -> None: ...


class WorldNode:
    def __init__(self, session: zenoh.Session, keys: P.Keys, doc: dict, mailbox: Mailbox,
                 guests: list[Guest] = ()) -> None:
        run = doc["run"]
        self.session, self.keys, self.mailbox = session, keys, mailbox
        self.n = int(run["robots"])
        self.steps = int(run["steps"])
        self.clock = run.get("clock", "lockstep")
        self.tick_hz = float(run.get("tick_hz", 100.0))
        self.deadline_s = float(run.get("deadline_s", 2.0))
        self.start_timeout_s = float(run.get("start_timeout_s", 120.0))
        self.needs_broker = run.get("broker_in", "world") == "separate"
        self.world = World(WorldConfig(**doc["world"]), self.n, run["task"] == "foraging",
                           streams.world_rng(int(run["seed"])))
        self.guests = list(guests)
        self.guest_of = {tag: g for g in self.guests for tag in g.tags}
        self.alive = np.zeros(self.n, dtype=bool)
        self.others: set[str] = set()
        self.lost: dict[int, int] = {}
        self.tick = 0
        self.late = self.stale = self.malformed = self.foreign = 0
        self.sent: dict[str, int] = {"sense": 0, "state": 0}
        self.received: dict[str, int] = {"act": 0}
        self._actions = np.zeros((self.n, 2))
        self._act_tick = np.full(self.n, -1, dtype=np.int64)
        self._act_flags = np.zeros(self.n, dtype=np.uint8)

        self.sense_pubs = [publisher(session, keys.sense(i)) for i in range(self.n)]
        self.state_pub = publisher(session, keys.state)
        self.end_pub = publisher(session, keys.end)
        self.progress_pub = publisher(session, keys.progress)
        self.stats_pub = publisher(session, keys.stats("world", "world"))
        self.subs = [mailbox.subscribe(session, keys.act("*"), "act"),
                     mailbox.watch(session, keys.alive("robot", "*"), "alive-robot"),
                     mailbox.watch(session, keys.alive("recorder"), "alive-other"),
                     mailbox.watch(session, keys.alive("broker"), "alive-other")]
        self.token = session.liveliness().declare_token(keys.alive("world"))

    # -- messages ---------------------------------------------------------------------------
    def dispatch(self, item: tuple) -> None:
        tag, key, payload, kind = item
        if tag == "act":
            self._on_act(key, payload)
        elif tag == "alive-robot":
            self._on_robot_alive(key, is_put(kind))
        elif tag == "alive-other":
            name = key.rsplit("/", 1)[-1]
            (self.others.add if is_put(kind) else self.others.discard)(name)
        elif tag in self.guest_of:
            self.guest_of[tag].handle(tag, key, payload, kind)

    def _on_act(self, key: str, payload: bytes) -> None:
        try:
            rid = self.keys.robot_id(key)
            act = P.Act.decode(payload)
        except P.MalformedMessage:
            self.malformed += 1
            return
        self.received["act"] += 1
        if act.robot != rid or rid >= self.n:
            self.foreign += 1
            return
        if not (np.isfinite(act.v_t) and np.isfinite(act.v_r)):
            self.malformed += 1
            return
        if self.clock == "lockstep" and act.tick != self.tick:
            return
        if act.tick < self._act_tick[rid]:
            return
        self._act_tick[rid] = act.tick
        self._actions[rid] = (act.v_t, act.v_r)
        self._act_flags[rid] = act.flags & (P.LISTENING | P.BROADCAST_SENT | P.GENERATION_DONE)

    def _on_robot_alive(self, key: str, alive: bool) -> None:
        try:
            rid = int(key.rsplit("/", 1)[-1])
        except ValueError:
            self.malformed += 1
            return
        if 0 <= rid < self.n:
            if self.alive[rid] and not alive:
                self.lost[rid] = self.tick
            self.alive[rid] = alive

    def pump(self, timeout: float) -> bool:
        """Handle one message (waiting up to timeout); False if none came."""
        item = self.mailbox.get(timeout)
        if item is None:
            for g in self.guests:
                g.poll()
            return False
        self.dispatch(item)
        return True

    # -- the run ----------------------------------------------------------------------------
    def wait_for_start(self) -> None:
        need = {"recorder"} | ({"broker"} if self.needs_broker else set())
        deadline = time.monotonic() + self.start_timeout_s
        while not (self.alive.all() and need <= self.others):
            if time.monotonic() > deadline:
                missing = [str(i) for i in np.flatnonzero(~self.alive)]
                raise TimeoutError(
                    f"world: not everyone joined within {self.start_timeout_s} s: robots missing "
                    f"{','.join(missing) or 'none'}; other nodes missing "
                    f"{','.join(sorted(need - self.others)) or 'none'}")
            self.pump(0.05)

    def _flags(self, received: np.ndarray) -> np.ndarray:
        f = np.where(received, self._act_flags | P.ACT_RECEIVED, 0).astype(np.uint8)
        return f | np.where(self.alive, P.ALIVE, 0).astype(np.uint8)

    def _publish_tick(self, flags: np.ndarray, senses: bool = True) -> None:
        w = self.world
        poses = np.column_stack([w.positions, w.angles])
        self.state_pub.put(P.State(self.tick, flags, poses, w.food).encode())
        self.sent["state"] += 1
        if not senses:
            return
        live = np.flatnonzero(self.alive)
        payloads = P.encode_senses(self.tick, live, flags[live], w.collected[live],
                                   w.sensors[live], w.odometry[live])
        for i, payload in zip(live, payloads, strict=True):
            self.sense_pubs[i].put(payload)
        self.sent["sense"] += len(live)

    def run(self) -> dict:
        self.wait_for_start()
        start = time.perf_counter()
        last_progress = 0.0
        flags = self._flags(np.zeros(self.n, dtype=bool))
        period = 1.0 / self.tick_hz
        next_tick_at = time.perf_counter()
        for t in range(self.steps):
            self.tick = t
            self._publish_tick(flags)
            if self.clock == "lockstep":
                received = self._collect_lockstep(t)
            else:
                next_tick_at += period
                received = self._collect_realtime(t, next_tick_at)
            flags = self._flags(received)
            self.world.step(self._actions if self.clock == "realtime"
                            else np.where(received[:, None], self._actions, 0.0))
            now = time.perf_counter()
            if now - last_progress > PROGRESS_EVERY_S:
                last_progress = now
                self.progress_pub.put(P.encode_json(P.Kind.PROGRESS, t, {
                    "tick": t + 1, "steps": self.steps, "elapsed_s": now - start,
                    "alive": int(self.alive.sum())}))
        wall = time.perf_counter() - start
        self.tick = self.steps
        self._publish_tick(flags, senses=False)
        self._drain_guests(0.2)
        return {"ticks": self.steps, "wall_s": wall, "ticks_per_s": self.steps / wall,
                "clock": self.clock, "late": self.late, "stale": self.stale,
                "robots_lost": {str(k): v for k, v in sorted(self.lost.items())},
                "robots_alive_at_end": int(self.alive.sum()),
                "food_collected": int(self.world.collected_total)}

    def _collect_lockstep(self, t: int) -> np.ndarray:
        deadline = time.perf_counter() + self.deadline_s
        while True:
            waiting = self.alive & (self._act_tick != t)
            if not waiting.any():
                break
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                self.late += int(waiting.sum())
                break
            self.pump(min(remaining, 0.05))
        return self._act_tick == t

    def _collect_realtime(self, t: int, until: float) -> np.ndarray:
        while True:
            remaining = until - time.perf_counter()
            if remaining <= 0:
                break
            self.pump(remaining)
        fresh = self._act_tick == t
        self.stale += int((self.alive & ~fresh).sum())
        return self._act_tick >= 0

    def _drain_guests(self, quiet_s: float) -> None:
        """Let hosted guests finish the last tick's work."""
        if not self.guests:
            return
        end = time.monotonic() + 5.0
        while time.monotonic() < end and self.pump(quiet_s):
            pass

    def finish(self, result: dict) -> None:
        stats = {"role": "world", "malformed": self.malformed, "foreign": self.foreign,
                 "sent": self.sent, "received": self.received, **result}
        self.stats_pub.put(P.encode_json(P.Kind.STATS, self.steps, stats))
        self.end_pub.put(P.encode_json(P.Kind.END, self.steps, result))


def serve(argv: list[str] | None, make_guests=None) -> int:
    """Entry point shared with the launcher's world-plus-broker host."""
    args = runfile.node_parser("python -m world", "The world node.").parse_args(argv)
    runfile.exit_on_sigterm()
    doc = runfile.load(args.config)
    keys = P.Keys(args.run_id)
    session = open_session("client", args.connect, config_file=args.zenoh_config)
    try:
        mailbox = Mailbox()
        guests = make_guests(session, keys, doc, mailbox) if make_guests else []
        node = WorldNode(session, keys, doc, mailbox, guests)
        result = node.run()
        for g in guests:
            finish = getattr(g, "finish", None)
            if finish:
                finish()
        node.finish(result)
        time.sleep(0.1)
        return 0
    except TimeoutError as e:
        print(e, file=sys.stderr)
        return 1
    finally:
        session.close()


def main(argv: list[str] | None = None) -> int:
    return serve(argv)
