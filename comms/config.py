"""Comms (broker) settings: range, packet loss (independent or bursty), latency and jitter."""

from dataclasses import dataclass, field

LOSS_MODELS = ("independent", "burst")


@dataclass(frozen=True)
class CommsConfig:
    """range: centre-to-centre distance a broadcast reaches; latency: ticks between a broadcast
    and its delivery; jitter: each delivery waits a further U{0..jitter} ticks.

    `loss` is the mean share of deliveries lost, under either loss_model:
    "independent": each delivery is dropped with probability `loss`.
    "burst" (Gilbert): each (sender, receiver) link is a two-state Markov chain in time, one step
    per tick, good (delivers) or bad (drops), in the bad state a share `loss` of the time, for
    `burst_length` ticks on average at a stretch (the mean length of a run of losses on a link
    attempted every tick). burst_length = 1 / (1 - loss) is independent loss; shorter alternates,
    longer bursts. See `burst_chain`."""

    range: float = field(default=80.0, metadata={"min": 0.0, "max": 1e9})
    loss: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    latency: int = field(default=0, metadata={"min": 0, "max": 1_000_000})
    jitter: int = field(default=0, metadata={"min": 0, "max": 1_000_000})
    loss_model: str = field(default="independent", metadata={"choices": LOSS_MODELS})
    burst_length: float = field(default=10.0, metadata={"min": 1.0, "max": 1e9})

    def __post_init__(self) -> None:
        if self.loss_model != "burst":
            return
        if self.loss >= 1.0:
            raise ValueError(f"comms.loss: {self.loss!r} is out of range with loss_model = "
                             "\"burst\"; allowed: a number from 0 to below 1")
        shortest = max(1.0, self.loss / (1.0 - self.loss))
        if self.burst_length < shortest:
            raise ValueError(f"comms.burst_length: {self.burst_length!r} is out of range for "
                             f"comms.loss = {self.loss!r}; allowed: a number from {shortest!r} "
                             "(the chain leaves the good state every tick) to 1e9")

    @property
    def burst_lambda(self) -> float:
        """The burst chain's second eigenvalue, 1 - p_good_bad - p_bad_good: it leaves the bad
        state with p_bad_good = 1 / burst_length a tick and the good state with
        p_good_bad = p_bad_good * loss / (1 - loss) (so the bad state's stationary share is
        `loss`). k ticks after being in state s (1 bad, 0 good) a link is bad with probability
        loss + (s - loss) * burst_lambda**k."""
        return 1.0 - 1.0 / (self.burst_length * (1.0 - self.loss))
