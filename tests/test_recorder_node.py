"""The recorder node's handling of what it draws (no network: a stand-in mailbox, real codecs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from swarmevo.analysis.live.recorder import RecorderNode
from swarmevo.shared import protocol as P
from swarmevo.shared.runconfig import RunConfig

from tests.helpers import telemetry

N = 4


class Mailbox:
    """Subscriptions that are never fed: the test calls handle() itself."""

    def subscribe(self, *args: object) -> None:
        return None

    watch = subscribe


class Observer:
    every = 10

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def world_state(self, tick: int, *args: object) -> None:
        self.calls.append(("world", tick))

    def deliveries(self, tick: int, senders, receivers, lost_senders, lost_receivers) -> None:
        self.calls.append(("deliveries", tick, senders.tolist(), receivers.tolist(), lost_senders.tolist(),
                           lost_receivers.tolist()))

    def close(self) -> None:
        self.calls.append(("close",))


def node(tmp_path: Path) -> tuple[RecorderNode, Observer, P.KeyExprs]:
    keys, observer = P.KeyExprs("t"), Observer()
    run = RunConfig(robots=N, steps=100, task="navigation")
    return RecorderNode(None, keys, run, Mailbox(), tmp_path, observer), observer, keys


def state(tick: int) -> bytes:
    return P.State(tick, np.zeros(N, dtype=np.uint8), np.zeros((N, 3)), np.zeros((0, 2))).encode()


def test_lost_pairs_reach_the_drawing_and_bad_ones_are_counted(tmp_path: Path) -> None:
    rec, observer, keys = node(tmp_path)
    rec.handle("lost", keys.lost, P.Lost(9, np.array([0, 2]), np.array([1, 3])).encode(), None)
    assert observer.calls == [("deliveries", 9, [], [], [0, 2], [1, 3])]
    rec.handle("lost", keys.lost, P.Lost(9, np.array([N]), np.array([0])).encode(), None)  # no robot N
    rec.handle("lost", keys.lost, P.Lost(9, np.array([0]), np.array([1])).encode()[:-1], None)
    assert (rec.account.foreign, rec.account.malformed, rec.received["lost"]) == (1, 1, 3)
    assert len(observer.calls) == 1
    rec.close()


def test_a_recorded_state_is_drawn_once_the_next_state_is_in(tmp_path: Path) -> None:
    rec, observer, keys = node(tmp_path)
    rec.handle("state", keys.state, state(10), None)
    assert observer.calls == []  # the deliveries of tick 9 may still be on their way
    rec.handle("lost", keys.lost, P.Lost(9, np.array([1]), np.array([2])).encode(), None)
    rec.handle("state", keys.state, state(11), None)
    assert [c[:2] for c in observer.calls] == [("deliveries", 9), ("world", 10)]
    rec.handle("state", keys.state, state(20), None)
    rec.handle("end", keys.end, P.encode_json(P.Kind.END, 100, {}), None)  # the last one: at END
    assert observer.calls[-1] == ("world", 20)
    rec.close()
    assert observer.calls[-1] == ("close",) and observer.calls.count(("world", 20)) == 1


def test_a_telemetry_its_flags_did_not_announce_is_kept_and_a_state_with_nan_is_malformed(
        tmp_path: Path) -> None:
    """A robot late with the ACT of the tick it finished a generation in: STATE(t + 1) closes
    tick t without its row, which then comes; it is written (after that tick's), not lost, and
    the robot's later rows follow. A STATE with a NaN pose counts as malformed and closes
    nothing."""
    keys = P.KeyExprs("t")
    recorder = RecorderNode(None, keys, RunConfig(robots=N, steps=100, task="navigation"),
                            Mailbox(), tmp_path)
    key = keys.telemetry(2)
    broken = bytearray(state(3))
    broken[-8:] = np.array([np.nan]).tobytes()  # the last robot's angle
    recorder.handle("state", keys.state, bytes(broken), None)
    assert recorder.account.malformed == 1 and recorder.written_through == -1
    for t in range(1, 6):
        recorder.handle("state", keys.state, state(t), None)  # nobody announced: ticks 0..4 close
    assert recorder.written_through == 4
    for generation, end in ((0, 3), (1, 5)):
        recorder.handle("telemetry", key, telemetry(2, generation, 0, end, 1.5, 2, 1, 1), None)
    recorder.handle("state", keys.state, state(6), None)
    recorder.close()
    lines = (tmp_path / "generations.csv").read_text().splitlines()
    assert [ln.split(",")[:4] for ln in lines[1:]] == [["2", "0", "0", "3"], ["2", "1", "0", "5"]]
    assert recorder.account.malformed == 1
