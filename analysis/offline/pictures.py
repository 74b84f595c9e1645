"""Two PNG pictures compared by what they show, with a tolerance for how they were rendered.

A figure redrawn by another matplotlib, or a screenshot taken by another Chromium, differs from
the shipped one in antialiasing and in where a glyph or a line edge falls to within a pixel,
while it shows the same thing; a figure of other data shows a curve elsewhere, an axis with
other ticks, a generation more or less. The measure separates the two:

- Both pictures must be the same size (a different size is a different picture).
- With `scale` > 1 both are first reduced to the means of `scale` x `scale` blocks (for a
  screenshot, whose rendering varies more than a figure's).
- A pixel *differs* when no pixel within `reach` pixels of it (a square of side 2 reach + 1) in
  the other picture is within `threshold` of it in every channel (colours in 0..1, over white),
  checked both ways round. Antialias noise below the threshold and an edge moved by at most
  `reach` pixels do not count; a curve moved further, a new tick label, a missing point do.
- The measure is the share of differing pixels; the pictures match when it is at most `share`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Tolerance:
    """How different two renderings of one picture may be (module docstring)."""

    threshold: float
    share: float
    reach: int = 1
    scale: int = 1

    def __str__(self) -> str:
        blocks = f", {self.scale}x{self.scale} block means" if self.scale > 1 else ""
        return (f"<= {self.share:.3%} of pixels off by > {self.threshold:g} beyond "
                f"{self.reach} px{blocks}")


@dataclass(frozen=True)
class Difference:
    """What compare() found: the share of differing pixels, or why the pictures do not compare."""

    share: float
    tolerance: Tolerance
    problem: str | None = None

    @property
    def ok(self) -> bool:
        return self.problem is None and self.share <= self.tolerance.share

    def __str__(self) -> str:
        if self.problem is not None:
            return f"{self.problem} (tolerance {self.tolerance})"
        return f"{self.share:.3%} of pixels differ (tolerance {self.tolerance})"


def read(path: Path) -> np.ndarray:
    """A PNG as an (H, W, 3) float array in 0..1, any alpha composited over white."""
    import matplotlib.image

    raw = np.asarray(matplotlib.image.imread(path))
    image = raw / np.iinfo(raw.dtype).max if raw.dtype.kind in "ui" else raw.astype(np.float64)
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    if image.shape[2] == 4:
        alpha = image[:, :, 3:]
        image = image[:, :, :3] * alpha + (1.0 - alpha)
    return image[:, :, :3]


def reduce(image: np.ndarray, scale: int) -> np.ndarray:
    """The means of `scale` x `scale` blocks (a last partial row or column of blocks dropped)."""
    if scale <= 1:
        return image
    h, w = image.shape[0] // scale * scale, image.shape[1] // scale * scale
    blocks = image[:h, :w].reshape(h // scale, scale, w // scale, scale, -1)
    return blocks.mean(axis=(1, 3))


def _unmatched(a: np.ndarray, b: np.ndarray, threshold: float, reach: int) -> np.ndarray:
    """The mask of a's pixels with no pixel of b within `reach` of them within `threshold` in every
    channel. Only pixels that differ from b's pixel in their own place are searched further."""
    h, w = a.shape[:2]
    ys, xs = np.nonzero(np.abs(a - b).max(axis=2) > threshold)
    padded = np.pad(b, ((reach, reach), (reach, reach), (0, 0)), mode="edge")
    here = a[ys, xs]
    best = np.full(ys.size, np.inf, dtype=a.dtype)
    for dy in range(2 * reach + 1):
        for dx in range(2 * reach + 1):
            np.minimum(best, np.abs(here - padded[ys + dy, xs + dx]).max(axis=1), out=best)
    mask = np.zeros((h, w), dtype=bool)
    mask[ys, xs] = best > threshold
    return mask


def differing(a: np.ndarray, b: np.ndarray, threshold: float, reach: int) -> np.ndarray:
    """The mask of pixels that differ (module docstring), for two pictures of one size."""
    return _unmatched(a, b, threshold, reach) | _unmatched(b, a, threshold, reach)


def compare(a: np.ndarray, b: np.ndarray, tolerance: Tolerance) -> Difference:
    """How much picture b differs from picture a, against the tolerance."""
    if a.shape != b.shape:
        return Difference(1.0, tolerance, f"size {b.shape[1]}x{b.shape[0]} px, "
                                          f"not {a.shape[1]}x{a.shape[0]} px")
    a, b = (reduce(np.asarray(x, dtype=np.float32), tolerance.scale) for x in (a, b))
    mask = differing(a, b, tolerance.threshold, tolerance.reach)
    return Difference(float(mask.mean()) if mask.size else 0.0, tolerance)


def compare_files(shipped: Path, made: Path, tolerance: Tolerance) -> Difference:
    """compare() of two PNG files: the shipped picture and the one made now."""
    return compare(read(shipped), read(made), tolerance)
