"""The wire codecs (shared/protocol.py) against themselves and against docs/protocol.md.

Unit tests only: no zenoh session, no network.
"""

import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from swarmevo.shared import protocol as P
from swarmevo.shared.generation import COLUMNS, GenerationRecord, PoolEntry

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
S_FORAGING, S_NAVIGATION = 16, 8
G_FORAGING, G_NAVIGATION = 38, 22


def ceil8(n: int) -> int:
    return n + (-n) % 8


# -- sample messages -------------------------------------------------------------------------


def readings(sensors: np.ndarray, odometry: np.ndarray) -> tuple[float, ...]:
    return tuple(np.concatenate([sensors, odometry]).tolist())


def sample_sense(rng: np.random.Generator, n_sensors: int = S_FORAGING) -> P.Sense:
    return P.Sense(tick=123456, robot=17, flags=P.ALIVE | P.ACT_RECEIVED | P.LISTENING,
                   collected=3, readings=readings(rng.random(n_sensors), rng.uniform(-1.0, 1.0, 2)))


def sample_act() -> P.Act:
    return P.Act(tick=42, robot=7, flags=P.BROADCAST_SENT | P.GENERATION_DONE, v_t=0.5,
                 v_r=-0.25)


def sample_broadcast(rng: np.random.Generator, genes: int = G_FORAGING) -> P.Broadcast:
    return P.Broadcast(tick=99, sender=4, generation=12, fitness=17.25,
                       genome=rng.normal(0.0, 1.0, genes))


def sample_inbox(rng: np.random.Generator, deliveries: int = 3,
                 genes: int = G_FORAGING) -> P.Inbox:
    return P.Inbox(tick=1000, receiver=9,
                   senders=np.arange(1, deliveries + 1, dtype=np.int64) * 3,
                   generations=np.arange(deliveries, dtype=np.int64) + 5,
                   fitness=rng.normal(0.0, 10.0, deliveries),
                   genomes=rng.normal(0.0, 1.0, (deliveries, genes)))


def sample_record(pool: tuple = ((27, 2, 50.0), (4, 3, -1.5))) -> GenerationRecord:
    return GenerationRecord(robot=11, generation=3, start_tick=4000, end_tick=6123, fitness=42.5,
                            parent=27, heard=len(pool) + 1, chosen_rank=2, parent_generation=2,
                            path=1500.25, displacement=210.5, backward=0.25, mean_vr=-0.125,
                            mean_abs_vr=0.5, flip_rate=0.0625, min_obstacle=0.75,
                            pool=tuple(PoolEntry(*e) for e in pool))


def sample_telemetry() -> P.Telemetry:
    return P.Telemetry(sample_record(), incarnation=2)


def sample_state(rng: np.random.Generator, n: int = 5, food: int = 4) -> P.State:
    return P.State(tick=77, flags=rng.integers(0, 32, n).astype(np.uint8),
                   poses=rng.uniform(0.0, 1000.0, (n, 3)),
                   food=rng.uniform(0.0, 1000.0, (food, 2)))


def sample_lost(pairs: int = 3) -> P.Lost:
    return P.Lost(tick=2024, senders=np.arange(pairs, dtype=np.int64) * 5,
                  receivers=np.arange(pairs, dtype=np.int64) + 40)


def binary_payloads(rng: np.random.Generator) -> list[tuple[str, bytes, object]]:
    """(name, valid payload, decoder) for every binary kind, including the edge shapes."""
    return [
        ("sense-foraging", sample_sense(rng).encode(), P.Sense.decode),
        ("sense-navigation", sample_sense(rng, S_NAVIGATION).encode(), P.Sense.decode),
        ("sense-robot-node", sample_sense(rng).encode(), P.Sense.decoder(S_FORAGING)),
        ("act", sample_act().encode(), P.Act.decode),
        ("broadcast", sample_broadcast(rng).encode(), P.Broadcast.decode),
        ("inbox", sample_inbox(rng).encode(), P.Inbox.decode),
        ("inbox-empty", sample_inbox(rng, 0).encode(), P.Inbox.decode),
        ("telemetry", sample_telemetry().encode(), P.Telemetry.decode),
        ("state", sample_state(rng).encode(), P.State.decode),
        ("state-no-food", sample_state(rng, 8, 0).encode(), P.State.decode),
        ("lost", sample_lost().encode(), P.Lost.decode),
        ("lost-empty", sample_lost(0).encode(), P.Lost.decode),
        ("bundle", P.encode_bundle(9, [sample_sense(rng).encode(), sample_act().encode(),
                                       sample_broadcast(rng).encode()]), P.split_bundle),
        ("bundle-empty", P.encode_bundle(9, []), P.split_bundle),
    ]


JSON_BODIES = {
    P.Kind.END: (6000, {"ticks": 6000, "wall_s": 31.5, "ticks_per_s": 190.47, "clock": "lockstep",
                        "late": 0, "stale": 0, "robots_lost": {"3": 1200},
                        "robots_alive_at_end": 49, "food_collected": 812}),
    P.Kind.STATS: (6000, {"role": "robots", "ids": [0, 9], "robots": 10, "last_tick": 5999,
                          "rejected": 0, "malformed": 1, "foreign": 0,
                          "sent": {"act": 60000, "broadcast": 51000, "telemetry": 30},
                          "received": {"sense": 60000, "inbox": 9000}}),
    P.Kind.PROGRESS: (314, {"tick": 315, "steps": 6000, "elapsed_s": 1.75, "alive": 50}),
}


def json_payloads() -> list[tuple[str, bytes, object]]:
    out = []
    for kind, (tick, body) in JSON_BODIES.items():
        out.append((kind.name.lower(), P.encode_json(kind, tick, body),
                    lambda p, k=kind: P.decode_json(p, k)))
    return out


def all_payloads() -> list[tuple[str, bytes, object]]:
    return binary_payloads(np.random.default_rng(7)) + json_payloads()


ALL = all_payloads()
IDS = [name for name, _, _ in ALL]


# -- round trips -----------------------------------------------------------------------------


def assert_array_exact(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape
    assert np.array_equal(a, b)


def test_sense_round_trip(rng):
    for n in (S_FORAGING, S_NAVIGATION):
        s = sample_sense(rng, n)
        for decode in (P.Sense.decode, P.Sense.decoder(n)):
            d = decode(s.encode())
            assert d == s and len(d.sensors) == n and len(d.odometry) == 2
            assert d.readings == d.sensors + d.odometry


def test_the_robot_nodes_sense_decoder_refuses_another_sensor_count(rng):
    with pytest.raises(P.MalformedMessage, match="104 bytes, expected 168"):
        P.Sense.decoder(S_FORAGING)(sample_sense(rng, S_NAVIGATION).encode())


def test_act_round_trip():
    a = sample_act()
    assert P.Act.decode(a.encode()) == a
    extreme = P.Act(tick=2**32 - 1, robot=2**32 - 1, flags=31, v_t=-1.0, v_r=5e-324)
    assert P.Act.decode(extreme.encode()) == extreme


def test_broadcast_round_trip(rng):
    for genes in (G_FORAGING, G_NAVIGATION):
        b = sample_broadcast(rng, genes)
        d = P.Broadcast.decode(b.encode())
        assert (d.tick, d.sender, d.generation, d.fitness) == \
            (b.tick, b.sender, b.generation, b.fitness)
        assert_array_exact(d.genome, b.genome)


@pytest.mark.parametrize("deliveries", [0, 1, 3, 49])
def test_inbox_round_trip(rng, deliveries):
    m = sample_inbox(rng, deliveries)
    d = P.Inbox.decode(m.encode())
    assert (d.tick, d.receiver) == (m.tick, m.receiver)
    assert_array_exact(d.senders, m.senders)
    assert_array_exact(d.generations, m.generations)
    assert_array_exact(d.fitness, m.fitness)
    assert_array_exact(d.genomes, m.genomes)


@pytest.mark.parametrize("deliveries", [0, 1, 7, 60])
def test_inboxes_encoded_at_once_are_the_inboxes_encoded_one_by_one(rng, deliveries):
    receivers = np.array([0, 2, 3, 5, 8])
    to = rng.choice(receivers[:-1], deliveries)  # robot 8 listens and gets nothing
    senders = rng.integers(0, 50, deliveries)
    generations = rng.integers(0, 9, deliveries)
    fitness = rng.normal(0, 5, deliveries)
    genomes = rng.normal(0, 1, (deliveries, G_FORAGING))
    got = P.encode_inboxes(77, receivers, to, senders, generations, fitness, genomes)
    want = [P.Inbox(77, int(r), senders[to == r], generations[to == r], fitness[to == r],
                    genomes[to == r]).encode() for r in receivers]
    assert got == want


def test_empty_inbox_keeps_its_genome_width(rng):
    d = P.Inbox.decode(sample_inbox(rng, 0, G_NAVIGATION).encode())
    assert d.senders.size == d.generations.size == d.fitness.size == 0
    assert d.genomes.shape == (0, G_NAVIGATION)


def test_lost_round_trip():
    for pairs in (0, 1, 5):
        d = P.Lost.decode(sample_lost(pairs).encode())
        assert d.tick == 2024
        assert_array_exact(d.senders, sample_lost(pairs).senders)
        assert_array_exact(d.receivers, sample_lost(pairs).receivers)


def test_lost_of_a_large_window_is_split_and_a_single_one_is_bounded():
    n = P.MAX_LOST + 10
    senders, receivers = np.arange(n, dtype=np.int64), np.arange(n, dtype=np.int64)[::-1]
    parts = [P.Lost.decode(p) for p in P.encode_lost(9, senders, receivers)]
    assert [p.senders.size for p in parts] == [P.MAX_LOST, 10] and {p.tick for p in parts} == {9}
    assert_array_exact(np.concatenate([p.senders for p in parts]), senders)
    assert_array_exact(np.concatenate([p.receivers for p in parts]), receivers)
    assert P.encode_lost(9, senders[:0], receivers[:0]) == []
    with pytest.raises(ValueError):
        P.Lost(9, senders, receivers).encode()
    with pytest.raises(ValueError):
        P.Lost(9, senders[:2], receivers[:3]).encode()


@pytest.mark.parametrize("pool", [(), ((27, 2, 50.0),), ((27, 2, 50.0), (4, 3, -1.5), (9, 0, 0.0))])
def test_telemetry_round_trip(pool):
    t = P.Telemetry(sample_record(pool), incarnation=2)
    assert P.Telemetry.decode(t.encode()) == t
    assert P.Telemetry.decode(t.encode()).record.row() == t.record.row()


def test_telemetry_layout_follows_the_record_by_name():
    """TELEMETRY's fields are the generation record's columns, by name and in order."""
    names = P.TELEMETRY_LAYOUT.names
    assert names[4:-2] == COLUMNS and names[-2:] == ("incarnation", "pad")


@pytest.mark.parametrize("n,food", [(5, 4), (8, 0), (1, 150), (50, 150), (0, 0)])
def test_state_round_trip(rng, n, food):
    s = sample_state(rng, n, food)
    d = P.State.decode(s.encode())
    assert d.tick == s.tick
    assert d.flags.dtype == np.uint8
    assert_array_exact(d.flags, s.flags)
    assert_array_exact(d.poses, s.poses.reshape(n, 3))
    assert_array_exact(d.food, s.food.reshape(food, 2))


@pytest.mark.parametrize("kind", list(JSON_BODIES))
def test_json_round_trip(kind):
    tick, body = JSON_BODIES[kind]
    assert P.decode_json(P.encode_json(kind, tick, body), kind) == (tick, body)


def test_floats_cross_the_wire_exactly():
    special = np.array([0.1, -0.0, 1e-308, 5e-324, np.nextafter(1.0, 2.0), -1.0, 1.0, math.pi])
    s = P.Sense(1, 0, 0, 0, readings(np.resize(special, S_FORAGING), special[:2]))
    d = P.Sense.decode(s.encode())
    assert np.array(d.readings).tobytes() == np.array(s.readings).tobytes()


def test_encode_senses_matches_sense_encode(rng):
    n = 6
    robots = np.array([0, 3, 4, 9, 10, 49])
    flags = rng.integers(0, 32, n)
    collected = rng.integers(0, 4, n)
    sensors = rng.random((n, S_FORAGING))
    odometry = rng.uniform(-1.0, 1.0, (n, 2))
    batch = P.encode_senses(77, robots, flags, collected, sensors, odometry)
    assert len(batch) == n
    for i in range(n):
        single = P.Sense(77, int(robots[i]), int(flags[i]), int(collected[i]),
                         readings(sensors[i], odometry[i])).encode()
        assert batch[i] == single


def test_encode_senses_with_no_robots():
    assert P.encode_senses(0, np.zeros(0, np.int64), np.zeros(0), np.zeros(0),
                           np.zeros((0, S_FORAGING)), np.zeros((0, 2))) == []


# -- rejection -------------------------------------------------------------------------------


@pytest.mark.parametrize("name,payload,decode", ALL, ids=IDS)
def test_every_truncation_is_malformed(name, payload, decode):
    for size in range(len(payload)):
        with pytest.raises(P.MalformedMessage):
            decode(payload[:size])


@pytest.mark.parametrize("name,payload,decode", ALL, ids=IDS)
def test_one_extra_byte_is_malformed(name, payload, decode):
    # JSON accepts trailing whitespace, so the extra byte is not whitespace.
    for extra in (b"\x00", b"x", b"\xff"):
        with pytest.raises(P.MalformedMessage):
            decode(payload + extra)


@pytest.mark.parametrize("name,payload,decode", ALL, ids=IDS)
def test_wrong_version_is_malformed(name, payload, decode):
    decode(payload)  # the unchanged payload decodes
    for version in sorted({0, 1, P.VERSION - 1, P.VERSION + 1, 255} - {P.VERSION}):
        with pytest.raises(P.MalformedMessage, match="version"):
            decode(bytes([version]) + payload[1:])


@pytest.mark.parametrize("name,payload,decode", ALL, ids=IDS)
def test_wrong_kind_is_malformed(name, payload, decode):
    own = payload[1]
    for kind in [*(int(k) for k in P.Kind), 0, 10, 255]:
        if kind == own:
            continue
        with pytest.raises(P.MalformedMessage, match="kind"):
            decode(payload[:1] + bytes([kind]) + payload[2:])


def test_each_decoder_rejects_every_other_kind():
    for _, own, decode in ALL:
        for _, payload, _ in ALL:
            if payload[1] == own[1]:
                continue
            with pytest.raises(P.MalformedMessage):
                decode(payload)


def test_count_disagreeing_with_length_is_malformed(rng):
    cases = [(sample_sense(rng).encode(), P.Sense.decode),
             (sample_broadcast(rng).encode(), P.Broadcast.decode),
             (sample_inbox(rng).encode(), P.Inbox.decode),
             (sample_telemetry().encode(), P.Telemetry.decode),
             (sample_state(rng).encode(), P.State.decode)]
    for payload, decode in cases:
        count = struct.unpack_from("<H", payload, 2)[0]
        for wrong in (count - 1, count + 1, 0, 65535):
            with pytest.raises(P.MalformedMessage):
                decode(payload[:2] + struct.pack("<H", wrong) + payload[4:])


def test_inbox_and_state_inner_sizes_are_checked(rng):
    inbox = sample_inbox(rng, 2).encode()
    with pytest.raises(P.MalformedMessage):
        P.Inbox.decode(inbox[:12] + struct.pack("<I", G_FORAGING + 1) + inbox[16:])
    state = sample_state(rng, 5, 4).encode()
    with pytest.raises(P.MalformedMessage):
        P.State.decode(state[:8] + struct.pack("<I", 5) + state[12:])


def float_fields(rng: np.random.Generator) -> list[tuple[str, bytes, int, int, object]]:
    """(name, valid payload, offset and number of its float64s that must be finite, decoder)."""
    g = G_FORAGING
    return [
        ("sense", sample_sense(rng).encode(), 24, S_FORAGING + 2, P.Sense.decoder(S_FORAGING)),
        ("act", sample_act().encode(), 16, 2, P.Act.decode),
        ("broadcast", sample_broadcast(rng).encode(), 16, 1 + g, P.Broadcast.decode),
        ("telemetry-fitness", sample_telemetry().encode(), 24, 1, P.Telemetry.decode),
        ("telemetry-descriptors", sample_telemetry().encode(), 48, 7, P.Telemetry.decode),
        ("telemetry-pool-first", sample_telemetry().encode(), 112 + 8, 1, P.Telemetry.decode),
        ("telemetry-pool-second", sample_telemetry().encode(), 112 + 16 + 8, 1,
         P.Telemetry.decode),
        ("state", sample_state(rng, 5, 4).encode(), 16 + 8, 5 * 3 + 4 * 2, P.State.decode),
    ]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_float_is_malformed(rng, bad):
    for name, payload, offset, count, decode in float_fields(rng):
        decode(payload)
        for k in range(count):
            b = bytearray(payload)
            struct.pack_into("<d", b, offset + 8 * k, bad)
            with pytest.raises(P.MalformedMessage):
                decode(bytes(b))
                pytest.fail(f"{name}: float {k} = {bad} decoded")


def test_an_inbox_row_with_a_non_finite_float_decodes_for_the_robot_to_refuse(rng):
    """INBOX rows are the robot's to refuse, one by one (§12.6: counted in `rejected`), so the
    decoder passes them on; only the length and header are its to check."""
    g = G_FORAGING
    payload = bytearray(sample_inbox(rng, 2).encode())
    struct.pack_into("<d", payload, 24 + 16 + 8 * g + 8, math.nan)  # the second row's gene 0
    m = P.Inbox.decode(bytes(payload))
    assert np.isfinite(m.genomes[0]).all() and math.isnan(m.genomes[1][0])


def reference_broadcast_ok(payload: bytes, genes: int) -> bool:
    """docs/protocol.md's BROADCAST rules, written out by hand."""
    if len(payload) != 24 + 8 * genes:
        return False
    version, kind, count = struct.unpack_from("<BBH", payload)
    floats = struct.unpack_from(f"<{1 + genes}d", payload, 16)
    return (version, kind, count) == (2, 3, genes) and all(map(math.isfinite, floats))


def test_broadcasts_decoded_at_once_keep_exactly_the_valid_ones(rng):
    g = G_FORAGING
    payloads = []
    for i in range(300):
        p = bytearray(P.Broadcast(i, i % 50, i // 50, float(i), rng.normal(0, 1, g)).encode())
        flaw = i % 6
        if flaw == 1:
            p[0] = 1  # the previous version
        elif flaw == 2:
            p[1] = P.Kind.ACT
        elif flaw == 3:
            struct.pack_into("<H", p, 2, g + 1)
        elif flaw == 4:
            struct.pack_into("<d", p, 24 + 8 * int(rng.integers(g)), math.nan)
        elif flaw == 5:
            p = p[:-8]
        payloads.append(bytes(p))
    payloads += garbage(np.random.default_rng(5), P.Kind.BROADCAST, 100)
    rec, index = P.decode_broadcasts(payloads, g)
    want = [i for i, p in enumerate(payloads) if reference_broadcast_ok(p, g)]
    assert index.tolist() == want and len(want) == 50  # the flawless sixth (garbage is never valid)
    for r, i in zip(rec, index.tolist(), strict=True):
        one = P.Broadcast.decode(payloads[i], g)
        assert (int(r["sender"]), int(r["generation"]), float(r["fitness"])) == \
            (one.sender, one.generation, one.fitness) == (i % 50, i // 50, float(i))
        assert r["genome"].tobytes() == one.genome.tobytes()
    with pytest.raises(P.MalformedMessage, match="count 22, expected 38|bytes"):
        P.Broadcast.decode(sample_broadcast(rng, G_NAVIGATION).encode(), g)


def test_stats_counters_must_be_counts():
    tick, body = JSON_BODIES[P.Kind.STATS]
    assert P.decode_stats(P.encode_json(P.Kind.STATS, tick, body)) == (tick, body)
    for bad in ({"malformed": -1}, {"foreign": 1.5}, {"lost": "3"}, {"rejected": True},
                {"dropped_ticks": None}, {"sent": [1]}, {"received": {"sense": -2}},
                {"sent": {"act": 0.5}}):
        with pytest.raises(P.MalformedMessage):
            P.decode_stats(P.encode_json(P.Kind.STATS, tick, {**body, **bad}))


def test_progress_tick_steps_and_alive_must_be_counts():
    tick, body = JSON_BODIES[P.Kind.PROGRESS]
    assert P.decode_progress(P.encode_json(P.Kind.PROGRESS, tick, body)) == (tick, body)
    for key in ("tick", "steps", "alive"):
        for bad in (None, "x", -1, 2.5, True, [1]):
            with pytest.raises(P.MalformedMessage):
                P.decode_progress(P.encode_json(P.Kind.PROGRESS, tick, {**body, key: bad}))


def test_layouts_make_the_same_bytes_as_struct_and_as_dtype():
    for layout in (P.sense_layout(S_FORAGING), P.ACT_LAYOUT, P.broadcast_layout(G_FORAGING),
                   P.inbox_row(G_NAVIGATION), P.TELEMETRY_LAYOUT, P.INBOX_HEAD, P.STATE_HEAD):
        assert layout.struct.size == layout.dtype.itemsize == layout.size
        assert layout.dtype.names == layout.names
        values = tuple(range(1, len(layout.struct.unpack(bytes(layout.size))) + 1))
        rec = np.frombuffer(layout.struct.pack(*values), layout.dtype)[0]
        flat = [v for name in layout.names for v in np.atleast_1d(rec[name]).tolist()]
        assert flat == list(values)
        assert [layout.index(n) for n in layout.names] == \
            [flat.index(np.atleast_1d(rec[n]).tolist()[0]) for n in layout.names]


@pytest.mark.parametrize("body", [b"", b"[1, 2]", b"\"text\"", b"42", b"null", b"{",
                                  b"\xff\xfe", b"{\"a\": 1} trailing"])
@pytest.mark.parametrize("kind", list(JSON_BODIES))
def test_json_bad_bodies_are_malformed(kind, body):
    with pytest.raises(P.MalformedMessage):
        P.decode_json(P.HEADER.pack(P.VERSION, kind, 0, 0) + body, kind)


# -- random garbage --------------------------------------------------------------------------

DECODERS = {
    "sense": (P.Kind.SENSE, P.Sense.decode),
    "sense-robot-node": (P.Kind.SENSE, P.Sense.decoder(S_FORAGING)),
    "act": (P.Kind.ACT, P.Act.decode),
    "broadcast": (P.Kind.BROADCAST, P.Broadcast.decode),
    "inbox": (P.Kind.INBOX, P.Inbox.decode),
    "telemetry": (P.Kind.TELEMETRY, P.Telemetry.decode),
    "state": (P.Kind.STATE, P.State.decode),
    "end": (P.Kind.END, lambda p: P.decode_json(p, P.Kind.END)),
    "stats": (P.Kind.STATS, lambda p: P.decode_json(p, P.Kind.STATS)),
    "progress": (P.Kind.PROGRESS, lambda p: P.decode_json(p, P.Kind.PROGRESS)),
    "lost": (P.Kind.LOST, P.Lost.decode),
    "bundle": (P.Kind.BUNDLE, P.split_bundle),
}


def garbage(rng: np.random.Generator, kind: int, n: int = 300) -> list[bytes]:
    """Seeded garbage: half pure random bytes, half a valid header of `kind` + random bytes."""
    out = []
    for i in range(n):
        length = int(rng.integers(0, 600))
        body = rng.integers(0, 256, length, dtype=np.uint8).tobytes()
        if i % 2:
            header = P.HEADER.pack(P.VERSION, kind, int(rng.integers(0, 65536)),
                                   int(rng.integers(0, 2**32)))
            body = header + body
        out.append(body)
    return out


def decode_or_malformed(decode, payloads: list[bytes]) -> int:
    decoded = 0
    for payload in payloads:
        try:
            decode(payload)
            decoded += 1
        except P.MalformedMessage:
            pass
    return decoded


@pytest.mark.parametrize("name", list(DECODERS))
def test_random_garbage_decodes_or_is_malformed(name):
    kind, decode = DECODERS[name]
    decode_or_malformed(decode, garbage(np.random.default_rng(2024), kind))


@pytest.mark.parametrize("name,payload,decode", ALL, ids=IDS)
def test_random_body_of_the_right_length_decodes_or_is_malformed(name, payload, decode):
    """Keep a valid header, randomise everything after it (same length)."""
    rng = np.random.default_rng(99)
    tries = [payload[:8] + rng.integers(0, 256, len(payload) - 8, dtype=np.uint8).tobytes()
             for _ in range(50)]
    decode_or_malformed(decode, tries)


def test_inbox_with_huge_gene_count_is_malformed():
    payload = P.HEADER.pack(P.VERSION, P.Kind.INBOX, 1, 0) + struct.pack("<II", 0, 2**30)
    with pytest.raises(P.MalformedMessage):
        P.Inbox.decode(payload + bytes(48))


def test_json_deeply_nested_is_malformed():
    with pytest.raises(P.MalformedMessage):
        P.decode_json(P.encode_json(P.Kind.END, 0, {})[:8] + b"[" * 100_000, P.Kind.END)


def test_json_huge_integer_is_malformed():
    with pytest.raises(P.MalformedMessage):
        P.decode_json(P.encode_json(P.Kind.END, 0, {})[:8] + b"1" * 5000, P.Kind.END)


# -- documented sizes and layouts (docs/protocol.md) -----------------------------------------


def test_header_is_8_bytes():
    assert P.HEADER.size == 8
    assert P.HEADER.pack(1, 2, 3, 4) == bytes([1, 2, 3, 0, 4, 0, 0, 0])


def test_documented_sizes(rng):
    assert len(sample_act().encode()) == 32
    for h in (0, 1, 2, 7):
        pool = tuple((h + k, k, float(k)) for k in range(h))
        assert len(P.Telemetry(sample_record(pool)).encode()) == 112 + 16 * h
    assert len(sample_sense(rng, S_FORAGING).encode()) == 24 + 8 * 18 == 40 + 8 * S_FORAGING
    assert len(sample_sense(rng, S_NAVIGATION).encode()) == 104
    assert len(sample_broadcast(rng, G_FORAGING).encode()) == 328 == 24 + 8 * G_FORAGING
    assert len(sample_broadcast(rng, G_NAVIGATION).encode()) == 200
    for d in (0, 1, 7):
        for g in (G_FORAGING, G_NAVIGATION):
            assert len(sample_inbox(rng, d, g).encode()) == 16 + d * (16 + 8 * g)
    for n in (0, 1, 7, 8, 9, 50):
        for f in (0, 3, 150):
            size = 16 + ceil8(n) + 24 * n + 16 * f
            assert len(sample_state(rng, n, f).encode()) == size
    assert len(sample_state(rng, 50, 150).encode()) == 3672
    assert len(P.encode_json(P.Kind.END, 0, {})) == 8 + 2
    for pairs in (0, 1, 7):
        assert len(sample_lost(pairs).encode()) == 8 + 8 * pairs


def test_flag_values_and_kinds_as_documented():
    assert (P.ACT_RECEIVED, P.LISTENING, P.BROADCAST_SENT, P.GENERATION_DONE, P.ALIVE) == \
        (1, 2, 4, 8, 16)
    assert {k.name: int(k) for k in P.Kind} == {
        "SENSE": 1, "ACT": 2, "BROADCAST": 3, "INBOX": 4, "TELEMETRY": 5, "STATE": 6,
        "END": 7, "STATS": 8, "PROGRESS": 9, "LOST": 10, "BUNDLE": 11}
    assert P.VERSION == 2
    assert P.n_sensors("foraging") == S_FORAGING and P.n_sensors("navigation") == S_NAVIGATION


def test_sense_layout_as_documented():
    sensors = np.arange(S_FORAGING) / 16.0
    hand = (struct.pack("<BBHIIIII", P.VERSION, 1, S_FORAGING, 500, 12, 19, 2, 0)
            + struct.pack(f"<{S_FORAGING}d", *sensors) + struct.pack("<dd", 0.25, -0.5))
    d = P.Sense.decoder(S_FORAGING)(hand)
    assert (d.tick, d.robot, d.flags, d.collected) == (500, 12, 19, 2)
    assert d.sensors == tuple(sensors) and d.odometry == (0.25, -0.5)
    assert P.Sense(500, 12, 19, 2, readings(sensors, np.array([0.25, -0.5]))).encode() == hand


def test_act_layout_as_documented():
    hand = struct.pack("<BBHI", P.VERSION, 2, 0, 42) + struct.pack("<II", 7, 12) \
        + struct.pack("<dd", 0.5, -0.25)
    assert P.Act.decode(hand) == P.Act(42, 7, 12, 0.5, -0.25)
    assert P.Act(42, 7, 12, 0.5, -0.25).encode() == hand


def test_broadcast_layout_as_documented():
    genome = np.linspace(-1.0, 1.0, G_NAVIGATION)
    hand = (struct.pack("<BBHI", P.VERSION, 3, G_NAVIGATION, 8) + struct.pack("<IId", 5, 2, 3.5)
            + struct.pack(f"<{G_NAVIGATION}d", *genome))
    d = P.Broadcast.decode(hand)
    assert (d.tick, d.sender, d.generation, d.fitness) == (8, 5, 2, 3.5)
    assert_array_exact(d.genome, genome)
    assert P.Broadcast(8, 5, 2, 3.5, genome).encode() == hand


def test_inbox_layout_as_documented():
    g = 3
    rows = [(4, 1, 2.5, (0.1, 0.2, 0.3)), (8, 0, -1.0, (1.0, 2.0, 3.0))]
    hand = struct.pack("<BBHI", P.VERSION, 4, len(rows), 31) + struct.pack("<II", 6, g)
    for sender, generation, fitness, genome in rows:
        hand += struct.pack("<IId", sender, generation, fitness) + struct.pack("<3d", *genome)
    d = P.Inbox.decode(hand)
    assert (d.tick, d.receiver) == (31, 6)
    assert d.senders.tolist() == [4, 8] and d.generations.tolist() == [1, 0]
    assert d.fitness.tolist() == [2.5, -1.0]
    assert d.genomes.tolist() == [[0.1, 0.2, 0.3], [1.0, 2.0, 3.0]]
    assert P.Inbox(31, 6, np.array([4, 8]), np.array([1, 0]), np.array([2.5, -1.0]),
                   np.array([r[3] for r in rows])).encode() == hand


def test_lost_layout_as_documented():
    hand = struct.pack("<BBHI", P.VERSION, 10, 2, 74) + struct.pack("<II", 3, 9) \
        + struct.pack("<II", 12, 0)
    d = P.Lost.decode(hand)
    assert d.tick == 74 and d.senders.tolist() == [3, 12] and d.receivers.tolist() == [9, 0]
    assert P.Lost(74, np.array([3, 12]), np.array([9, 0])).encode() == hand


DOCUMENTED_TELEMETRY = P.Telemetry(GenerationRecord(
    robot=3, generation=1, start_tick=700, end_tick=900, fitness=12.0, parent=8, heard=2,
    chosen_rank=1, parent_generation=0, path=310.0, displacement=20.5, backward=0.5, mean_vr=0.25,
    mean_abs_vr=0.75, flip_rate=0.125, min_obstacle=0.875, pool=(PoolEntry(8, 0, 14.0),)))
"""The TELEMETRY of the doc's §5 table and §14 example: one pool entry, incarnation 0."""


def test_telemetry_layout_as_documented():
    hand = struct.pack("<BBHI", P.VERSION, 5, 1, 900) + struct.pack("<IIII", 3, 1, 700, 900) \
        + struct.pack("<d", 12.0) + struct.pack("<IIII", 8, 2, 1, 0) \
        + struct.pack("<7d", 310.0, 20.5, 0.5, 0.25, 0.75, 0.125, 0.875) + struct.pack("<II", 0, 0) \
        + struct.pack("<IId", 8, 0, 14.0)
    assert len(hand) == 112 + 16
    assert P.TELEMETRY_LAYOUT.struct.format == "<BBHIIIIIdIIIIdddddddII"  # as §5 gives it
    assert P.POOL_ENTRY.struct.format == "<IId"
    assert P.Telemetry.decode(hand) == DOCUMENTED_TELEMETRY
    assert DOCUMENTED_TELEMETRY.encode() == hand


def test_telemetry_offsets_as_documented():
    """The offsets of the doc's TELEMETRY table (§5), field by field."""
    offsets = {"robot": 8, "generation": 12, "start_tick": 16, "end_tick": 20, "fitness": 24,
               "parent": 32, "heard": 36, "chosen_rank": 40, "parent_generation": 44,
               "path": 48, "displacement": 56, "backward": 64, "mean_vr": 72, "mean_abs_vr": 80,
               "flip_rate": 88, "min_obstacle": 96, "incarnation": 104, "pad": 108}
    fields = P.TELEMETRY_LAYOUT.dtype.fields
    assert {name: fields[name][1] for name in offsets} == offsets
    assert P.TELEMETRY_LAYOUT.size == 112 and P.POOL_ENTRY.size == 16
    assert {n: f[1] for n, f in P.POOL_ENTRY.dtype.fields.items()} == \
        {"sender": 0, "generation": 4, "fitness": 8}


def test_state_layout_as_documented():
    n, f = 3, 2
    flags = [17, 16, 0]
    poses = [(1.0, 2.0, 0.5), (3.0, 4.0, -0.5), (5.0, 6.0, 3.0)]
    food = [(10.0, 20.0), (30.0, 40.0)]
    hand = (struct.pack("<BBHI", P.VERSION, 6, n, 5) + struct.pack("<II", f, 0) + bytes(flags)
            + bytes(ceil8(n) - n) + struct.pack("<9d", *[v for p in poses for v in p])
            + struct.pack("<4d", *[v for p in food for v in p]))
    d = P.State.decode(hand)
    assert d.tick == 5 and d.flags.tolist() == flags
    assert d.poses.tolist() == [list(p) for p in poses]
    assert d.food.tolist() == [list(p) for p in food]
    assert P.State(5, np.array(flags, np.uint8), np.array(poses), np.array(food)).encode() == hand


def test_json_layout_as_documented():
    payload = P.encode_json(P.Kind.PROGRESS, 9, {"tick": 10})
    assert payload[:8] == struct.pack("<BBHI", P.VERSION, 9, 0, 9)
    assert payload[8:] == b'{"tick": 10}'


def worked_examples() -> list[tuple[str, str]]:
    """§14's examples: each code block's bytes, and the bytes column of the table that follows
    it joined ("" without a table), both as space-separated hex."""
    section = DOC.read_text().split("\n## 14. Worked examples\n", 1)[1]
    parts = section.split("\n```\n")
    return [(" ".join(block.split()),
             " ".join(re.findall(r"^\| `([0-9a-f ]+)` \|", after, re.MULTILINE)))
            for block, after in zip(parts[1::2], parts[2::2], strict=True)]


def test_worked_example_in_the_doc_is_the_real_codec():
    act = P.Act(tick=42, robot=7, flags=P.BROADCAST_SENT, v_t=0.5, v_r=-0.25).encode()
    empty = P.Inbox(42, 3, np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0),
                    np.zeros((0, G_FORAGING))).encode()
    telemetry = DOCUMENTED_TELEMETRY.encode()
    examples = worked_examples()
    assert [block for block, _ in examples] == [m.hex(" ") for m in (act, empty, telemetry)]
    for block, table in examples:
        assert table in ("", block)  # a table's bytes column spells its block out, in order
    assert [bool(table) for _, table in examples] == [True, False, True]


# -- keys ------------------------------------------------------------------------------------


def test_keys_layout():
    k = P.KeyExprs("r1")
    assert k.sense(3) == "swarmevo/r1/robot/3/sense"
    assert k.act(3) == "swarmevo/r1/robot/3/act"
    assert k.broadcast("*") == "swarmevo/r1/robot/*/broadcast"
    assert k.inbox(49) == "swarmevo/r1/robot/49/inbox"
    assert k.telemetry(0) == "swarmevo/r1/robot/0/telemetry"
    assert k.state == "swarmevo/r1/world/state"
    assert k.end == "swarmevo/r1/world/end"
    assert k.progress == "swarmevo/r1/world/progress"
    assert k.lost == "swarmevo/r1/broker/lost"
    assert k.stats("robots", "0-9") == "swarmevo/r1/stats/robots/0-9"
    assert k.stats_all == "swarmevo/r1/stats/**"
    assert k.alive("world") == "swarmevo/r1/alive/world"
    assert k.alive("robot", 7) == "swarmevo/r1/alive/robot/7"
    assert k.alive("robot", 0) == "swarmevo/r1/alive/robot/0"
    assert k.alive("robots", "0-9") == "swarmevo/r1/alive/robots/0-9"
    assert k.alive("bundle", "0-9") == "swarmevo/r1/alive/bundle/0-9"
    assert k.bundle(0, 24, "sense") == "swarmevo/r1/robots/0-24/sense"
    assert k.bundle("*", topic="act") == "swarmevo/r1/robots/*/act"


def test_bundle_robots_parses_bundle_keys_and_tokens():
    k = P.KeyExprs("r1")
    assert k.bundle_robots(k.bundle(3, 7, "act")) == range(3, 8)
    assert k.bundle_robots(k.alive("bundle", "25-49")) == range(25, 50)
    for bad in ("swarmevo/r1/robots/7-3/act", "swarmevo/r1/robots/3/act",
                "swarmevo/r1/robots/*/act", "swarmevo/r1/robots/3-x/act",
                "swarmevo/r2/robots/0-3/act", "swarmevo/r1/robot/3/act",
                "swarmevo/r1/robots/\u00b2-3/act", "swarmevo/r1/alive/robots/0-3", ""):
        with pytest.raises(P.MalformedMessage):
            k.bundle_robots(bad)


def test_robot_id_parses_robot_keys():
    k = P.KeyExprs("abc123")
    assert k.robot_id("swarmevo/abc123/robot/0/act") == 0
    assert k.robot_id("swarmevo/abc123/robot/49/sense") == 49
    assert k.robot_id("swarmevo/abc123/robot/4294967295/telemetry") == 2**32 - 1
    for topic in ("sense", "act", "broadcast", "inbox", "telemetry"):
        assert k.robot_id(k.robot(12, topic)) == 12


@pytest.mark.parametrize("key", [
    "swarmevo/other/robot/3/act",         # another run
    "swarmevo/abc1234/robot/3/act",       # a run whose id extends ours
    "swarmevo/abc12/robot/3/act",         # a run whose id is a prefix of ours
    "swarmevo/abc123/world/state",        # not a robot key
    "swarmevo/abc123/robots/3/act",
    "swarmevo/abc123/robot//act",         # no id
    "swarmevo/abc123/robot/x/act",
    "swarmevo/abc123/robot/3a/act",
    "swarmevo/abc123/robot/-1/act",
    "swarmevo/abc123/robot/+1/act",
    "swarmevo/abc123/robot/ 1/act",
    "swarmevo/abc123/robot/1.0/act",
    "swarmevo/abc123/robot/*/act",
    "swarmevo/abc123/robot/",
    "other/abc123/robot/3/act",
    "",
])
def test_robot_id_rejects_foreign_keys(key):
    with pytest.raises(P.MalformedMessage):
        P.KeyExprs("abc123").robot_id(key)


def test_robot_id_rejects_non_ascii_digits():
    with pytest.raises(P.MalformedMessage):
        P.KeyExprs("r").robot_id("swarmevo/r/robot/\u00b2/act")


@pytest.mark.parametrize("run_id", ["", "a/b", "run*", "**", "$run", "a?b", "a#b", "/", "x/"])
def test_keys_reject_bad_run_ids(run_id):
    with pytest.raises(ValueError):
        P.KeyExprs(run_id)


@pytest.mark.parametrize("run_id", ["0a1b2c3d4e5f", "run-1", "my_run.2", "R"])
def test_keys_accept_plain_run_ids(run_id):
    assert P.KeyExprs(run_id).root == f"swarmevo/{run_id}"


def test_telemetry_whose_pool_or_tick_disagrees_with_its_record_is_malformed():
    good = sample_telemetry()
    for record in (good.record._replace(heard=good.record.heard + 1),
                   good.record._replace(end_tick=good.record.end_tick + 1)):
        payload = bytearray(P.Telemetry(record, 2).encode())
        if record.end_tick != good.record.end_tick:
            payload[4:8] = good.record.end_tick.to_bytes(4, "little")  # header tick kept
        with pytest.raises(P.MalformedMessage):
            P.Telemetry.decode(bytes(payload))
