"""The comms core: proximity-filtered, lossy, optionally delayed delivery of broadcasts.

Broadcasts of one tick are processed in sender order, receivers in id order, so the result
never depends on the order in which they arrived. With latency L a broadcast reaches every
robot in range at send time and is delivered L ticks later to those of them that are
listening then; with jitter J each (sender, receiver) delivery waits L + U{0..J} ticks, drawn
at send time (one integer per in-range pair, in order). The deliveries due at a tick are
processed in (send tick, sender, receiver) order. Loss is drawn per delivery at delivery time,
from the broker's own generator (read ahead when there is no jitter: Broker.refill), one
random() per due delivery: independent (lost when it is below `loss`), or bursty (Gilbert: one
two-state chain per (sender, receiver) link, running on the tick clock, whose state is drawn at
each delivery attempt on the link from the state at its previous attempt, k ticks earlier: bad,
so lost, with probability loss + (s - loss) * lam**k; CommsConfig.burst_lambda). A link's chain
starts, at its first attempt, in a state drawn from its stationary distribution, so the drop
rate is `loss` from the first attempt on. The link states take 9 * n_robots² bytes.
"""

from typing import NamedTuple

import numpy as np
from swarmevo.comms.config import CommsConfig
from swarmevo.shared.jit import kernel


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


@kernel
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


@kernel
def drops(burst: bool, states: np.ndarray, attempted: np.ndarray, tick: int, senders: np.ndarray,
          receivers: np.ndarray, u: np.ndarray, loss: float, lam: float,
          dropped: np.ndarray) -> int:
    """Which due deliveries (in order) are lost, into dropped[:m]; returns how many; one uniform
    u[k] per delivery. Independent loss: lost when u[k] < loss. Burst (`burst`): the link's state
    now, drawn from its state at its last attempt (`states`, n x n int8: -1 never attempted,
    0 good, 1 bad; `attempted`, n x n int64: that attempt's tick), bad when
    u[k] < loss + (state - loss) * lam**(tick - attempted); a bad link drops. Both updated."""
    lost = 0
    for k in range(senders.shape[0]):
        if burst:
            s = senders[k]
            r = receivers[k]
            state = states[s, r]
            p_bad = loss if state < 0 else loss + (state - loss) * lam ** (tick - attempted[s, r])
            d = u[k] < p_bad
            states[s, r] = 1 if d else 0
            attempted[s, r] = tick
        else:
            d = u[k] < loss
        dropped[k] = d
        if d:
            lost += 1
    return lost


LOOKAHEAD = 1024
"""Uniforms the broker draws ahead from its generator at a time (with no jitter, see Broker)."""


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
        self.counts = np.zeros(3, dtype=np.int64)
        """[broadcasts, deliveries, lost] so far (the properties of those names read them)."""
        self.lost_pairs: tuple[np.ndarray, np.ndarray] = (self._empty.senders, self._empty.senders)
        self.burst = config.loss_model == "burst"
        links = (n_robots, n_robots) if self.burst else (0, 0)
        self.link_states = np.full(links, -1, dtype=np.int8)
        self.link_attempted = np.zeros(links, dtype=np.int64)
        self.draws = 1 if self.burst or config.loss > 0.0 else 0
        """Uniforms the loss model takes per due delivery."""
        self.loss_params = np.array([config.loss, config.burst_lambda if self.burst else 0.0])
        """drops' parameters after u, in its order."""
        self.uniforms = np.zeros(LOOKAHEAD)
        self.cursor = np.array([LOOKAHEAD], dtype=np.int64)
        """uniforms[cursor[0]:] are drawn and not read yet (none before the first loss draw)."""

    @property
    def broadcasts(self) -> int:
        """Broadcasts routed so far."""
        return int(self.counts[0])

    @property
    def deliveries(self) -> int:
        """Deliveries made so far."""
        return int(self.counts[1])

    @property
    def lost(self) -> int:
        """Deliveries lost so far."""
        return int(self.counts[2])

    @property
    def direct(self) -> bool:
        """Whether routing a tick needs no queue (no latency, no jitter): in_range_pairs, then
        drops on uniforms read ahead. The inline runner then routes in its compiled tick
        (swarmevo/tick.py), which adds to `counts` and sets `lost_pairs` as route() would."""
        return self.config.latency == 0 and self.config.jitter == 0

    def refill(self, need: int) -> None:
        """At least `need` uniforms unread in `uniforms`, the unread ones first.

        With no jitter the loss draws are the only draws from the broker's generator, so they
        are read ahead, LOOKAHEAD at a time (rng.random(out=...)): the deliveries see the same
        doubles, in the same order, as rng.random(m) per tick would give them."""
        c = int(self.cursor[0])
        left = self.uniforms.size - c
        if left >= need:
            return
        unread = self.uniforms[c:].copy()
        if need > self.uniforms.size:
            self.uniforms = np.zeros(need)
        self.uniforms[:left] = unread
        self.rng.random(out=self.uniforms[left:])
        self.cursor[0] = 0

    def _uniforms(self, need: int) -> np.ndarray:
        if self.config.jitter:  # the jitter draws interleave: no reading ahead
            return self.rng.random(need)
        self.refill(need)
        c = int(self.cursor[0])
        self.cursor[0] = c + need
        return self.uniforms[c:c + need]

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
        self.counts[0] += int(broadcasting.sum()) if n_broadcasts is None else n_broadcasts
        latency, jitter = self.config.latency, self.config.jitter
        if latency == 0 and jitter == 0:
            senders, receivers = self._pairs(broadcasting, positions, listening)
            if senders.size == 0:
                return self._apply_loss(self._empty, tick)
            due = Deliveries(receivers.copy(), senders.copy(), generation[senders],
                             fitness[senders], genomes[senders])
            return self._apply_loss(due, tick)
        senders, receivers = self._pairs(broadcasting, positions, self._everyone)
        if senders.size:
            sent = Deliveries(receivers.copy(), senders.copy(), generation[senders],
                              fitness[senders], genomes[senders])
            if jitter == 0:
                self._queue.setdefault(tick + latency, []).append(sent)
            else:
                due_at = tick + latency + self.rng.integers(0, jitter, size=senders.size,
                                                            endpoint=True)
                for t in np.unique(due_at).tolist():
                    self._queue.setdefault(t, []).append(_select_rows(sent, due_at == t))
        batches = self._queue.pop(tick, None)
        if not batches:
            return self._apply_loss(self._empty, tick)
        due = Deliveries(*(np.concatenate(parts) for parts in zip(*batches, strict=True)))
        return self._apply_loss(_select_rows(due, listening[due.receivers]), tick)

    def _apply_loss(self, due: Deliveries, tick: int) -> Deliveries:
        m = due.receivers.size
        if m and self.draws:
            dropped = np.empty(m, dtype=np.bool_)
            self.counts[2] += drops(self.burst, self.link_states, self.link_attempted, tick,
                                    due.senders, due.receivers, self._uniforms(m * self.draws),
                                    *self.loss_params.tolist(), dropped)
            self.lost_pairs = (due.senders[dropped], due.receivers[dropped])
            due = _select_rows(due, ~dropped)
        elif self.lost_pairs[0].size:
            self.lost_pairs = (self._empty.senders, self._empty.senders)
        self.counts[1] += due.receivers.size
        return due

    @property
    def pending(self) -> int:
        """Deliveries queued for later ticks (latency > 0)."""
        return sum(b.receivers.size for batches in self._queue.values() for b in batches)


def _select_rows(d: Deliveries, mask: np.ndarray) -> Deliveries:
    return Deliveries(*(a[mask] for a in d))
