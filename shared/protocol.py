"""The wire protocol: key expressions and the codecs of every message (docs/protocol.md).

Every payload starts with the same 8-byte header, little-endian: version u8, kind u8, count u16,
tick u32. A payload whose version is not VERSION, whose kind is not the expected one, or whose
length does not match its count is rejected with MalformedMessage (receivers count and drop it).
Bulk fields are float64, so readings and commands cross the wire exactly.

Each binary layout is written once, as named fields (`Layout`); its struct (one payload) and its
numpy dtype (many payloads at once) are both made from that. Every node encodes and decodes
through this module. Two decoders are per-message hot paths and use no numpy: the robot node's
SENSE decoder (`Sense.decoder(S)`) and the world's ACT decoder (`Act.decode`), each one struct
unpack, the checks, and a named tuple.
"""

import functools
import json
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, NamedTuple

import numpy as np
from swarmevo.shared import generation, tasks
from swarmevo.shared.generation import GenerationRecord, PoolEntry

VERSION = 2
STATS_WAIT_S = 5.0
"""How long after END the recorder waits for the STATS of every node alive at END (docs/protocol.md
§8); a world that is the run's router stays up that long (and a second more) for it."""

FINAL_INBOX_WAIT_S = 1.0
"""How long after END a lockstep robot process waits for the INBOX of the run's last tick, which a
separate broker may send after END, before it publishes its STATS (docs/protocol.md §8)."""


class Kind(IntEnum):
    SENSE = 1
    ACT = 2
    BROADCAST = 3
    INBOX = 4
    TELEMETRY = 5
    STATE = 6
    END = 7
    STATS = 8
    PROGRESS = 9
    LOST = 10
    BUNDLE = 11


class MalformedMessage(ValueError):
    """A payload that does not decode; receivers drop it and count it."""


# Flags carried per robot in SENSE (for that robot) and STATE (for all robots).
ACT_RECEIVED = 1   # the robot's command for the previous tick arrived in time (lockstep)
LISTENING = 2      # it was listening at the previous tick (expects an INBOX for that tick)
BROADCAST_SENT = 4  # it broadcast at the previous tick
GENERATION_DONE = 8  # it finished a generation at the previous tick (sent TELEMETRY)
ALIVE = 16         # its liveliness token is present
BROKER_UP = 32     # the world sees a broker: a robot listening at t - 1 waits for INBOX(t - 1)


def n_sensors(task: str) -> int:
    """Sensor readings per robot in SENSE for the task named `task`: the columns of its sensor
    groups, in the task's order (shared/tasks.py, Task.groups)."""
    return tasks.task(task).n_sensors


class KeyExprs:
    """Key expressions of one run: everything lives under swarmevo/<run_id>/."""

    def __init__(self, run_id: str) -> None:
        if not run_id or any(c in run_id for c in "/*$?#"):
            raise ValueError(f"run id {run_id!r} must be a non-empty key chunk")
        self.root = f"swarmevo/{run_id}"

    def robot(self, robot: int | str, topic: str) -> str:
        return f"{self.root}/robot/{robot}/{topic}"

    def sense(self, robot: int | str) -> str:
        return self.robot(robot, "sense")

    def act(self, robot: int | str) -> str:
        return self.robot(robot, "act")

    def broadcast(self, robot: int | str) -> str:
        return self.robot(robot, "broadcast")

    def inbox(self, robot: int | str) -> str:
        return self.robot(robot, "inbox")

    def telemetry(self, robot: int | str) -> str:
        return self.robot(robot, "telemetry")

    @property
    def state(self) -> str:
        return f"{self.root}/world/state"

    @property
    def end(self) -> str:
        return f"{self.root}/world/end"

    @property
    def progress(self) -> str:
        return f"{self.root}/world/progress"

    def stats(self, role: str, name: str = "*") -> str:
        return f"{self.root}/stats/{role}/{name}"

    @property
    def stats_all(self) -> str:
        return f"{self.root}/stats/**"

    @property
    def lost(self) -> str:
        return f"{self.root}/broker/lost"

    def alive(self, role: str, name: str | int = "") -> str:
        return f"{self.root}/alive/{role}" + (f"/{name}" if name != "" else "")

    def bundle(self, first: int | str, last: int | str = "", topic: str = "") -> str:
        """robots/<first>-<last>/<topic>: the bundles of a process hosting robots first..last
        (`bundle("*", topic=...)`: every process's)."""
        chunk = first if last == "" else f"{first}-{last}"
        return f"{self.root}/robots/{chunk}" + (f"/{topic}" if topic else "")

    def bundle_robots(self, key: str) -> range:
        """The robots a robots/<a>-<b>/... key (or an alive/bundle/<a>-<b> token) names
        (MalformedMessage if it is not such a key of this run, or if a > b)."""
        for prefix in (self.root + "/robots/", self.root + "/alive/bundle/"):
            if key.startswith(prefix):
                first, sep, last = key[len(prefix):].split("/", 1)[0].partition("-")
                if sep and first.isascii() and first.isdigit() and last.isascii() \
                        and last.isdigit() and int(first) <= int(last):
                    return range(int(first), int(last) + 1)
                break
        raise MalformedMessage(f"key {key} names no robots a-b of this run")

    def robot_id(self, key: str) -> int:
        """The robot id in a robot/<id>/... key (MalformedMessage if not one of ours)."""
        prefix = self.root + "/robot/"
        if not key.startswith(prefix):
            raise MalformedMessage(f"key {key} is not a robot key of this run")
        chunk = key[len(prefix):].split("/", 1)[0]
        if not (chunk.isascii() and chunk.isdigit()):
            raise MalformedMessage(f"key {key} has no robot id")
        return int(chunk)


_CODES = {"u1": "B", "u2": "H", "u4": "I", "f8": "d"}


class Layout:
    """Named little-endian fields, each (name, type) or (name, type, length) for an array of
    `length`; types u1, u2, u4, f8; no padding. The one definition of a layout, from which its
    struct and its numpy dtype are both made."""

    def __init__(self, *fields: tuple) -> None:
        fmt, dtype, self._index, at = "<", [], {}, 0
        for name, code, *length in fields:
            self._index[name] = at
            if length:
                fmt += f"{length[0]}{_CODES[code]}"
                dtype.append((name, "<" + code, (length[0],)))
                at += length[0]
            else:
                fmt += _CODES[code]
                dtype.append((name, "<" + code))
                at += 1
        self.names = tuple(f[0] for f in fields)
        self.struct = struct.Struct(fmt)
        self.dtype = np.dtype(dtype)
        self.size = self.struct.size

    def index(self, name: str) -> int:
        """Where field `name` (its first value, for an array) is in struct.unpack's tuple."""
        return self._index[name]


_HEADER_FIELDS = (("version", "u1"), ("kind", "u1"), ("count", "u2"), ("tick", "u4"))
HEADER = Layout(*_HEADER_FIELDS).struct


def _message(*fields: tuple) -> Layout:
    """The layout of a whole payload: the header, then `fields`."""
    return Layout(*_HEADER_FIELDS, *fields)


# A genome as BROADCAST carries it and as each INBOX row does.
_GENOME_HEAD = (("sender", "u4"), ("generation", "u4"), ("fitness", "f8"))


def _genome_fields(genes: int) -> tuple:
    return (*_GENOME_HEAD, ("genome", "f8", genes))


@functools.lru_cache(maxsize=16)
def sense_layout(n_sensors: int) -> Layout:
    return _message(("robot", "u4"), ("flags", "u4"), ("collected", "u4"), ("pad", "u4"),
                    ("sensors", "f8", n_sensors), ("odometry", "f8", 2))


ACT_LAYOUT = _message(("robot", "u4"), ("flags", "u4"), ("v_t", "f8"), ("v_r", "f8"))


@functools.lru_cache(maxsize=16)
def broadcast_layout(genes: int) -> Layout:
    return _message(*_genome_fields(genes))


_BROADCAST_HEAD = _message(*_GENOME_HEAD).struct
INBOX_HEAD = Layout(("receiver", "u4"), ("genes", "u4"))  # after the header


@functools.lru_cache(maxsize=16)
def inbox_row(genes: int) -> Layout:
    """One delivery in an INBOX."""
    return Layout(*_genome_fields(genes))


TELEMETRY_LAYOUT = _message(*((name, "f8" if kind is float else "u4")
                              for name, kind in generation.TYPES.items()), ("incarnation", "u4"),
                             ("pad", "u4"))
"""TELEMETRY's fixed part: the generation record's columns by name, then the sender's incarnation
and a zero pad (so the pool's f64s stay 8-aligned); then `count` POOL_ENTRY rows, the genomes
its robot heard (shared/generation.py)."""
POOL_ENTRY = Layout(("sender", "u4"), ("generation", "u4"), ("fitness", "f8"))
STATE_HEAD = Layout(("n_food", "u4"), ("reserved", "u4"))  # after the header
MAX_GENES = 65535


def _header(payload: bytes, kind: Kind, size: int | None = None,
            count: int | None = None) -> tuple[int, int]:
    """(count, tick) of a payload of `kind`, checked: version, kind, then its size and count
    when given; MalformedMessage naming what is wrong otherwise."""
    if len(payload) < HEADER.size:
        raise MalformedMessage(f"{kind.name}: {len(payload)} bytes is shorter than the header")
    version, k, n, tick = HEADER.unpack_from(payload)
    if version != VERSION:
        raise MalformedMessage(f"{kind.name}: version {version}, expected {VERSION}")
    if k != kind:
        raise MalformedMessage(f"{kind.name}: kind {k}, expected {int(kind)}")
    if size is not None and len(payload) != size:
        raise MalformedMessage(f"{kind.name}: {len(payload)} bytes, expected {size}")
    if count is not None and n != count:
        raise MalformedMessage(f"{kind.name}: count {n}, expected {count}")
    return n, tick


def peek_tick(payload: bytes) -> int:
    """The tick of any payload (no validation beyond the length; -1 if too short)."""
    return HEADER.unpack_from(payload)[3] if len(payload) >= HEADER.size else -1


# -- SENSE -----------------------------------------------------------------------------------


class Sense(NamedTuple):
    """world -> robot/<id>/sense: the readings of tick `tick` for one robot. `readings` is the
    row a robot steps on, as SENSE lays it out: the S sensor readings, then the odometry
    (v_t, v_r)."""

    tick: int
    robot: int
    flags: int
    collected: int
    readings: tuple[float, ...]

    @property
    def sensors(self) -> tuple[float, ...]:
        return self.readings[:-2]

    @property
    def odometry(self) -> tuple[float, ...]:
        return self.readings[-2:]

    def encode(self) -> bytes:
        r = np.asarray(self.readings, dtype=np.float64)
        return encode_senses(self.tick, np.array([self.robot]), np.array([self.flags]),
                             np.array([self.collected]), r[None, :-2], r[None, -2:])[0]

    @staticmethod
    def decoder(n_sensors: int) -> Callable[[bytes], "Sense"]:
        """The decoder of SENSE with `n_sensors` readings, what a robot node runs on every
        SENSE: MalformedMessage for a payload of another length, version, kind or count, or
        with a non-finite reading."""
        return _sense_decoder(n_sensors)

    @staticmethod
    def decode(payload: bytes) -> "Sense":
        """Any SENSE, its number of readings taken from its header."""
        count, _ = _header(payload, Kind.SENSE)
        return _sense_decoder(count)(payload)


@functools.lru_cache(maxsize=16)
def _sense_decoder(n_sensors: int) -> Callable[[bytes], Sense]:
    layout = sense_layout(n_sensors)
    unpack, size = layout.struct.unpack, layout.size
    version, kind, count, tick, robot, flags, collected, first = (layout.index(name) for name in (
        "version", "kind", "count", "tick", "robot", "flags", "collected", "sensors"))
    sense, new, finite = int(Kind.SENSE), tuple.__new__, math.isfinite

    def decode(payload: bytes) -> Sense:
        if len(payload) == size:
            f = unpack(payload)
            if f[version] == VERSION and f[kind] == sense and f[count] == n_sensors:
                readings = f[first:]
                if all(map(finite, readings)):
                    return new(Sense, (f[tick], f[robot], f[flags], f[collected], readings))
                raise MalformedMessage("SENSE: a reading is not finite")
        _header(payload, Kind.SENSE, size, n_sensors)
        raise AssertionError("unreachable: the header check raised")

    return decode


def encode_senses(tick: int, robots: np.ndarray, flags: np.ndarray, collected: np.ndarray,
                  sensors: np.ndarray, odometry: np.ndarray) -> list[bytes]:
    """SENSE payloads for many robots at once (one numpy record array, sliced)."""
    n = sensors.shape[1]
    rec = np.zeros(len(robots), sense_layout(n).dtype)
    rec["version"] = VERSION
    rec["kind"] = Kind.SENSE
    rec["count"] = n
    rec["tick"] = tick
    rec["robot"] = robots
    rec["flags"] = flags
    rec["collected"] = collected
    rec["sensors"] = sensors
    rec["odometry"] = odometry
    raw = rec.tobytes()
    size = rec.dtype.itemsize
    return [raw[i * size:(i + 1) * size] for i in range(len(robots))]


# -- ACT -------------------------------------------------------------------------------------


def encode_act(tick: int, robot: int, flags: int, v_t: float, v_r: float) -> bytes:
    return _ACT_PACK(VERSION, Kind.ACT, 0, tick, robot, flags, v_t, v_r)


def _act_decoder() -> Callable[[bytes], "Act"]:
    unpack, size = ACT_LAYOUT.struct.unpack, ACT_LAYOUT.size
    act, new, finite = int(Kind.ACT), tuple.__new__, math.isfinite

    def decode(payload: bytes) -> "Act":
        if len(payload) == size:
            version, kind, count, tick, robot, flags, v_t, v_r = unpack(payload)
            if version == VERSION and kind == act and count == 0:
                if finite(v_t) and finite(v_r):
                    return new(Act, (tick, robot, flags, v_t, v_r))
                raise MalformedMessage("ACT: v_t or v_r is not finite")
        _header(payload, Kind.ACT, size, 0)
        raise AssertionError("unreachable: the header check raised")

    return decode


_ACT_PACK = ACT_LAYOUT.struct.pack


class Act(NamedTuple):
    """robot -> robot/<id>/act: the command (v_t, v_r) for tick `tick`, and the robot's flags."""

    tick: int
    robot: int
    flags: int
    v_t: float
    v_r: float

    def encode(self) -> bytes:
        return encode_act(self.tick, self.robot, self.flags, self.v_t, self.v_r)

    decode = staticmethod(_act_decoder())
    """What the world runs on every ACT: MalformedMessage for a payload of another length,
    version, kind or count (count is 0), or with a non-finite v_t or v_r."""


# -- BROADCAST -------------------------------------------------------------------------------


def genome_bytes(genome: np.ndarray) -> bytes:
    """A genome as BROADCAST and INBOX carry it: little-endian float64, gene order."""
    return np.ascontiguousarray(genome, dtype="<f8").tobytes()


def encode_broadcast(tick: int, sender: int, generation: int, fitness: float,
                     genome: np.ndarray) -> bytes:
    return encode_broadcast_raw(tick, sender, generation, fitness, genome_bytes(genome))


def encode_broadcast_raw(tick: int, sender: int, generation: int, fitness: float,
                         genome: bytes) -> bytes:
    """BROADCAST with the genome already encoded (`genome_bytes`: a robot encodes it once per
    generation, not every tick)."""
    return _BROADCAST_HEAD.pack(VERSION, Kind.BROADCAST, len(genome) // 8, tick, sender,
                                generation, fitness) + genome


def decode_broadcasts(payloads: list[bytes], genes: int) -> tuple[np.ndarray, np.ndarray]:
    """Many BROADCASTs of `genes` genes at once (the broker takes a tick's together): (records
    of the valid ones, with the fields of `broadcast_layout(genes)`; the index of each in
    `payloads`). A payload of another length, version, kind or count, or with a non-finite
    fitness or gene, is left out."""
    layout = broadcast_layout(genes)
    keep = [i for i, p in enumerate(payloads) if len(p) == layout.size]
    rec = np.frombuffer(b"".join(payloads[i] for i in keep), layout.dtype)
    ok = ((rec["version"] == VERSION) & (rec["kind"] == Kind.BROADCAST) & (rec["count"] == genes)
          & np.isfinite(rec["fitness"]) & np.isfinite(rec["genome"]).all(axis=1))
    index = np.asarray(keep, dtype=np.int64)
    if not ok.all():
        rec, index = rec[ok], index[ok]
    return rec, index


class Broadcast(NamedTuple):
    """robot -> robot/<id>/broadcast: genome and current fitness, sent every evaluation tick."""

    tick: int
    sender: int
    generation: int
    fitness: float
    genome: np.ndarray

    def encode(self) -> bytes:
        return encode_broadcast(self.tick, self.sender, self.generation, self.fitness,
                                self.genome)

    @staticmethod
    def decode(payload: bytes, genes: int | None = None) -> "Broadcast":
        """One BROADCAST, as `decode_broadcasts` decodes it; with `genes`, one of another
        length is malformed too."""
        count, _ = _header(payload, Kind.BROADCAST)
        genes = count if genes is None else genes
        rec, _ = decode_broadcasts([payload], genes)
        if rec.size == 0:
            _header(payload, Kind.BROADCAST, broadcast_layout(genes).size, genes)
            raise MalformedMessage("BROADCAST: the fitness or a gene is not finite")
        r = rec[0]
        return Broadcast(int(r["tick"]), int(r["sender"]), int(r["generation"]),
                         float(r["fitness"]), r["genome"].copy())


# -- INBOX -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Inbox:
    """broker -> robot/<id>/inbox: every genome delivered to one listening robot at one tick.

    Sent to every robot that was listening at that tick, also when nothing reached it, so a
    robot in lockstep knows its deliveries for the tick are complete."""

    tick: int
    receiver: int
    senders: np.ndarray
    generations: np.ndarray
    fitness: np.ndarray
    genomes: np.ndarray  # (count, genes)

    def encode(self) -> bytes:
        to = np.full(self.senders.size, self.receiver, dtype=np.int64)
        return encode_inboxes(self.tick, np.array([self.receiver]), to, self.senders,
                              self.generations, self.fitness, self.genomes)[0]

    @staticmethod
    def _rows(payload: bytes) -> tuple[int, int, np.ndarray]:
        """(tick, receiver, the rows as records), the length checked."""
        count, tick = _header(payload, Kind.INBOX)
        if len(payload) < HEADER.size + INBOX_HEAD.size:
            raise MalformedMessage("INBOX: truncated")
        receiver, g = INBOX_HEAD.struct.unpack_from(payload, HEADER.size)
        if g > MAX_GENES:
            raise MalformedMessage(f"INBOX: {g} genes, at most {MAX_GENES}")
        row, start = inbox_row(g), HEADER.size + INBOX_HEAD.size
        if len(payload) != start + count * row.size:
            raise MalformedMessage(f"INBOX: {len(payload)} bytes for {count} rows of {g} genes")
        return tick, receiver, np.frombuffer(payload, row.dtype, count, start)

    @staticmethod
    def senders_of(payload: bytes) -> tuple[int, int, np.ndarray]:
        """Just (tick, receiver, senders), the length checked (genomes neither copied nor checked)."""
        tick, receiver, rows = Inbox._rows(payload)
        return tick, receiver, rows["sender"].astype(np.int64)

    @staticmethod
    def decode(payload: bytes) -> "Inbox":
        """The INBOX, the length checked. A row's fitness and genes are not: a robot refuses a
        row with a non-finite one, or of another G, on its own (§12.6), and uses the others."""
        tick, receiver, rows = Inbox._rows(payload)
        return Inbox(tick, receiver, rows["sender"].astype(np.int64),
                     rows["generation"].astype(np.int64), rows["fitness"].copy(),
                     rows["genome"].copy())


def encode_inboxes(tick: int, receivers: np.ndarray, to: np.ndarray, senders: np.ndarray,
                   generations: np.ndarray, fitness: np.ndarray, genomes: np.ndarray) -> list[bytes]:
    """One INBOX per robot in `receivers` (ascending), holding the deliveries (`to`, `senders`,
    `generations`, `fitness`, `genomes` rows) addressed to it in their given order; the rows
    are packed once for all of them (the broker sends a tick's inboxes at once)."""
    order = np.argsort(to, kind="stable")
    g = genomes.shape[1]
    rows = np.zeros(order.size, inbox_row(g).dtype)
    rows["sender"] = senders[order]
    rows["generation"] = generations[order]
    rows["fitness"] = fitness[order]
    rows["genome"] = genomes[order]
    raw, size = rows.tobytes(), rows.dtype.itemsize
    by_receiver = to[order]
    first = np.searchsorted(by_receiver, receivers, "left").tolist()
    last = np.searchsorted(by_receiver, receivers, "right").tolist()
    head = INBOX_HEAD.struct.pack
    return [HEADER.pack(VERSION, Kind.INBOX, b - a, tick) + head(r, g) + raw[a * size:b * size]
            for r, a, b in zip(receivers.tolist(), first, last, strict=True)]


# -- TELEMETRY -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Telemetry:
    """robot -> robot/<id>/telemetry: one finished generation (tick = end_tick), with the genomes
    its robot heard, and the incarnation of the process that sent it."""

    record: GenerationRecord
    incarnation: int = 0

    def encode(self) -> bytes:
        r = self.record
        head = TELEMETRY_LAYOUT.struct.pack(VERSION, Kind.TELEMETRY, len(r.pool), r.end_tick,
                                            *(getattr(r, name) for name in generation.COLUMNS),
                                            self.incarnation, 0)
        pack = POOL_ENTRY.struct.pack
        return head + b"".join(pack(*entry) for entry in r.pool)

    @staticmethod
    def decode(payload: bytes) -> "Telemetry":
        n, _ = _header(payload, Kind.TELEMETRY)
        head, entry = TELEMETRY_LAYOUT.size, POOL_ENTRY.size
        if len(payload) != head + n * entry:
            raise MalformedMessage(f"TELEMETRY: {len(payload)} bytes, expected {head + n * entry} "
                                   f"for {n} pool entries")
        values = TELEMETRY_LAYOUT.struct.unpack_from(payload)
        columns, incarnation = values[4:-2], values[-2]
        pool = tuple(PoolEntry(*POOL_ENTRY.struct.unpack_from(payload, head + k * entry))
                     for k in range(n))
        if not all(math.isfinite(v) for v in columns if type(v) is float) or \
                not all(math.isfinite(e.fitness) for e in pool):
            raise MalformedMessage("TELEMETRY: non-finite value")
        record = GenerationRecord(**dict(zip(generation.COLUMNS, columns, strict=True)), pool=pool)
        if record.heard != n + 1 or record.end_tick != values[3]:
            raise MalformedMessage(f"TELEMETRY: heard {record.heard} with {n} pool entries, or "
                                   f"end_tick {record.end_tick} at tick {values[3]}")
        return Telemetry(record, incarnation)


# -- STATE -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class State:
    """world -> world/state: poses at tick `tick`, every robot's flags for tick - 1, food."""

    tick: int
    flags: np.ndarray  # (N,) uint8
    poses: np.ndarray  # (N, 3): x, y, angle
    food: np.ndarray  # (F, 2)

    def encode(self) -> bytes:
        n = self.flags.size
        pad = (-n) % 8
        return b"".join((
            HEADER.pack(VERSION, Kind.STATE, n, self.tick),
            STATE_HEAD.struct.pack(self.food.shape[0], 0),
            np.asarray(self.flags, "u1").tobytes(), bytes(pad),
            np.ascontiguousarray(self.poses, "<f8").tobytes(),
            np.ascontiguousarray(self.food, "<f8").tobytes()))

    @staticmethod
    def _layout(payload: bytes) -> tuple[int, int, int, int]:
        """(tick, robots, food items, offset of the flags), the length checked."""
        n, tick = _header(payload, Kind.STATE)
        if len(payload) < HEADER.size + STATE_HEAD.size:
            raise MalformedMessage("STATE: truncated")
        n_food, _ = STATE_HEAD.struct.unpack_from(payload, HEADER.size)
        off = HEADER.size + STATE_HEAD.size
        size = off + n + (-n) % 8 + 24 * n + 16 * n_food
        if len(payload) != size:
            raise MalformedMessage(f"STATE: {len(payload)} bytes, expected {size}")
        return tick, n, n_food, off

    @staticmethod
    def _positions(payload: bytes, n: int, n_food: int, off: int) -> np.ndarray:
        """The poses, then the food positions, as one flat view; all finite, or malformed."""
        values = np.frombuffer(payload, "<f8", 3 * n + 2 * n_food, off + n + (-n) % 8)
        if not np.isfinite(values).all():
            raise MalformedMessage("STATE: non-finite pose or food position")
        return values

    @staticmethod
    def decode_flags(payload: bytes) -> tuple[int, np.ndarray]:
        """Just (tick, flags), with every check `decode` makes: what a recorder needs on the
        ticks it does not draw."""
        tick, n, n_food, off = State._layout(payload)
        State._positions(payload, n, n_food, off)
        return tick, np.frombuffer(payload, "u1", n, off)

    @staticmethod
    def decode(payload: bytes) -> "State":
        tick, n, n_food, off = State._layout(payload)
        values = State._positions(payload, n, n_food, off)
        flags = np.frombuffer(payload, "u1", n, off).copy()
        return State(tick, flags, values[:3 * n].reshape(n, 3).copy(),
                     values[3 * n:].reshape(n_food, 2).copy())


# -- LOST ------------------------------------------------------------------------------------


LOST_ROW = Layout(("sender", "u4"), ("receiver", "u4"))  # one pair, after the header
MAX_LOST = 65535  # rows of one LOST (its count is a u16)


@dataclass(frozen=True)
class Lost:
    """broker -> broker/lost, only in a run that records: the distinct (sender, receiver) pairs
    whose deliveries were dropped in the ticks routed since the previous LOST, up to `tick`."""

    tick: int
    senders: np.ndarray
    receivers: np.ndarray

    def encode(self) -> bytes:
        if self.senders.size > MAX_LOST or self.senders.size != self.receivers.size:
            raise ValueError(f"LOST: {self.senders.size} senders, {self.receivers.size} receivers"
                             f" (at most {MAX_LOST}, as many of each)")
        rows = np.zeros(self.senders.size, LOST_ROW.dtype)
        rows["sender"] = self.senders
        rows["receiver"] = self.receivers
        return HEADER.pack(VERSION, Kind.LOST, rows.size, self.tick) + rows.tobytes()

    @staticmethod
    def decode(payload: bytes) -> "Lost":
        count, tick = _header(payload, Kind.LOST)
        size = HEADER.size + LOST_ROW.size * count
        if len(payload) != size:
            raise MalformedMessage(f"LOST: {len(payload)} bytes, expected {size}")
        rows = np.frombuffer(payload, LOST_ROW.dtype, count, HEADER.size)
        return Lost(tick, rows["sender"].astype(np.int64), rows["receiver"].astype(np.int64))


def encode_lost(tick: int, senders: np.ndarray, receivers: np.ndarray) -> list[bytes]:
    """The LOST payloads of one window: as many as it takes to hold every pair."""
    return [Lost(tick, senders[a:a + MAX_LOST], receivers[a:a + MAX_LOST]).encode()
            for a in range(0, senders.size, MAX_LOST)]


# -- BUNDLE ----------------------------------------------------------------------------------


BUNDLE_ENTRY = Layout(("size", "u4"), ("pad", "u4"))
"""What precedes each entry of a BUNDLE: the entry's size in bytes, then a zero pad."""
ENTRY_ROBOT = struct.Struct("<I")
"""The robot an entry is of: the u32 at byte 8 of SENSE, ACT and BROADCAST alike (robot,
robot, sender)."""


def encode_bundle(tick: int, entries: list[bytes]) -> bytes:
    """One message holding the per-robot payloads `entries` of one process and one tick, in
    order, each unchanged (docs/protocol.md §5, BUNDLE)."""
    pack = BUNDLE_ENTRY.struct.pack
    return HEADER.pack(VERSION, Kind.BUNDLE, len(entries), tick) + b"".join(
        pack(len(e), 0) + e for e in entries)


def split_bundle(payload: bytes) -> list[bytes]:
    """The entries of a BUNDLE, each a per-robot payload to be checked as if it had come alone:
    MalformedMessage if the header is wrong or the entries' sizes do not add up to exactly the
    payload's length."""
    count, _ = _header(payload, Kind.BUNDLE)
    unpack, head = BUNDLE_ENTRY.struct.unpack_from, BUNDLE_ENTRY.size
    entries, at, end = [], HEADER.size, len(payload)
    for _ in range(count):
        if at + head > end:
            raise MalformedMessage(f"BUNDLE: entry {len(entries)} of {count} is cut off")
        size, _pad = unpack(payload, at)
        at += head
        if at + size > end:
            raise MalformedMessage(f"BUNDLE: entry {len(entries)} of {count} is cut off")
        entries.append(payload[at:at + size])
        at += size
    if at != end:
        raise MalformedMessage(f"BUNDLE: {end - at} bytes after its {count} entries")
    return entries


def entry_robot(entry: bytes) -> int:
    """The robot an entry names (-1 if it is too short to name one)."""
    return ENTRY_ROBOT.unpack_from(entry, HEADER.size)[0] if len(entry) >= 12 else -1


# -- END, STATS, PROGRESS --------------------------------------------------------------------


def encode_json(kind: Kind, tick: int, body: dict[str, Any]) -> bytes:
    """END, STATS and PROGRESS: the header then a UTF-8 JSON object (not on the hot path)."""
    return HEADER.pack(VERSION, kind, 0, tick) + json.dumps(body).encode()


def decode_json(payload: bytes, kind: Kind) -> tuple[int, dict[str, Any]]:
    _, tick = _header(payload, kind)
    try:
        body = json.loads(payload[HEADER.size:].decode())
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise MalformedMessage(f"{kind.name}: bad JSON: {e}") from None
    if not isinstance(body, dict):
        raise MalformedMessage(f"{kind.name}: JSON body is not an object")
    return tick, body


def _count(v: Any) -> bool:
    return type(v) is int and v >= 0


STATS_COUNTS = ("malformed", "foreign", "rejected", "dropped_ticks", "broadcasts", "deliveries",
                "lost", "missing_broadcasts", "intruders")
"""The counters a STATS body may hold, each a non-negative integer; `sent` and `received` are
tables of such counts by key topic."""


def decode_stats(payload: bytes) -> tuple[int, dict[str, Any]]:
    """A STATS message whose counters are counts (MalformedMessage otherwise)."""
    tick, body = decode_json(payload, Kind.STATS)
    if not all(_count(body[k]) for k in STATS_COUNTS if k in body):
        raise MalformedMessage("STATS: a counter is not a non-negative integer")
    for k in ("sent", "received"):
        table = body.get(k, {})
        if not (isinstance(table, dict) and all(_count(v) for v in table.values())):
            raise MalformedMessage(f"STATS: {k} is not a table of counts")
    return tick, body


def decode_progress(payload: bytes) -> tuple[int, dict[str, Any]]:
    """A PROGRESS message whose `tick`, `steps` and `alive` are counts (MalformedMessage
    otherwise)."""
    tick, body = decode_json(payload, Kind.PROGRESS)
    if not all(_count(body.get(k)) for k in ("tick", "steps", "alive")):
        raise MalformedMessage("PROGRESS: tick, steps or alive is not a count")
    return tick, body
