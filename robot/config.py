"""Robot (mEDEA) settings; defaults are the study's."""

from dataclasses import dataclass, field

SMALL_PROCESS = 15
"""A robot process hosting at most this many robots is small: its batch runs uncompiled, on
Python lists (no numpy call per tick, no numba in memory: ~50 MB a process), and its zenoh
session runs on one thread (its output per message is small and bounded, comms/session.py).
With 50 one-robot processes on 2 cores, numpy's per-call cost and cache footprint outweighed
the arithmetic (a median of 163 ticks/s with arrays, 194 with lists, interleaved runs)."""

NAVIGATION_REWARDS = ("signed", "forward")
"""How the navigation reward reads v_t: "signed" is the article's formula as written (driving
backwards earns a negative reward); "forward" uses max(v_t, 0) (backwards earns nothing)."""

ISOLATED = ("keep", "inactive")
"""What a robot that heard no genome does when its listening phase ends: "keep" (the article's
variant) selects from its own genome alone, so keeps it; "inactive" (the original mEDEA) stays
listening, still and silent, until it hears a genome, then selects as usual."""


@dataclass(frozen=True)
class RobotConfig:
    """Phase lengths in ticks, mutation and selection parameters.

    T_e = evaluation_ticks - U{0..evaluation_jitter}, drawn per robot and generation.
    gene_clip = 0 means unbounded genes; > 0 clips every gene to [-gene_clip, gene_clip].
    navigation_reward: "signed" (the article's formula as written) or "forward" (v_t read as
    max(v_t, 0)); see NAVIGATION_REWARDS.
    isolated: "keep" (the article's variant) or "inactive" (mEDEA's); see ISOLATED.
    broadcast_every: an evaluating robot broadcasts on its evaluation's first tick and every
    broadcast_every-th tick after (1: every tick, the article's rule; robot/medea.phase_masks).
    """

    evaluation_ticks: int = field(default=2000, metadata={"min": 1, "max": 10_000_000})
    evaluation_jitter: int = field(default=500, metadata={"min": 0, "max": 10_000_000})
    listening_ticks: int = field(default=200, metadata={"min": 1, "max": 10_000_000})
    sigma: float = field(default=0.5, metadata={"min": 0.0, "max": 100.0})
    tournament_k: int = field(default=2, metadata={"min": 1, "max": 1000})
    init_range: float = field(default=1.0, metadata={"min": 0.0, "max": 100.0})
    gene_clip: float = field(default=0.0, metadata={"min": 0.0, "max": 1e6})
    navigation_reward: str = field(default="signed", metadata={"choices": NAVIGATION_REWARDS})
    isolated: str = field(default="keep", metadata={"choices": ISOLATED})
    broadcast_every: int = field(default=1, metadata={"min": 1, "max": 10_000_000})

    def __post_init__(self) -> None:
        if self.evaluation_jitter >= self.evaluation_ticks:
            raise ValueError(
                f"robot.evaluation_jitter: {self.evaluation_jitter} is out of range; allowed: "
                f"0 to robot.evaluation_ticks - 1 ({self.evaluation_ticks - 1})"
            )
