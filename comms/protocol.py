"""The wire protocol: key expressions and the codecs of every message (docs/protocol.md).

Every payload starts with the same 8-byte header, little-endian: version u8, kind u8, count u16,
tick u32. A payload whose version is not VERSION, whose kind is not the expected one, or whose
length does not match its count is rejected with MalformedMessage (receivers count and drop it).
Bulk fields are float64, so readings and commands cross the wire exactly.
"""

import functools
import json
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from comms import tasks

VERSION = 1
HEADER = struct.Struct("<BBHI")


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
    """Sensor readings per robot in SENSE for the task named `task` (comms/tasks.py)."""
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

    def alive(self, role: str, name: str | int = "") -> str:
        return f"{self.root}/alive/{role}" + (f"/{name}" if name != "" else "")

    def robot_id(self, key: str) -> int:
        """The robot id in a robot/<id>/... key (MalformedMessage if not one of ours)."""
        prefix = self.root + "/robot/"
        if not key.startswith(prefix):
            raise MalformedMessage(f"key {key} is not a robot key of this run")
        chunk = key[len(prefix):].split("/", 1)[0]
        if not (chunk.isascii() and chunk.isdigit()):
            raise MalformedMessage(f"key {key} has no robot id")
        return int(chunk)


def _header(payload: bytes, kind: Kind, size: int | None = None,
            count: int | None = None) -> tuple[int, int]:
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


def _dtype(fields: list[tuple]) -> np.dtype:
    return np.dtype([("version", "u1"), ("kind", "u1"), ("count", "<u2"), ("tick", "<u4"),
                     *fields])


@functools.lru_cache(maxsize=16)
def sense_dtype(n: int) -> np.dtype:
    return _dtype([("robot", "<u4"), ("flags", "<u4"), ("collected", "<u4"), ("pad", "<u4"),
                   ("sensors", "<f8", (n,)), ("odometry", "<f8", (2,))])


@dataclass(frozen=True)
class Sense:
    """world -> robot/<id>/sense: the readings of tick `tick` for one robot."""

    tick: int
    robot: int
    flags: int
    collected: int
    sensors: np.ndarray
    odometry: np.ndarray

    def encode(self) -> bytes:
        return encode_senses(self.tick, np.array([self.robot]), np.array([self.flags]),
                             np.array([self.collected]), self.sensors[None, :],
                             self.odometry[None, :])[0]

    @staticmethod
    def decode(payload: bytes) -> "Sense":
        count, _ = _header(payload, Kind.SENSE)
        dt = sense_dtype(count)
        if len(payload) != dt.itemsize:
            raise MalformedMessage(f"SENSE: {len(payload)} bytes, expected {dt.itemsize}")
        r = np.frombuffer(payload, dt)[0]
        return Sense(int(r["tick"]), int(r["robot"]), int(r["flags"]), int(r["collected"]),
                     r["sensors"].copy(), r["odometry"].copy())


def encode_senses(tick: int, robots: np.ndarray, flags: np.ndarray, collected: np.ndarray,
                  sensors: np.ndarray, odometry: np.ndarray) -> list[bytes]:
    """SENSE payloads for many robots at once (one numpy record array, sliced)."""
    n = sensors.shape[1]
    rec = np.zeros(len(robots), sense_dtype(n))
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


ACT = struct.Struct("<BBHIIIdd")


@dataclass(frozen=True)
class Act:
    """robot -> robot/<id>/act: the command (v_t, v_r) for tick `tick`, and the robot's flags."""

    tick: int
    robot: int
    flags: int
    v_t: float
    v_r: float

    def encode(self) -> bytes:
        return ACT.pack(VERSION, Kind.ACT, 0, self.tick, self.robot, self.flags, self.v_t, self.v_r)

    @staticmethod
    def decode(payload: bytes) -> "Act":
        _header(payload, Kind.ACT, ACT.size, count=0)
        _, _, _, tick, robot, flags, vt, vr = ACT.unpack(payload)
        return Act(tick, robot, flags, vt, vr)


GENOME_HEAD = struct.Struct("<IId")  # sender, generation, fitness
BROADCAST_HEAD = struct.Struct("<BBHIIId")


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
    return BROADCAST_HEAD.pack(VERSION, Kind.BROADCAST, len(genome) // 8, tick, sender,
                               generation, fitness) + genome


def encode_act(tick: int, robot: int, flags: int, v_t: float, v_r: float) -> bytes:
    return ACT.pack(VERSION, Kind.ACT, 0, tick, robot, flags, v_t, v_r)


@dataclass(frozen=True)
class Broadcast:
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
    def decode(payload: bytes) -> "Broadcast":
        count, tick = _header(payload, Kind.BROADCAST)
        size = HEADER.size + GENOME_HEAD.size + 8 * count
        if len(payload) != size:
            raise MalformedMessage(f"BROADCAST: {len(payload)} bytes, expected {size}")
        sender, generation, fitness = GENOME_HEAD.unpack_from(payload, HEADER.size)
        genome = np.frombuffer(payload, "<f8", count, HEADER.size + GENOME_HEAD.size).copy()
        return Broadcast(tick, sender, generation, fitness, genome)


INBOX_HEAD = struct.Struct("<II")  # receiver, genes per genome


MAX_GENES = 65535


@functools.lru_cache(maxsize=16)
def inbox_dtype(genes: int) -> np.dtype:
    return np.dtype([("sender", "<u4"), ("generation", "<u4"), ("fitness", "<f8"),
                     ("genome", "<f8", (genes,))])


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
    def senders_of(payload: bytes) -> tuple[int, int, np.ndarray]:
        """Just (tick, receiver, senders), the length checked (genomes neither copied nor checked)."""
        count, tick = _header(payload, Kind.INBOX)
        if len(payload) < HEADER.size + INBOX_HEAD.size:
            raise MalformedMessage("INBOX: truncated")
        receiver, g = INBOX_HEAD.unpack_from(payload, HEADER.size)
        if len(payload) != HEADER.size + INBOX_HEAD.size + count * (16 + 8 * g) or g > MAX_GENES:
            raise MalformedMessage("INBOX: wrong length")
        rows = np.frombuffer(payload, inbox_dtype(g), count, HEADER.size + INBOX_HEAD.size)
        return tick, receiver, rows["sender"].astype(np.int64)

    @staticmethod
    def decode(payload: bytes) -> "Inbox":
        count, tick = _header(payload, Kind.INBOX)
        if len(payload) < HEADER.size + INBOX_HEAD.size:
            raise MalformedMessage("INBOX: truncated")
        receiver, g = INBOX_HEAD.unpack_from(payload, HEADER.size)
        size = HEADER.size + INBOX_HEAD.size + count * (16 + 8 * g)
        if len(payload) != size or g > MAX_GENES:
            raise MalformedMessage(f"INBOX: {len(payload)} bytes, expected {size}")
        dt = inbox_dtype(g)
        rows = np.frombuffer(payload, dt, count, HEADER.size + INBOX_HEAD.size)
        if not (np.isfinite(rows["fitness"]).all() and np.isfinite(rows["genome"]).all()):
            raise MalformedMessage("INBOX: non-finite fitness or genome")
        return Inbox(tick, receiver, rows["sender"].astype(np.int64),
                     rows["generation"].astype(np.int64), rows["fitness"].copy(),
                     rows["genome"].reshape(count, g).copy())


def encode_inboxes(tick: int, receivers: np.ndarray, to: np.ndarray, senders: np.ndarray,
                   generations: np.ndarray, fitness: np.ndarray, genomes: np.ndarray) -> list[bytes]:
    """One INBOX per robot in `receivers` (ascending), holding the deliveries (`to`, `senders`,
    `generations`, `fitness`, `genomes` rows) addressed to it in their given order; the rows
    are packed once for all of them (the broker sends a tick's inboxes at once)."""
    order = np.argsort(to, kind="stable")
    g = genomes.shape[1]
    rows = np.zeros(order.size, inbox_dtype(g))
    rows["sender"] = senders[order]
    rows["generation"] = generations[order]
    rows["fitness"] = fitness[order]
    rows["genome"] = genomes[order]
    raw, size = rows.tobytes(), rows.dtype.itemsize
    by_receiver = to[order]
    first = np.searchsorted(by_receiver, receivers, "left").tolist()
    last = np.searchsorted(by_receiver, receivers, "right").tolist()
    return [HEADER.pack(VERSION, Kind.INBOX, b - a, tick) + INBOX_HEAD.pack(r, g)
            + raw[a * size:b * size]
            for r, a, b in zip(receivers.tolist(), first, last, strict=True)]


TELEMETRY = struct.Struct("<BBHIIIIIdIIII")


@dataclass(frozen=True)
class Telemetry:
    """robot -> robot/<id>/telemetry: one finished generation (tick = end_tick)."""

    robot: int
    generation: int
    start_tick: int
    end_tick: int
    fitness: float
    parent: int
    heard: int
    chosen_rank: int
    incarnation: int = 0

    def encode(self) -> bytes:
        return TELEMETRY.pack(VERSION, Kind.TELEMETRY, 0, self.end_tick, self.robot,
                              self.generation, self.start_tick, self.end_tick, self.fitness,
                              self.parent, self.heard, self.incarnation, self.chosen_rank)

    @staticmethod
    def decode(payload: bytes) -> "Telemetry":
        _header(payload, Kind.TELEMETRY, TELEMETRY.size, count=0)
        f = TELEMETRY.unpack(payload)
        if not np.isfinite(f[8]):
            raise MalformedMessage("TELEMETRY: non-finite fitness")
        return Telemetry(f[4], f[5], f[6], f[7], f[8], f[9], f[10], f[12], f[11])

    def row(self) -> tuple:
        return (self.robot, self.generation, self.start_tick, self.end_tick, self.fitness,
                self.parent, self.heard, self.chosen_rank)


STATE_HEAD = struct.Struct("<II")  # n_food, reserved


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
            STATE_HEAD.pack(self.food.shape[0], 0),
            np.asarray(self.flags, "u1").tobytes(), bytes(pad),
            np.ascontiguousarray(self.poses, "<f8").tobytes(),
            np.ascontiguousarray(self.food, "<f8").tobytes()))

    @staticmethod
    def _layout(payload: bytes) -> tuple[int, int, int, int]:
        """(tick, robots, food items, offset of the flags), the length checked."""
        n, tick = _header(payload, Kind.STATE)
        if len(payload) < HEADER.size + STATE_HEAD.size:
            raise MalformedMessage("STATE: truncated")
        n_food, _ = STATE_HEAD.unpack_from(payload, HEADER.size)
        off = HEADER.size + STATE_HEAD.size
        size = off + n + (-n) % 8 + 24 * n + 16 * n_food
        if len(payload) != size:
            raise MalformedMessage(f"STATE: {len(payload)} bytes, expected {size}")
        return tick, n, n_food, off

    @staticmethod
    def decode_flags(payload: bytes) -> tuple[int, np.ndarray]:
        """Just (tick, flags): what a recorder needs on the ticks it does not draw."""
        tick, n, _, off = State._layout(payload)
        return tick, np.frombuffer(payload, "u1", n, off)

    @staticmethod
    def decode(payload: bytes) -> "State":
        tick, n, n_food, off = State._layout(payload)
        flags_size = n + (-n) % 8
        flags = np.frombuffer(payload, "u1", n, off).copy()
        off += flags_size
        poses = np.frombuffer(payload, "<f8", 3 * n, off).reshape(n, 3).copy()
        food = np.frombuffer(payload, "<f8", 2 * n_food, off + 24 * n).reshape(n_food, 2).copy()
        if not (np.isfinite(poses).all() and np.isfinite(food).all()):
            raise MalformedMessage("STATE: non-finite pose or food position")
        return State(tick, flags, poses, food)


ACT_DTYPE = _dtype([("robot", "<u4"), ("flags", "<u4"), ("v_t", "<f8"), ("v_r", "<f8")])


@functools.lru_cache(maxsize=16)
def broadcast_dtype(genes: int) -> np.dtype:
    return _dtype([("sender", "<u4"), ("generation", "<u4"), ("fitness", "<f8"),
                   ("genome", "<f8", (genes,))])


def decode_many(payloads: list[bytes], dtype: np.dtype, kind: Kind,
                count: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Decode same-layout payloads at once: (records of the valid ones, index of each valid one
    in `payloads`). A payload of the wrong length, version, kind or count is left out."""
    size = dtype.itemsize
    keep = [i for i, p in enumerate(payloads) if len(p) == size]
    rec = np.frombuffer(b"".join(payloads[i] for i in keep), dtype)
    ok = (rec["version"] == VERSION) & (rec["kind"] == kind) & (rec["count"] == count)
    index = np.asarray(keep, dtype=np.int64)
    if not ok.all():
        rec, index = rec[ok], index[ok]
    return rec, index


def peek_tick(payload: bytes) -> int:
    """The tick of any payload (no validation beyond the length; -1 if too short)."""
    return HEADER.unpack_from(payload)[3] if len(payload) >= HEADER.size else -1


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
