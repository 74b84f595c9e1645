"""Arena geometry: wall segments and free-position sampling."""

import math

import numpy as np
from swarmevo.shared.jit import kernel
from swarmevo.world.config import WorldConfig

# Interior walls as fractions of (width, height): x0, y0, x1, y1.
INTERIOR_WALLS = np.array(
    [
        [0.25, 0.20, 0.25, 0.55],
        [0.75, 0.45, 0.75, 0.80],
        [0.40, 0.50, 0.60, 0.50],
        [0.50, 0.00, 0.50, 0.18],
    ]
)


def walls(config: WorldConfig) -> np.ndarray:
    """All wall segments (W, 4) as x0, y0, x1, y1: the four boundaries first, then interior."""
    w, h = config.width, config.height
    boundary = np.array([[0, 0, w, 0], [w, 0, w, h], [w, h, 0, h], [0, h, 0, 0]], dtype=float)
    if not config.interior_walls:
        return boundary
    return np.vstack([boundary, INTERIOR_WALLS * np.array([w, h, w, h])])


@kernel
def point_segment_distance(px: float, py: float, x0: float, y0: float, x1: float, y1: float) -> float:
    dx = x1 - x0
    dy = y1 - y0
    ll = dx * dx + dy * dy
    t = 0.0
    if ll > 0.0:
        t = ((px - x0) * dx + (py - y0) * dy) / ll
        t = min(1.0, max(0.0, t))
    ex = px - (x0 + t * dx)
    ey = py - (y0 + t * dy)
    return np.sqrt(ex * ex + ey * ey)


@kernel
def is_free(
    x: float, y: float, radius: float, walls: np.ndarray,
    discs: np.ndarray, disc_radius: float, n_discs: int,
    others: np.ndarray, other_radius: float, n_others: int,
) -> bool:
    """True when a disc of `radius` at (x, y) touches no wall and no disc of either set."""
    for w in range(walls.shape[0]):
        if point_segment_distance(x, y, walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3]) <= radius:
            return False
    lim = (radius + disc_radius) ** 2
    for j in range(n_discs):
        dx = discs[j, 0] - x
        dy = discs[j, 1] - y
        if dx * dx + dy * dy <= lim:
            return False
    lim = (radius + other_radius) ** 2
    for j in range(n_others):
        dx = others[j, 0] - x
        dy = others[j, 1] - y
        if dx * dx + dy * dy <= lim:
            return False
    return True


ATTEMPTS = 100_000
"""Rejection samples tried for one free spot before the arena counts as too crowded."""


@kernel
def try_spot(u0: float, u1: float, width: float, height: float, radius: float,
             walls: np.ndarray, discs: np.ndarray, disc_radius: float, n_discs: int,
             others: np.ndarray, other_radius: float, n_others: int) -> tuple[float, float]:
    """One rejection sample from two uniforms in [0, 1): the spot (radius + u0 (width - 2 radius),
    radius + u1 (height - 2 radius)) if a disc of `radius` there overlaps nothing (is_free), else
    (nan, nan)."""
    x = radius + u0 * (width - 2 * radius)
    y = radius + u1 * (height - 2 * radius)
    if is_free(x, y, radius, walls, discs, disc_radius, n_discs, others, other_radius, n_others):
        return x, y
    return math.nan, math.nan


def crowded(config: WorldConfig, attempts: int = ATTEMPTS) -> RuntimeError:
    return RuntimeError(f"no free position found after {attempts} attempts: arena "
                        f"{config.width}x{config.height} is too crowded")


def free_position(
    rng: np.random.Generator, config: WorldConfig, radius: float, wall_segments: np.ndarray,
    discs: np.ndarray, disc_radius: float, n_discs: int,
    others: np.ndarray, other_radius: float, n_others: int, attempts: int = ATTEMPTS,
) -> tuple[float, float]:
    """Uniform rejection sample of a spot where a disc of `radius` overlaps nothing: try_spot on
    two uniforms drawn from `rng` per attempt."""
    for _ in range(attempts):
        u = rng.random(2)
        x, y = try_spot(u[0], u[1], config.width, config.height, radius, wall_segments, discs,
                        disc_radius, n_discs, others, other_radius, n_others)
        if x == x:
            return x, y
    raise crowded(config, attempts)
