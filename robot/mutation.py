"""Gaussian mutation."""

import numpy as np


def mutate(genome: np.ndarray, sigma: float, rng: np.random.Generator, clip: float = 0.0) -> np.ndarray:
    """A copy of genome with N(0, sigma^2) added to every gene; clipped to [-clip, clip] if clip > 0."""
    child = genome + rng.normal(0.0, sigma, genome.shape)
    if clip > 0.0:
        np.clip(child, -clip, clip, out=child)
    return child
