"""Benchmark: a robot process's cost per robot-tick, by phase, in microseconds (not a test).

For each process size K (--robots), a robot process of its own (this script with --child,
started as `python -m swarmevo.robot` would be: a zenoh client of this process's router on
tcp/127.0.0.1, scouting off, one zenoh thread when K <= robot.config.SMALL_PROCESS, as
runfile.join opens it) runs the robot node itself (robot.node.host with RobotNode, robots 0..K-1:
the uncompiled batch on lists up to SMALL_PROCESS robots, the compiled one above, as the node
picks). This process is the world: it replays, in lockstep, the ticks of an inline Simulation of
the swarm (--swarm robots, defaults otherwise: the main job's task, selection and seed) stepped
beforehand: per tick t the INBOX(t - 1) of every hosted robot whose ACT(t - 1) said it
listened (the Simulation's deliveries, encoded by protocol.encode_inboxes), then SENSE(t) of each
(the Simulation's readings, encoded by protocol.encode_senses, the flags from the robots' ACTs
as the world sets them); then it waits for K ACTs. The node's batch draws from the Simulation's
robot streams, so its robots are the Simulation's robots 0..K-1 (the table's "ACTs as inline"
counts the commands equal to the Simulation's, bit for bit). The node's callbacks run in
zenoh's thread as in a run; the phases are timed by wrapping what the node calls, in the
child only, so the code measured is the node's own:

- decode: protocol.Sense.decoder's function (node._decode_sense), SENSE payload -> readings;
- inbox: protocol.Inbox.decode and node._receive (the genomes a listening robot takes in);
- act: RobotBatch.step_rows (credit, phase changes with selection and mutation, controller,
  advance, masks);
- encode: RobotBatch.outputs, protocol.encode_act, encode_broadcast_raw, genome_bytes (once a
  generation) and Telemetry.encode (when a generation ends);
- publish: the zenoh put of every ACT, BROADCAST and TELEMETRY (the node's publishers);
- glue: the node's callbacks (_on_inbox, _on_sense with _step_ready and _step) less all of
  the above and less the wrappers' own cost (measured in the child, a no-op wrapped);
- tick: the callbacks' whole time, the wrappers' cost taken off.

Per robot-tick: divided by K x the timed ticks (the mean), or each tick's own time divided by K
(the median of the ticks, a second table: less moved by other work on a shared machine);
"process tick" is K x tick. Not timed: zenoh's own receiving and its callback's entry into
Python (bench/bare_loop.py measures the transport). The first --warmup ticks are not timed
(numba's cache load); with the defaults the timed ticks 200-2,199 hold every robot's first
listening phase and the end of its first generation (T_e of 1,500-2,000 ticks, then 200 of
listening), so about a tenth of the robot-ticks listen, as over a whole run.

Batching (--batch k): in the process of K = k robots (its zenoh threads as the node's), in its
zenoh thread (a probe from this process starts each burst, the next once the last one's
messages are in), for messages of ACT's and of BROADCAST's size: k puts of one message each on k
publishers (the node's way: one key per robot) in a row; the same with --spacing-us of work
before each put (as the node encodes between its puts; only the puts timed); one put of a
payload k times as large. The three take turns (each follows each as often); µs per message,
the median of --batch-reps probes, and what one put saves per k messages (at k = 1 both are one
put: that row shows the method's own offset). Only the sender's put is timed, not what the
receiver saves.

The machine's cores and load average at the start and the end are printed with the tables;
--json FILE writes everything (means, medians, counts, the probes' means too).

    python bench/robot_node_cost.py [--robots 1,5,25,50] [--ticks 2000] [--warmup 200]
                                    [--batch 1,5,25] [--batch-reps 1000] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
from swarmevo.comms.session import (  # noqa: E402
    direct_callback,
    free_port,
    is_put,
    open_session,
    publisher,
)
from swarmevo.robot import node as robot_node  # noqa: E402
from swarmevo.robot.config import SMALL_PROCESS  # noqa: E402
from swarmevo.shared import protocol as P  # noqa: E402
from swarmevo.shared import tasks  # noqa: E402

PHASES = ("decode", "inbox", "act", "encode", "publish", "glue")
WRAPPED = ("decode", "inbox", "act", "encode", "publish")
RUN_ID = "nodecost"
PROBE = struct.Struct("<IIBB")  # k, message bytes, mode (MODES), counted
MODES = ("k puts", "k puts, spaced", "one put")
FIRST_TICK_S, TICK_S, ALIVE_S = 600.0, 60.0, 120.0


# -- the robot process (--child) -----------------------------------------------------------------


class Clock:
    """Seconds spent and calls made per phase since the last reset (the start of the timed
    ticks), and both as they stood after each tick the node stepped (`marks`)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.spent = dict.fromkeys(("tick", *WRAPPED), 0.0)
        self.calls = dict.fromkeys(("tick", *WRAPPED), 0)
        self.marks: list[list[float]] = []

    def mark(self) -> None:
        self.marks.append([*self.spent.values(), *self.calls.values()])


CLOCK = Clock()
NODE: list[robot_node.RobotNode] = []


def timed(phase: str, fn: Any) -> Any:
    """fn, its time and calls added to CLOCK under `phase`."""
    perf = time.perf_counter

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = perf()
        try:
            return fn(*args, **kwargs)
        finally:
            CLOCK.spent[phase] += perf() - start
            CLOCK.calls[phase] += 1

    return wrapper


def wrapper_cost(n: int = 20_000, repeat: int = 25) -> tuple[float, float]:
    """(what a call through `timed` adds to its caller's time, what it adds to the time it
    records), seconds per call, least of `repeat` rounds."""
    perf, outer, inner = time.perf_counter, [], []

    def noop(*args: Any) -> None:
        return None

    for _ in range(repeat):
        saved = CLOCK.spent["encode"], CLOCK.calls["encode"]
        wrapped = timed("encode", noop)
        start = perf()
        for _ in range(n):
            noop(1)
        plain = perf() - start
        before = CLOCK.spent["encode"]
        start = perf()
        for _ in range(n):
            wrapped(1)
        through = perf() - start
        outer.append((through - plain) / n)
        inner.append((CLOCK.spent["encode"] - before - plain) / n)
        CLOCK.spent["encode"], CLOCK.calls["encode"] = saved
    return max(0.0, min(outer)), max(0.0, min(inner))


class TimedNode(robot_node.RobotNode):
    """The robot node, its callbacks timed whole and what they call timed by phase."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        b = self.batch
        b.step_rows = timed("act", b.step_rows)
        b.outputs = timed("encode", b.outputs)
        self._decode_sense = timed("decode", self._decode_sense)
        self._receive = timed("inbox", self._receive)
        for pubs in (self.act_pubs, self.broadcast_pubs, self.telemetry_pubs):
            pubs[:] = [SimpleNamespace(put=timed("publish", p.put)) for p in pubs]
        NODE.append(self)

    def _on_sense(self, i: int, payload: bytes) -> None:
        last, start = self.last_tick, time.perf_counter()
        try:
            super()._on_sense(i, payload)
        finally:
            CLOCK.spent["tick"] += time.perf_counter() - start
            CLOCK.calls["tick"] += 1
            if self.last_tick != last:
                CLOCK.mark()

    def _on_inbox(self, i: int, payload: bytes) -> None:
        start = time.perf_counter()
        try:
            super()._on_inbox(i, payload)
        finally:
            CLOCK.spent["tick"] += time.perf_counter() - start
            CLOCK.calls["tick"] += 1


def instrument_protocol() -> None:
    """The codecs the node calls through the protocol module, timed (this process only)."""
    P.encode_act = timed("encode", P.encode_act)
    P.encode_broadcast_raw = timed("encode", P.encode_broadcast_raw)
    P.genome_bytes = timed("encode", P.genome_bytes)
    P.Telemetry.encode = timed("encode", P.Telemetry.encode)
    P.Inbox.decode = staticmethod(timed("inbox", P.Inbox.decode))


class Prober:
    """Serves the batching probes: one probe, one burst of puts in one of MODES."""

    def __init__(self, session: Any, root: str, k: int, spacing_us: float) -> None:
        self.separate = [publisher(session, f"{root}/bench/separate/{j}") for j in range(k)]
        self.joined = publisher(session, f"{root}/bench/joined")
        self.spacing = spacing_us * 1e-6
        self.results: dict[int, list[list[float]]] = {}  # bytes -> per mode, seconds a probe
        self.sub = session.declare_subscriber(f"{root}/bench/probe", direct_callback(self.probe))

    def probe(self, sample: Any) -> None:
        k, size, mode, counted = PROBE.unpack(sample.payload.to_bytes())
        perf, one = time.perf_counter, bytes(size)
        if mode == 0:  # k puts in a row
            start = perf()
            for p in self.separate[:k]:
                p.put(one)
            spent = perf() - start
        elif mode == 1:  # k puts, each after `spacing` of work (the node encodes in between)
            spent = 0.0
            for p in self.separate[:k]:
                until = perf() + self.spacing
                while perf() < until:
                    pass
                start = perf()
                p.put(one)
                spent += perf() - start
        else:  # one put of the k messages together
            whole = bytes(k * size)
            start = perf()
            self.joined.put(whole)
            spent = perf() - start
        if counted:
            self.results.setdefault(size, [[] for _ in MODES])[mode].append(spent)


def child(endpoint: str, spec: dict[str, Any]) -> None:
    """The robot process: a client of `endpoint` that serves the batching probes and (spec
    "node") hosts robots 0..K-1 until END; prints what it measured as one JSON line."""
    from swarmevo.shared.config import config_from_dict
    from swarmevo.shared.runconfig import SECTION_NAMES

    k, keys = spec["robots"], P.KeyExprs(RUN_ID)
    session = open_session("client", [endpoint], bounded_output=k <= SMALL_PROCESS)
    try:
        outer, inner = wrapper_cost() if spec["node"] else (0.0, 0.0)
        prober = Prober(session, keys.root, k if spec["batch"] else 0, spec["spacing_us"])

        def reset(sample: Any) -> None:
            with NODE[0].mailbox.lock:
                CLOCK.reset()

        reset_sub = session.declare_subscriber(f"{keys.root}/bench/reset", direct_callback(reset))
        ended = threading.Event()
        end_sub = session.declare_subscriber(keys.end, direct_callback(lambda s: ended.set()))
        token = session.liveliness().declare_token(f"{keys.root}/bench/alive")
        out: dict[str, Any] = {"robots": k}
        if spec["node"]:
            config = config_from_dict(spec["config"])
            instrument_protocol()
            robot_node.RobotNode = TimedNode  # host() builds the node it hosts from this name
            node = robot_node.host(session, keys, {n: getattr(config, n) for n in SECTION_NAMES},
                                   list(range(k)))
            out.update(spent=CLOCK.spent, calls=CLOCK.calls, marks=CLOCK.marks,
                       wrapper_s=[outer, inner],
                       compiled=node.batch.compiled, sent=dict(node.sent),
                       numba_imported="numba" in sys.modules)
        else:
            ended.wait(ALIVE_S + 600)
        out["batching"] = {str(size): r for size, r in prober.results.items()}
        print(json.dumps(out), flush=True)
        del reset_sub, end_sub, token
    finally:
        session.close()


# -- the world side ----------------------------------------------------------------------------


class Trace:
    """An inline Simulation's ticks for robots 0..hosted-1: readings at the start of each tick,
    the deliveries and commands of each tick."""

    def __init__(self, config: dict[str, Any], ticks: int, hosted: int) -> None:
        # imported here: a robot process (this script with --child) never imports numba unless
        # its batch is compiled, as a robot node's
        from swarmevo.config import config_from_dict
        from swarmevo.simulation import Simulation

        sim = Simulation(config_from_dict(config))
        w = sim.world
        self.sensors = np.empty((ticks, hosted, w.sensors.shape[1]))
        self.odometry = np.empty((ticks, hosted, 2))
        self.collected = np.empty((ticks, hosted), dtype=np.int64)
        self.actions = np.empty((ticks, hosted, 2))
        self.deliveries = []
        for t in range(ticks):
            self.sensors[t], self.odometry[t] = w.sensors[:hosted], w.odometry[:hosted]
            self.collected[t] = w.collected[:hosted]
            sim.step()
            self.actions[t] = np.asarray(sim.robots.actions)[:hosted]
            d = sim.deliveries
            keep = d.receivers < hosted
            self.deliveries.append(type(d)(*(np.array(a[keep]) for a in d)))


class Replay:
    """The world's side of one robot process: replays the trace in lockstep and counts what
    arrives."""

    def __init__(self, session: Any, k: int, trace: Trace | None, warmup: int) -> None:
        self.keys, self.k, self.trace, self.warmup = P.KeyExprs(RUN_ID), k, trace, warmup
        root = self.keys.root
        self.cond = threading.Condition()
        self.pending = 0
        self.alive: set[str] = set()
        # The world node's rule for SENSE's flags (WorldNode._flags), on what it reads of the
        # world: the hosted robots' last ACT flags as it keeps them, all alive, the broker in the
        # world (a run on defaults). Imported here: a robot process never imports the world.
        from swarmevo.world.node import _ACT_FLAGS, WorldNode

        self.sense_flags, self.act_flags = WorldNode._flags, _ACT_FLAGS
        self.world = SimpleNamespace(_act_flags=[0] * k, alive=np.ones(k, dtype=bool),
                                     needs_broker=False, others=set())
        self.arrived = dict.fromkeys(("act", "broadcast", "telemetry"), 0)
        self.window = dict.fromkeys(("robot_ticks", "listening", "broadcasts", "generations",
                                     "inboxes", "deliveries", "acts_as_inline"), 0)
        self.timing = False
        self.subs = [
            session.declare_subscriber(self.keys.act("*"), direct_callback(self._on_act)),
            session.declare_subscriber(self.keys.bundle("*", topic="act"),
                                       direct_callback(self._on_acts)),
            session.declare_subscriber(self.keys.broadcast("*"),
                                       direct_callback(lambda s: self._count("broadcast"))),
            session.declare_subscriber(self.keys.bundle("*", topic="broadcast"), direct_callback(
                lambda s: self._count("broadcast", len(P.split_bundle(s.payload.to_bytes()))))),
            session.declare_subscriber(self.keys.telemetry("*"),
                                       direct_callback(lambda s: self._count("telemetry"))),
            session.declare_subscriber(f"{root}/bench/separate/*", direct_callback(self._done)),
            session.declare_subscriber(f"{root}/bench/joined", direct_callback(self._done)),
            session.liveliness().declare_subscriber(f"{root}/**", self._on_alive, history=True)]
        self.sense_pubs = [publisher(session, self.keys.sense(r)) for r in range(k)]
        self.sense_bundle_pub = publisher(session, self.keys.bundle(0, k - 1, "sense"))
        self.inbox_pubs = [publisher(session, self.keys.inbox(r)) for r in range(k)]
        self.probe_pub = publisher(session, f"{root}/bench/probe")
        self.reset_pub = publisher(session, f"{root}/bench/reset")
        self.end_pub = publisher(session, self.keys.end)

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        for p in (*self.sense_pubs, self.sense_bundle_pub, *self.inbox_pubs, self.probe_pub,
                  self.reset_pub,
                  self.end_pub):
            p.undeclare()

    def _on_alive(self, sample: Any) -> None:
        with self.cond:
            (self.alive.add if is_put(sample.kind) else self.alive.discard)(str(sample.key_expr))
            self.cond.notify_all()

    def _count(self, what: str, n: int = 1) -> None:
        self.arrived[what] += n

    def _done(self, sample: Any = None) -> None:
        with self.cond:
            self.pending -= 1
            if self.pending <= 0:
                self.cond.notify_all()

    def _on_acts(self, sample: Any) -> None:
        """A bundling node's ACTs of a tick (docs/protocol.md §5, BUNDLE)."""
        for entry in P.split_bundle(sample.payload.to_bytes()):
            self._act(entry)

    def _on_act(self, sample: Any) -> None:
        self._act(sample.payload.to_bytes())

    def _act(self, payload: bytes) -> None:
        m = P.Act.decode(payload)
        self.arrived["act"] += 1
        self.world._act_flags[m.robot] = m.flags & self.act_flags
        if self.timing:
            w = self.window
            w["robot_ticks"] += 1
            w["listening"] += bool(m.flags & P.LISTENING)
            w["broadcasts"] += bool(m.flags & P.BROADCAST_SENT)
            w["generations"] += bool(m.flags & P.GENERATION_DONE)
            w["acts_as_inline"] += bool((m.v_t, m.v_r) == tuple(self.trace.actions[m.tick, m.robot]))
        self._done()

    def wait_alive(self, names: list[str]) -> None:
        with self.cond:
            if not self.cond.wait_for(lambda: set(names) <= self.alive, ALIVE_S):
                raise RuntimeError(f"robot process of {self.k}: not alive within {ALIVE_S} s")

    def _wait(self, timeout: float, what: str) -> None:
        with self.cond:
            if not self.cond.wait_for(lambda: self.pending <= 0, timeout):
                raise RuntimeError(f"robot process of {self.k}: no {what} within {timeout} s")

    def probe(self, sizes: list[int], reps: int, warm: int) -> None:
        """reps counted probes of each message size and mode (after warm uncounted ones),
        interleaved, each once the last one's messages are in."""
        for rep in range(warm + reps):
            for size in sizes:
                for mode in np.roll(range(len(MODES)), rep).tolist():  # each after each
                    with self.cond:
                        self.pending = 1 if mode == 2 else self.k
                    self.probe_pub.put(PROBE.pack(self.k, size, mode, rep >= warm))
                    self._wait(TICK_S, "batching probe's messages")

    def _inboxes(self, t: int) -> None:
        """INBOX(t) for the hosted robots whose ACT(t) said they listened."""
        listening = np.flatnonzero(np.array(self.world._act_flags) & P.LISTENING)
        if not listening.size:
            return
        d = self.trace.deliveries[t]
        payloads = P.encode_inboxes(t, listening, d.receivers, d.senders, d.generations,
                                    d.fitness, d.genomes)
        for r, payload in zip(listening.tolist(), payloads, strict=True):
            self.inbox_pubs[r].put(payload)
        if self.timing:
            self.window["inboxes"] += len(payloads)
            self.window["deliveries"] += int(np.isin(d.receivers, listening).sum())

    def replay(self) -> None:
        tr, ids = self.trace, np.arange(self.k)
        for t in range(len(tr.actions)):
            if t == self.warmup:
                self.reset_pub.put(b"reset")
                self.timing = True
            if t:
                self._inboxes(t - 1)
            flags = self.sense_flags(self.world, np.full(self.k, t > 0))
            payloads = P.encode_senses(t, ids, flags, tr.collected[t, :self.k],
                                       tr.sensors[t, :self.k], tr.odometry[t, :self.k])
            with self.cond:
                self.pending = self.k
            if self.keys.alive("bundle", f"0-{self.k - 1}") in self.alive:  # as the world does
                self.sense_bundle_pub.put(P.encode_bundle(t, payloads))
            else:
                for pub, payload in zip(self.sense_pubs, payloads, strict=True):
                    pub.put(payload)
            self._wait(FIRST_TICK_S if t == 0 else TICK_S, f"ACT for every robot at tick {t}")
        self._inboxes(len(tr.actions) - 1)  # the node waits for its last INBOX after END


def measure(session: Any, k: int, node: bool, batch: bool, trace: Trace | None,
            a: argparse.Namespace) -> dict[str, Any]:
    """Start a robot process of k robots, replay the trace to it (node) and probe it (batch)."""
    spec = {"robots": k, "node": node, "batch": batch, "config": config_dict(a),
            "spacing_us": a.spacing_us}
    replay = Replay(session, k, trace, a.warmup)
    proc = subprocess.Popen([sys.executable, __file__, "--child", a.endpoint, json.dumps(spec)],
                            stdout=subprocess.PIPE, text=True)
    try:
        keys = replay.keys
        replay.wait_alive([f"{keys.root}/bench/alive"]
                          + ([keys.alive("robots", f"0-{k - 1}")] if node else []))
        if batch:
            replay.probe(message_sizes(a.task), a.batch_reps, max(10, a.batch_reps // 10))
        if node:
            replay.replay()
        replay.end_pub.put(P.encode_json(P.Kind.END, a.warmup + a.ticks, {}))
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        replay.close()
    if proc.returncode:
        raise RuntimeError(f"robot process of {k}: exit status {proc.returncode}")
    result = json.loads(out)
    result["window"], result["arrived"] = replay.window, replay.arrived
    return result


def config_dict(a: argparse.Namespace) -> dict[str, Any]:
    return {"run": {"task": a.task, "robots": a.swarm, "seed": a.seed, "steps": a.warmup + a.ticks}}


def message_sizes(task: str) -> list[int]:
    """The bytes of ACT and of BROADCAST for the task's genome."""
    return [P.ACT_LAYOUT.size, P.broadcast_layout(tasks.task(task).genome_size).size]


def node_us(spent: dict[str, float], calls: dict[str, int], outer: float, inner: float,
            robot_ticks: int) -> dict[str, float]:
    """µs per robot-tick of each phase, the wrappers' cost taken off (see the docstring)."""
    us = {p: 1e6 * (spent[p] - calls[p] * inner) / robot_ticks for p in WRAPPED}
    us["tick"] = 1e6 * (spent["tick"] - sum(calls[p] for p in WRAPPED) * outer) / robot_ticks
    us["glue"] = us["tick"] - sum(us[p] for p in WRAPPED)
    return {p: us[p] for p in (*PHASES, "tick")}


def node_row(r: dict[str, Any]) -> dict[str, Any]:
    """The mean over the timed ticks and the median of the ticks, µs per robot-tick."""
    k, (outer, inner) = r["robots"], r["wrapper_s"]
    mean = node_us(r["spent"], r["calls"], outer, inner, r["calls"]["decode"])
    names = ("tick", *WRAPPED)
    marks = np.diff(np.array([[0.0] * 2 * len(names)] + r["marks"]), axis=0)
    ticks = [node_us(dict(zip(names, m[:len(names)], strict=True)),
                     dict(zip(names, m[len(names):], strict=True)), outer, inner, k)
             for m in marks]
    median = {p: float(np.median([t[p] for t in ticks])) for p in (*PHASES, "tick")}
    return {"robots": k, "form": "compiled" if r["compiled"] else "lists",
            "zenoh_io": "one thread" if k <= SMALL_PROCESS else "writer thread",
            "us_per_robot_tick": mean, "median_us_per_robot_tick": median,
            "process_tick_us": k * mean["tick"], "median_process_tick_us": k * median["tick"],
            "window": r["window"], "messages_sent": r["sent"], "messages_arrived": r["arrived"],
            "wrapper_us_per_call": {"outer": 1e6 * outer, "inner": 1e6 * inner},
            "numba_imported": r["numba_imported"]}


def batch_rows(k: int, r: dict[str, Any], sizes: list[int]) -> list[dict[str, Any]]:
    """µs per message of each mode (median and mean of the probes) and what one put saves."""
    rows = []
    for size, name in zip(sizes, ("ACT", "BROADCAST"), strict=True):
        probes = r["batching"][str(size)]
        row = {"k": k, "message": name, "bytes": size, "probes": len(probes[0])}
        for key, samples in zip(("separate", "spaced", "joined"), probes, strict=True):
            row[f"{key}_us_per_message"] = 1e6 * float(np.median(samples)) / k
            row[f"{key}_mean_us_per_message"] = 1e6 * float(np.mean(samples)) / k
        row["saved_us_per_k"] = k * (row["separate_us_per_message"] - row["joined_us_per_message"])
        row["saved_spaced_us_per_k"] = k * (row["spaced_us_per_message"]
                                            - row["joined_us_per_message"])
        rows.append(row)
    return rows


TABLE_HEAD = ("| robots | form | zenoh I/O | " + " | ".join(PHASES) + " | tick | process tick |\n"
              + "|---" * (len(PHASES) + 5) + "|")


def table_row(row: dict[str, Any], which: str) -> str:
    us = row[f"{which}us_per_robot_tick"]
    return (f"| {row['robots']} | {row['form']} | {row['zenoh_io']} | "
            + " | ".join(f"{us[q]:.2f}" for q in (*PHASES, "tick"))
            + f" | {row[f'{which}process_tick_us']:.0f} |")


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        child(argv[1], json.loads(argv[2]))
        return
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--robots", default="1,5,25,50", help="robots per process, one process each")
    p.add_argument("--ticks", type=int, default=2000, help="timed ticks per process")
    p.add_argument("--warmup", type=int, default=200, help="untimed ticks before them")
    p.add_argument("--batch", default="1,5,25",
                   help="k of the batching measurement ('' for none), in a process of k robots")
    p.add_argument("--batch-reps", type=int, default=1000,
                   help="probes per k, message size and mode")
    p.add_argument("--spacing-us", type=float, default=5.0,
                   help="work between the spaced puts of the batching probe, µs")
    p.add_argument("--swarm", type=int, default=0,
                   help="robots in the replayed world; 0: 50, or the largest process if larger")
    p.add_argument("--task", default="foraging", help="the replayed world's task")
    p.add_argument("--seed", type=int, default=0, help="the replayed run's seed")
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the results here")
    a = p.parse_args(argv)
    robots = [int(v) for v in a.robots.split(",") if v]
    batch = [int(v) for v in a.batch.split(",") if v]
    a.swarm = a.swarm or max([50, *robots])
    if a.swarm < max(robots, default=0) or min(robots + batch, default=1) < 1:
        p.error("every process needs 1 to --swarm robots")
    start_load = load()
    print(f"robot node cost: {a.task}, seed {a.seed}, a world of {a.swarm} robots, {a.warmup} "
          f"untimed + {a.ticks} timed lockstep ticks per process; {os.cpu_count()} cores, load "
          f"average {start_load} (1, 5, 15 min) at the start", flush=True)
    trace = Trace(config_dict(a), a.warmup + a.ticks, max(robots, default=1)) if robots else None
    a.endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session("router", listen=[a.endpoint])
    sizes = message_sizes(a.task)
    nodes, batching = [], []
    print("\nµs per robot-tick, the mean over the timed ticks (process tick: µs per tick of the "
          "whole process)\n")
    print(TABLE_HEAD, flush=True)
    try:
        for k in sorted(set(robots) | set(batch)):
            r = measure(session, k, k in robots, k in batch, trace if k in robots else None, a)
            if k in batch:
                batching += batch_rows(k, r, sizes)
            if k in robots:
                nodes.append(node_row(r))
                print(table_row(nodes[-1], ""), flush=True)
    finally:
        session.close()
    if nodes:
        print("\nµs per robot-tick, the median tick (each phase's own median)\n")
        print(TABLE_HEAD)
        for row in nodes:
            print(table_row(row, "median_"))
    print("\nthe timed ticks (robot-ticks; ACTs equal to the inline run's; messages arrived of "
          "those sent)\n")
    print("| robots | robot-ticks | listening | broadcasts | generations ended | INBOXes "
          "(deliveries) | ACTs as inline | arrived / sent |")
    print("|---|---|---|---|---|---|---|---|")
    for row in nodes:
        w, sent, got = row["window"], row["messages_sent"], row["messages_arrived"]
        print(f"| {row['robots']} | {w['robot_ticks']} | {w['listening']} | {w['broadcasts']} | "
              f"{w['generations']} | {w['inboxes']} ({w['deliveries']}) | {w['acts_as_inline']} | "
              f"{sum(got.values())} / {sum(sent.values())} |")
    if batching:
        print(f"\nbatching: k puts of one message each (in a row, or each after {a.spacing_us:g} µs "
              f"of work) against one put of the k messages: µs per message, the median of "
              f"{a.batch_reps} probes; saved: µs per k messages\n")
        print("| k | message | bytes | k puts | k puts, spaced | one put | saved (in a row) | "
              "saved (spaced) |")
        print("|---|---|---|---|---|---|---|---|")
        for b in batching:
            print(f"| {b['k']} | {b['message']} | {b['bytes']} | {b['separate_us_per_message']:.2f} "
                  f"| {b['spaced_us_per_message']:.2f} | {b['joined_us_per_message']:.2f} | "
                  f"{b['saved_us_per_k']:.1f} | {b['saved_spaced_us_per_k']:.1f} |")
    end_load = load()
    if nodes:
        def spread(key: str) -> str:
            v = [n["wrapper_us_per_call"][key] for n in nodes]
            return f"{min(v):.2f}-{max(v):.2f}"

        print(f"\nwrappers' cost taken off (measured in each robot process): {spread('outer')} µs a "
              f"call from the caller's time, {spread('inner')} µs from the time recorded; numba "
              f"imported in the robot processes: "
              + ", ".join(f"{n['robots']}: {'yes' if n['numba_imported'] else 'no'}" for n in nodes))
    print(f"load average {end_load} at the end")
    if a.json:
        a.json.write_text(json.dumps({
            "machine": {"cores": os.cpu_count(),
                        "load_average_start": [float(v) for v in start_load.split()],
                        "load_average_end": [float(v) for v in end_load.split()]},
            "settings": {"task": a.task, "seed": a.seed, "swarm": a.swarm, "warmup": a.warmup,
                         "ticks": a.ticks, "robots": robots, "batch": batch,
                         "batch_reps": a.batch_reps, "spacing_us": a.spacing_us,
                         "small_process": SMALL_PROCESS},
            "phases": list(PHASES), "node": nodes, "batching": batching}, indent=1) + "\n")


if __name__ == "__main__":
    main()
