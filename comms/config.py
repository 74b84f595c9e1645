"""Comms (broker) settings: range, packet loss (independent or bursty), latency and jitter."""

from dataclasses import dataclass, field

LOSS_MODELS = ("independent", "burst")


@dataclass(frozen=True)
class CommsConfig:
    """range: centre-to-centre distance a broadcast reaches; latency: ticks between a broadcast
    and its delivery; jitter: each delivery waits a further U{0..jitter} ticks.

    loss_model "independent": each delivery is dropped with probability `loss`.
    loss_model "burst" (Gilbert–Elliott): each (sender, receiver) link has a good/bad state that
    moves good -> bad with `burst_p_good_bad` and bad -> good with `burst_p_bad_good` once per
    delivery attempt on that link; the attempt is dropped with `burst_loss_good` or
    `burst_loss_bad` for the state it is in. `loss` must then be 0 (it does not apply)."""

    range: float = field(default=80.0, metadata={"min": 0.0, "max": 1e9})
    loss: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    latency: int = field(default=0, metadata={"min": 0, "max": 1_000_000})
    jitter: int = field(default=0, metadata={"min": 0, "max": 1_000_000})
    loss_model: str = field(default="independent", metadata={"choices": LOSS_MODELS})
    burst_p_good_bad: float = field(default=0.05, metadata={"min": 0.0, "max": 1.0})
    burst_p_bad_good: float = field(default=0.25, metadata={"min": 0.0, "max": 1.0})
    burst_loss_good: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    burst_loss_bad: float = field(default=1.0, metadata={"min": 0.0, "max": 1.0})

    def __post_init__(self) -> None:
        if self.loss_model == "burst" and self.loss != 0.0:
            raise ValueError(f"comms.loss: {self.loss!r} is not allowed with loss_model = "
                             "\"burst\"; allowed: 0 (set burst_loss_good / burst_loss_bad)")

    @property
    def burst_bad_share(self) -> float:
        """Stationary probability of the bad state (0 if the chain never moves)."""
        moves = self.burst_p_good_bad + self.burst_p_bad_good
        return self.burst_p_good_bad / moves if moves > 0 else 0.0

    @property
    def burst_loss_rate(self) -> float:
        """Long-run drop rate of the burst model: the chain's stationary mix of the two rates."""
        bad = self.burst_bad_share
        return (1.0 - bad) * self.burst_loss_good + bad * self.burst_loss_bad
