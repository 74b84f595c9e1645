"""BUNDLE (docs/protocol.md §5): a process's per-robot payloads of one tick in one message. Its
entries come out byte for byte as they went in; what does not split, and an entry that is not
its key's process's to send, is counted and never reaches a node's per-robot handler."""

import numpy as np
import pytest
from swarmevo.comms import auth, bundle
from swarmevo.comms.account import Account
from swarmevo.shared import protocol as P

KEYS = P.KeyExprs("r1")
N = 10


def acts(robots: range, tick: int = 4) -> list[bytes]:
    return [P.encode_act(tick, r, P.LISTENING, 0.5, -0.25) for r in robots]


def unbundler(signing=None) -> tuple[bundle.Unbundler, Account]:
    account = Account(received=("act", "bundle"))
    return bundle.Unbundler(KEYS, "act", N, account, signing), account


class Capture:
    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        self.payload, self.attachment = payload, attachment


def test_entries_round_trip_byte_for_byte():
    rng = np.random.default_rng(3)
    entries = [P.Sense(7, 2, 19, 1, tuple(rng.random(18))).encode(), *acts(range(2, 5)),
               P.encode_broadcast(7, 3, 1, 2.5, rng.normal(size=38))]
    payload = P.encode_bundle(7, entries)
    assert len(payload) == 8 + sum(8 + len(e) for e in entries)
    assert P.HEADER.unpack_from(payload) == (P.VERSION, P.Kind.BUNDLE, len(entries), 7)
    assert P.split_bundle(payload) == entries
    assert [P.entry_robot(e) for e in entries] == [2, 2, 3, 4, 3]
    assert P.split_bundle(P.encode_bundle(0, [])) == []


def test_an_entry_size_that_does_not_add_up_is_malformed():
    payload = bytearray(P.encode_bundle(4, acts(range(2))))
    payload[8:12] = (33).to_bytes(4, "little")  # the first entry claims a byte more
    with pytest.raises(P.MalformedMessage, match="BUNDLE"):
        P.split_bundle(bytes(payload))
    payload[8:12] = (31).to_bytes(4, "little")
    with pytest.raises(P.MalformedMessage, match="BUNDLE"):
        P.split_bundle(bytes(payload))


def test_the_unbundler_hands_on_only_its_key_processes_robots():
    unbundle, account = unbundler()
    key = KEYS.bundle(2, 4, "act")
    got = unbundle(key, P.encode_bundle(4, acts(range(1, 6)) + [b"\x02\x02\x00\x00"]))
    assert [r for r, _ in got] == [2, 3, 4]
    assert [e for _, e in got] == acts(range(2, 5))
    # robots 1 and 5 are not robots 2-4's to speak for; the last entry names no robot
    assert (account.received["act"], account.foreign, account.malformed) == (3, 2, 1)
    # the handler counts what it is handed; a bundle that does not split counts once
    assert unbundle(key, b"\x02\x0b\x05\x00") == []
    assert (account.received["act"], account.malformed) == (4, 2)
    # a key naming no process, or robots beyond the run
    assert unbundle(KEYS.bundle(3, topic="act"), P.encode_bundle(4, acts(range(3, 4)))) == []
    assert unbundle(KEYS.bundle(8, 12, "act"), P.encode_bundle(4, acts(range(9, 12)))) == \
        [(9, acts(range(9, 10))[0])]
    assert (account.received["act"], account.foreign, account.malformed) == (7, 4, 3)
    assert account.received["bundle"] == 4


def test_tagged_bundles_carry_each_entrys_tag_in_order():
    secret = auth.new_secret()
    keys = auth.MacKeys(secret)
    entries = acts(range(2, 5))
    out = Capture()
    bundle.put(out, 4, entries, [keys(r) for r in range(2, 5)])
    assert out.attachment == b"".join(auth.sign(keys(r), e) for r, e in zip(range(2, 5), entries,
                                                                            strict=True))
    unbundle, account = unbundler(keys)
    key = KEYS.bundle(2, 4, "act")
    assert [r for r, _ in unbundle(key, out.payload, out.attachment)] == [2, 3, 4]
    assert account.foreign == 0
    # a wrong tag rejects its entry only; missing tags reject them all
    bad = bytearray(out.attachment)
    bad[auth.TAG_BYTES] ^= 1
    assert [r for r, _ in unbundle(key, out.payload, bytes(bad))] == [2, 4]
    assert unbundle(key, out.payload, None) == []
    assert unbundle(key, out.payload, out.attachment[:-1]) == []
    assert (account.received["act"], account.foreign) == (7, 7)
    untagged = Capture()
    bundle.put(untagged, 4, entries, None)
    assert untagged.attachment is None and untagged.payload == out.payload
