"""The comms core: proximity-filtered, lossy, optionally delayed delivery of broadcasts.

Broadcasts of one tick are processed in sender order, receivers in id order, so the result
never depends on the order in which they arrived. With latency L a broadcast reaches every
robot in range at send time and is delivered L ticks later to those of them that are
listening then; loss is drawn per delivery at delivery time, from the broker's own generator.
"""

from typing import NamedTuple

import numpy as np
from numba import njit

from comms.config import CommsConfig


class Deliveries(NamedTuple):
    """Genomes delivered this tick, one row per (sender, receiver)."""

    receivers: np.ndarray
    senders: np.ndarray
    generations: np.ndarray
    fitness: np.ndarray
    genomes: np.ndarray

    @staticmethod
    def empty(n_genes: int) -> "Deliveries":
        z = np.zeros(0, dtype=np.int64)
        return Deliveries(z, z, z, np.zeros(0), np.zeros((0, n_genes)))


@njit(cache=True)
def in_range_pairs(broadcasting: np.ndarray, positions: np.ndarray, receiving: np.ndarray,
                   comm_range: float, senders: np.ndarray, receivers: np.ndarray) -> int:
    """(sender, receiver) pairs within range, sender-major; -1 if the buffers are too small."""
    n = positions.shape[0]
    r2 = comm_range * comm_range
    rx = np.empty(n, dtype=np.int64)
    m = 0
    for j in range(n):
        if receiving[j]:
            rx[m] = j
            m += 1
    count = 0
    cap = senders.shape[0]
    for s in range(n):
        if not broadcasting[s]:
            continue
        sx = positions[s, 0]
        sy = positions[s, 1]
        for q in range(m):
            j = rx[q]
            if j == s:
                continue
            dx = positions[j, 0] - sx
            dy = positions[j, 1] - sy
            if dx * dx + dy * dy <= r2:
                if count == cap:
                    return -1
                senders[count] = s
                receivers[count] = j
                count += 1
    return count


class Broker:
    """Routes broadcasts to listening robots in range; counts broadcasts, deliveries, losses."""

    def __init__(self, config: CommsConfig, n_robots: int, n_genes: int,
                 rng: np.random.Generator) -> None:
        self.config = config
        self.n = n_robots
        self.n_genes = n_genes
        self.rng = rng
        self._senders = np.zeros(4 * n_robots, dtype=np.int64)
        self._receivers = np.zeros(4 * n_robots, dtype=np.int64)
        self._everyone = np.ones(n_robots, dtype=np.bool_)
        self._queue: dict[int, list[Deliveries]] = {}
        self._empty = Deliveries.empty(n_genes)
        self.broadcasts = 0
        self.deliveries = 0
        self.lost = 0
        self.lost_pairs: tuple[np.ndarray, np.ndarray] = (self._empty.senders, self._empty.senders)

    def _pairs(self, broadcasting: np.ndarray, positions: np.ndarray,
               receiving: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        while True:
            count = in_range_pairs(broadcasting, positions, receiving, self.config.range,
                                   self._senders, self._receivers)
            if count >= 0:
                return self._senders[:count], self._receivers[:count]
            self._senders = np.zeros(2 * self._senders.size, dtype=np.int64)
            self._receivers = np.zeros(2 * self._receivers.size, dtype=np.int64)

    def route(self, tick: int, broadcasting: np.ndarray, generation: np.ndarray,
              fitness: np.ndarray, genomes: np.ndarray, positions: np.ndarray,
              listening: np.ndarray, n_broadcasts: int | None = None) -> Deliveries:
        """Deliveries due at `tick`, given the tick's broadcasts (robot-indexed arrays, masked by
        `broadcasting`), all robots' positions and who is listening now."""
        self.broadcasts += int(broadcasting.sum()) if n_broadcasts is None else n_broadcasts
        latency = self.config.latency
        if latency == 0:
            senders, receivers = self._pairs(broadcasting, positions, listening)
            if senders.size == 0:
                return self._apply_loss(self._empty)
            due = Deliveries(receivers.copy(), senders.copy(), generation[senders],
                             fitness[senders], genomes[senders])
            return self._apply_loss(due)
        senders, receivers = self._pairs(broadcasting, positions, self._everyone)
        if senders.size:
            self._queue.setdefault(tick + latency, []).append(Deliveries(
                receivers.copy(), senders.copy(), generation[senders], fitness[senders],
                genomes[senders]))
        batches = self._queue.pop(tick, None)
        if not batches:
            return self._apply_loss(self._empty)
        due = Deliveries(*(np.concatenate(parts) for parts in zip(*batches, strict=True)))
        return self._apply_loss(_select_rows(due, listening[due.receivers]))

    def _apply_loss(self, due: Deliveries) -> Deliveries:
        loss = self.config.loss
        if loss > 0.0 and due.receivers.size:
            kept = self.rng.random(due.receivers.size) >= loss
            dropped = ~kept
            self.lost += int(dropped.sum())
            self.lost_pairs = (due.senders[dropped], due.receivers[dropped])
            due = _select_rows(due, kept)
        elif self.lost_pairs[0].size:
            self.lost_pairs = (self._empty.senders, self._empty.senders)
        self.deliveries += due.receivers.size
        return due

    @property
    def pending(self) -> int:
        """Deliveries queued for later ticks (latency > 0)."""
        return sum(b.receivers.size for batches in self._queue.values() for b in batches)


def _select_rows(d: Deliveries, mask: np.ndarray) -> Deliveries:
    return Deliveries(*(a[mask] for a in d))
