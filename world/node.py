"""The world node: steps the physics and talks to robots over zenoh.

Lockstep: publish world/state (poses at t, flags of t - 1) and robot/<id>/sense for every live
robot (one BUNDLE on robots/<a>-<b>/sense for a process whose bundle token is up), wait for each
live robot's ACT for t (until the deadline; a robot that misses it commands zero and is counted
late; a robot whose liveliness token goes away is skipped at once), then step. Realtime: tick at
tick_hz with the latest command held from each robot.
Guests (the broker, when hosted here) get every message that is not the world's.
"""

import sys
import time
from functools import partial
from typing import Any, Protocol

import numpy as np
import zenoh
from swarmevo.comms import access, auth, bundle, runfile
from swarmevo.comms.account import Account
from swarmevo.comms.session import Mailbox, is_put, publisher
from swarmevo.shared import faults, random_streams, tasks
from swarmevo.shared import protocol as P
from swarmevo.shared.runconfig import RunConfig
from swarmevo.world.config import WorldConfig
from swarmevo.world.core import World

PROGRESS_EVERY_S = 0.25
_ACT_FLAGS = P.LISTENING | P.BROADCAST_SENT | P.GENERATION_DONE


class Guest(Protocol):
    tags: tuple[str, ...]

    def handle(self, tag: str, key: str, payload: bytes, kind: Any) -> None: ...

    def poll(self) -> None: ...

    def caught_up(self, ticks: int) -> bool: ...


class WorldNode:
    def __init__(self, session: zenoh.Session, keys: P.KeyExprs, run: RunConfig,
                 world: WorldConfig, mailbox: Mailbox, guests: list[Guest] = (),
                 signing: auth.MacKeys | None = None) -> None:
        self.session, self.keys, self.mailbox = session, keys, mailbox
        self.config = run
        self.n = run.robots
        self.steps = run.steps
        self.needs_broker = run.broker_in == "separate"
        self.world = World(world, self.n, tasks.task(run.task),
                           random_streams.world_rng(run.seed))
        self.guests = list(guests)
        self.guest_of = {tag: g for g in self.guests for tag in g.tags}
        self.alive = np.zeros(self.n, dtype=bool)
        self.present = np.zeros(self.n, dtype=bool)  # its liveliness token is up
        self.admit_at = np.zeros(self.n, dtype=np.int64)  # present counts as alive from here
        self.deaths = [0] * self.n
        self.lives = [faults.lives(run, i) for i in range(self.n)] if run.crash_rate > 0 else None
        self.returns: dict[int, list[int]] = {}
        """tick -> the robots whose scheduled next life starts then (shared/faults.py)."""
        for i, robot_lives in enumerate(self.lives or ()):
            for life in robot_lives[1:]:
                self.returns.setdefault(life.start, []).append(i)
        self.others: set[str] = set()
        self.lost: dict[int, int] = {}
        self.rejoined: dict[int, int] = {}
        self.refused: dict[int, int] = {}
        self.tick = 0
        self.late = self.stale = 0
        self.intruders = 0  # sessions with a run credential under another id (access.SessionWatch)
        self.account = Account(received=("act", "bundle"), sent=("sense", "state", "bundle"))
        self.sent, self.received = self.account.sent, self.account.received
        self.lock = mailbox.lock
        self._pending = 0
        self._sensed = np.zeros(self.n, dtype=bool)
        # Written by the ACT callbacks, ~N times a tick: Python lists (a numpy scalar access
        # costs more than the rest of the callback); arrays are made from them once a tick.
        self._expected = [False] * self.n  # alive and sent SENSE for the current tick
        self._act_tick = [-1] * self.n
        self._act_v = [(0.0, 0.0)] * self.n
        self._act_flags = [0] * self.n
        self._lockstep = run.lockstep
        self._decode_act = P.Act.decode

        self.sense_pubs = [publisher(session, keys.sense(i)) for i in range(self.n)]
        self.state_pub = publisher(session, keys.state)
        self._world_key = signing.world() if signing else None
        self.end_pub = publisher(session, keys.end)
        self.progress_pub = publisher(session, keys.progress)
        self.stats_pub = publisher(session, keys.stats("world", "world"))
        self.subs = [mailbox.subscribe_payload(session, keys.act(i),
                                               partial(self._on_act, i),
                                               signing(i) if signing else None, self._on_forged)
                     for i in range(self.n)]
        self._unbundle_acts = bundle.Unbundler(keys, "act", self.n, self.account, signing)
        self.subs.append(mailbox.subscribe_sample(session, keys.bundle("*", topic="act"),
                                                  self._on_act_bundle))
        self.bundles: dict[str, range] = {}
        """The processes whose bundle token is up (their SENSEs go in one BUNDLE a tick)."""
        self._bundle_pubs: dict[str, zenoh.Publisher] = {}
        self._bundle_of: dict[int, str] = {}
        self.subs += [mailbox.watch(session, keys.alive("robot", "*"), "alive-robot"),
                     mailbox.watch(session, keys.alive("bundle", "*"), "alive-bundle"),
                     mailbox.watch(session, keys.alive("recorder"), "alive-other"),
                     mailbox.watch(session, keys.alive("broker"), "alive-other")]
        self.token = session.liveliness().declare_token(keys.alive("world"))

    # -- messages ---------------------------------------------------------------------------
    def dispatch(self, item: tuple) -> None:
        tag, key, payload, kind = item
        if tag == "alive-robot":
            self._on_robot_alive(key, is_put(kind))
        elif tag == "alive-bundle":
            self._on_bundle_alive(key, is_put(kind))
        elif tag == "alive-other":
            name = key.rsplit("/", 1)[-1]
            (self.others.add if is_put(kind) else self.others.discard)(name)
            self.lock.notify_all()
        elif tag in self.guest_of:
            self.guest_of[tag].handle(tag, key, payload, kind)

    def _on_act(self, rid: int, payload: bytes) -> None:
        """A command from robot rid: decoded and checked here (protocol.Act.decode is cheap),
        stored if current."""
        self.received["act"] += 1
        try:
            act = self._decode_act(payload)
        except P.MalformedMessage:
            self.account.malformed += 1
            return
        if act.robot != rid:
            self.account.foreign += 1
            return
        tick = act.tick
        if tick > self.tick:
            self.account.rejected += 1
            return
        if tick <= self._act_tick[rid] or (self._lockstep and tick != self.tick):
            return
        if tick == self.tick and self._expected[rid]:
            self._pending -= 1
            if self._pending <= 0:
                self.lock.notify_all()
        self._act_tick[rid] = tick
        self._act_v[rid] = (act.v_t, act.v_r)
        self._act_flags[rid] = act.flags & _ACT_FLAGS

    def _on_act_bundle(self, key: str, payload: bytes, tag: bytes | None) -> None:
        on_act = self._on_act
        for rid, entry in self._unbundle_acts(key, payload, tag):
            on_act(rid, entry)

    def _on_bundle_alive(self, key: str, alive: bool) -> None:
        """A process's bundle token: while it is up, that process's SENSEs go as one BUNDLE."""
        try:
            span = self.keys.bundle_robots(key)
        except P.MalformedMessage:
            span = None
        if span is None or span.stop > self.n:  # no range of robots of the run
            self.account.foreign += 1
            return
        name = f"{span.start}-{span.stop - 1}"
        if alive:
            self.bundles[name] = span
            if name not in self._bundle_pubs:
                self._bundle_pubs[name] = publisher(self.session,
                                                    self.keys.bundle(name, topic="sense"))
        else:
            self.bundles.pop(name, None)
        self._bundle_of = {r: n for n, robots in self.bundles.items() for r in robots}

    def _on_forged(self) -> None:
        self.received["act"] += 1
        self.account.foreign += 1

    def _on_robot_alive(self, key: str, alive: bool) -> None:
        try:
            rid = int(key.rsplit("/", 1)[-1])
        except ValueError:
            rid = -1
        if not 0 <= rid < self.n:  # a token of no robot of the run
            self.account.foreign += 1
            return
        if self.present[rid] and not alive:
            self.lost[rid] = self.tick
            self.deaths[rid] += 1
        elif alive and not self.present[rid] and rid in self.lost:
            if not self.config.lives:
                # Its records could not be told from its earlier life's (generations.csv
                # has no incarnation column): refused before it produces any.
                self.refused[rid] = self.tick
                return
            self.rejoined[rid] = self.tick
            if self.lives is not None:  # its scheduled life starts at a tick of its own
                life = self.deaths[rid]
                lives = self.lives[rid]
                self.admit_at[rid] = lives[life].start if life < len(lives) else 2**62
        self.present[rid] = alive
        self.alive[rid] = alive and self.admit_at[rid] <= self.tick
        self._recount()
        self.lock.notify_all()

    def _admit(self, robots: list[int]) -> None:
        """Robots whose scheduled next life starts at this tick join it (lockstep: once their
        new process is up, or after run.start_timeout_s without it)."""
        deadline = time.monotonic() + self.config.start_timeout_s
        while self._lockstep and not self.present[robots].all():
            if time.monotonic() > deadline:
                missing = [str(r) for r in robots if not self.present[r]]
                print(f"world: robots {','.join(missing)} did not come back for tick "
                      f"{self.tick} within {self.config.start_timeout_s} s", file=sys.stderr)
                break
            self.wait(0.05)
        self.alive[robots] = self.present[robots]
        self._recount()

    def _recount(self) -> None:
        expected = self.alive & self._sensed
        self._expected = expected.tolist()
        self._pending = int((expected & (self._act_ticks() != self.tick)).sum())

    def _act_ticks(self) -> np.ndarray:
        return np.array(self._act_tick, dtype=np.int64)

    def wait(self, timeout: float) -> None:
        """Sleep until a callback notifies or timeout (call with the lock held); on a timeout,
        give the guests a chance to act on their own deadlines."""
        if not self.lock.wait(timeout):
            for g in self.guests:
                g.poll()

    # -- the run ----------------------------------------------------------------------------
    def wait_for_start(self) -> None:
        need = {"recorder"} | ({"broker"} if self.needs_broker else set())
        deadline = time.monotonic() + self.config.start_timeout_s
        with self.lock:
            while not (self.alive.all() and need <= self.others):
                if time.monotonic() > deadline:
                    missing = [str(i) for i in np.flatnonzero(~self.alive)]
                    raise TimeoutError(
                        f"world: not everyone joined within {self.config.start_timeout_s} s: robots "
                        f"missing {','.join(missing) or 'none'}; other nodes missing "
                        f"{','.join(sorted(need - self.others)) or 'none'}")
                self.wait(0.05)

    def _flags(self, received: np.ndarray) -> np.ndarray:
        flags = np.array(self._act_flags, dtype=np.uint8)
        f = np.where(received, flags | P.ACT_RECEIVED, 0).astype(np.uint8)
        f |= np.where(self.alive, P.ALIVE, 0).astype(np.uint8)
        if not self.needs_broker or "broker" in self.others:
            f |= P.BROKER_UP
        return f

    def _publish_tick(self, flags: np.ndarray, senses: bool = True) -> None:
        """Encode under the lock, publish outside it (callbacks keep running meanwhile)."""
        with self.lock:
            w = self.world
            poses = np.column_stack([w.positions, w.angles])
            state = P.State(self.tick, flags, poses, w.food).encode()
            live = np.flatnonzero(self.alive) if senses else np.zeros(0, dtype=np.int64)
            self._sensed[:] = False
            self._sensed[live] = True
            payloads = P.encode_senses(self.tick, live, flags[live], w.collected[live],
                                       w.sensors[live], w.odometry[live])
            self._recount()
            groups = self._sense_groups(live.tolist(), payloads)
        for pub, entries in groups:
            if isinstance(entries, bytes):
                pub.put(entries)
            else:
                pub.put(P.encode_bundle(self.tick, entries))
                self.sent["bundle"] += 1
        auth.put(self.state_pub, state, self._world_key)
        self.sent["state"] += 1
        self.sent["sense"] += len(live)

    def _sense_groups(self, live: list[int], payloads: list[bytes]) -> list[tuple]:
        """(publisher, payload) for each robot outside a bundle, (publisher, [payloads]) for
        each bundle, in the order of each group's first robot."""
        pubs = self.sense_pubs
        if not self.bundles:
            return list(zip([pubs[i] for i in live], payloads, strict=True))
        groups: list[tuple] = []
        bundled: dict[str, list[bytes]] = {}
        bundle_of = self._bundle_of
        for i, payload in zip(live, payloads, strict=True):
            name = bundle_of.get(i)
            if name is None:
                groups.append((pubs[i], payload))
            elif name in bundled:
                bundled[name].append(payload)
            else:
                bundled[name] = [payload]
                groups.append((self._bundle_pubs[name], bundled[name]))
        return groups

    def run(self) -> dict:
        self.wait_for_start()
        start = time.perf_counter()
        last_progress = 0.0
        with self.lock:
            flags = self._flags(np.zeros(self.n, dtype=bool))
        period = 1.0 / self.config.tick_hz
        next_tick_at = time.perf_counter()
        for t in range(self.steps):
            with self.lock:
                self.tick = t
                if t in self.returns:
                    self._admit(self.returns[t])
            self._publish_tick(flags)
            with self.lock:
                if self._lockstep:
                    received = self._collect_lockstep()
                else:
                    next_tick_at += period
                    received = self._collect_realtime(t, next_tick_at)
                flags = self._flags(received)
                self.world.step(np.where((received & self.alive)[:, None],
                                         np.array(self._act_v), 0.0))
            now = time.perf_counter()
            if now - last_progress > PROGRESS_EVERY_S:
                last_progress = now
                self.progress_pub.put(P.encode_json(P.Kind.PROGRESS, t, {
                    "tick": t + 1, "steps": self.steps, "elapsed_s": now - start,
                    "alive": int(self.alive.sum())}))
        wall = time.perf_counter() - start
        with self.lock:
            self.tick = self.steps
        self._publish_tick(flags, senses=False)
        self._wait_for_guests()
        return {"ticks": self.steps, "wall_s": wall, "ticks_per_s": self.steps / wall,
                "clock": self.config.clock, "late": self.late, "stale": self.stale,
                "robots_lost": {str(k): v for k, v in sorted(self.lost.items())},
                "robots_rejoined": {str(k): v for k, v in sorted(self.rejoined.items())},
                "robots_refused": {str(k): v for k, v in sorted(self.refused.items())},
                "robots_alive_at_end": int(self.alive.sum()),
                "food_collected": int(self.world.collected_total)}

    def _collect_lockstep(self) -> np.ndarray:
        deadline = time.perf_counter() + self.config.deadline_s
        while self._pending > 0:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                self.late += self._pending
                break
            self.wait(min(remaining, 0.05))
        return self._act_ticks() == self.tick

    def _collect_realtime(self, t: int, until: float) -> np.ndarray:
        while (remaining := until - time.perf_counter()) > 0:
            self.wait(remaining)
        ticks = self._act_ticks()
        fresh = ticks == t
        self.stale += int((self.alive & ~fresh).sum())
        return ticks >= 0

    def _wait_for_guests(self, timeout: float = 5.0) -> None:
        """Let hosted guests finish the last tick's work."""
        end = time.monotonic() + timeout
        with self.lock:
            while not all(g.caught_up(self.steps) for g in self.guests):
                if time.monotonic() > end:
                    print("world: a hosted guest did not catch up", file=sys.stderr)
                    return
                self.wait(0.05)

    def wait_for_recorder(self, limit: float) -> None:
        """Until the recorder's liveliness token goes (its account is written) or `limit` seconds:
        a world that is the run's router keeps it up while late STATS can still reach the
        recorder."""
        end = time.monotonic() + limit
        with self.lock:
            while "recorder" in self.others and time.monotonic() < end:
                self.wait(0.05)

    def finish(self, result: dict) -> None:
        stats = {"role": "world", **self.account.stats(), "intruders": self.intruders, **result}
        self.stats_pub.put(P.encode_json(P.Kind.STATS, self.steps, stats))
        self.end_pub.put(P.encode_json(P.Kind.END, self.steps, result))


def serve(argv: list[str] | None, make_guests=None, prog: str = "python -m swarmevo.world",
          description: str = "The world node.") -> int:
    """Entry point shared with the launcher's world-plus-broker host."""
    parser = runfile.node_parser(prog, description)
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="act as the run's zenoh router, listening here (e.g. tcp/127.0.0.1:7447)")
    args = parser.parse_args(argv)
    config, keys, session = runfile.join(parser, args, args.listen)
    watch = access.SessionWatch(session, access.read_credentials(args.credentials)) \
        if args.listen and args.credentials else None
    try:
        mailbox = Mailbox(direct=True)
        with mailbox.lock:
            signing = auth.MacKeys.load(args.secret_file)
            guests = make_guests(session, keys, config, mailbox, signing) if make_guests else []
            node = WorldNode(session, keys, config["run"], config["world"], mailbox, guests,
                             signing)
            mailbox.start(node.dispatch)
        result = node.run()
        if watch is not None:
            node.intruders = watch.stop()
        for g in guests:
            finish = getattr(g, "finish", None)
            if finish:
                finish()
        node.finish(result)
        if args.listen:
            node.wait_for_recorder(P.STATS_WAIT_S + 1.0)
        else:
            time.sleep(0.1)
        return 0
    except TimeoutError as e:
        print(e, file=sys.stderr)
        return 1
    finally:
        session.close()


def main(argv: list[str] | None = None) -> int:
    return serve(argv)
