"""Comms (broker) settings: range, packet loss and latency."""

from dataclasses import dataclass, field


@dataclass(frozen=True)
class CommsConfig:
    """range: centre-to-centre distance a broadcast reaches; loss: independent drop probability
    per delivery; latency: ticks between a broadcast and its delivery."""

    range: float = field(default=80.0, metadata={"min": 0.0, "max": 1e9})
    loss: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    latency: int = field(default=0, metadata={"min": 0, "max": 1_000_000})
