"""What a screenshot of the default blueprint must show, checked on its pixels (``inspect``), against
what the recording holds at the tick the viewer opens at (``Expected``).

The arena is found by its wall colour: the outer wall is a band, its rows and columns the longest
wall-coloured runs of the left part of the screen; its inner edges are the physical wall, so robot and
arena positions map to pixels through them. Every colour comes from ``rrd_writer`` (its ``Style``s);
rerun shades a disc (darker towards its rim) and fills a bar at ``BAR_OPACITY``, so discs are matched
by hue (``shade_of``) and bars by their colour over white.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from swarmevo.analysis.live import rrd_writer as R
from swarmevo.world.arena import INTERIOR_WALLS

TOLERANCE = 40
"""Largest difference per channel between a pixel and a colour that counts as that colour."""
BAR_OPACITY = 0.75
"""rerun draws a bar chart's bars at this opacity."""
HEAD_WIDTH_PX = 5
"""Narrowest arrowhead (across) that shows a direction: rrd_writer's 2.5-point arrows have heads of 7-8 px
and shafts of 4-5 px at any zoom (as measured here); the 2-pixel heads of 1-point arrows do not pass."""
HEAD_OVER_SHAFT = 1.35
"""How much wider than its shaft (its median width) an arrow's head must be."""


@dataclass(frozen=True)
class Expected:
    """What the recording holds at the tick the viewer opens at: the arena's size, the robots' positions
    (run coordinates) and radius, whether a lost arrow is drawn, whether the task has food, and F_s by
    generation (what the bar chart shows)."""

    arena: tuple[float, float]
    robots: np.ndarray
    radius: float
    lost: bool
    food: bool
    fitness: np.ndarray
    tick: int | None = None


@dataclass(frozen=True)
class Arena:
    """The arena on screen: ``inner`` the physical boundary (the band's inner edges), ``outer`` the band's
    outer edges, both (left, top, right, bottom) in pixels."""

    inner: tuple[int, int, int, int]
    outer: tuple[int, int, int, int]

    def to_px(self, xy: np.ndarray, size: tuple[float, float]) -> np.ndarray:
        """(N, 2) run coordinates (y up) as (N, 2) pixel (column, row) positions."""
        left, top, right, bottom = self.inner
        return np.stack((left + xy[:, 0] / size[0] * (right - left),
                         bottom - xy[:, 1] / size[1] * (bottom - top)), axis=1)

    def scale(self, size: tuple[float, float]) -> float:
        """Pixels per arena unit."""
        return (self.inner[2] - self.inner[0]) / size[0]


@dataclass
class Seen:
    """What one screenshot shows: the arena on screen and the check results."""

    arena: Arena | None = None
    checks: dict[str, tuple[bool, str]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(ok for ok, _ in self.checks.values())

    def report(self) -> str:
        return "\n".join(f"{'ok  ' if ok else 'FAIL'} {name}: {why}"
                         for name, (ok, why) in self.checks.items())


def rgb(rgba: int) -> np.ndarray:
    return np.array([(rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255], dtype=np.int16)


def near(img: np.ndarray, rgba: int, tolerance: int = TOLERANCE) -> np.ndarray:
    """Mask of the pixels within ``tolerance`` per channel of the colour 0xRRGGBBAA."""
    return (np.abs(img.astype(np.int16) - rgb(rgba)) <= tolerance).all(axis=2)


def on_white(rgba: int, opacity: float) -> int:
    """The colour 0xRRGGBBAA drawn at ``opacity`` over white, as 0xRRGGBBFF."""
    r, g, b = (opacity * rgb(rgba) + (1 - opacity) * 255).round().astype(int).tolist()
    return r << 24 | g << 16 | b << 8 | 0xFF


def shade_of(img: np.ndarray, rgba: int, tolerance: float = 0.1) -> np.ndarray:
    """Mask of the pixels of the colour's hue at 55-110 % of its brightness (a shaded disc, not the
    white it is blended into at its anti-aliased rim)."""
    c = rgb(rgba).astype(np.float32)
    px = img.astype(np.float32)
    bright = px.max(axis=2)
    hue = px / np.maximum(bright, 1)[..., None]
    return ((np.abs(hue - c / c.max()) <= tolerance).all(axis=2)
            & (bright >= 0.55 * c.max()) & (bright <= 1.1 * c.max() + 1))


def robot_mask(img: np.ndarray) -> np.ndarray:
    """Robot discs, either phase, holes (the heading line) filled."""
    return ndimage.binary_fill_holes(shade_of(img, R.EVALUATING.rgba) | shade_of(img, R.LISTENING.rgba))


def _runs(indices: np.ndarray) -> list[np.ndarray]:
    """Consecutive runs of sorted indices."""
    return np.split(indices, np.flatnonzero(np.diff(indices) > 1) + 1) if len(indices) else []


def find_arena(img: np.ndarray) -> Arena | None:
    """The outer wall on screen: the first and last runs of rows (and of columns) whose wall-coloured
    pixels are the most in the left part of the screen (the arena view), or None if none is drawn."""
    h, w = img.shape[:2]
    mask = near(img, R.WALL.rgba, 24)[:, : int(0.7 * w)]
    rows, cols = mask.sum(axis=1), mask.sum(axis=0)
    if rows.max(initial=0) < 100 or cols.max(initial=0) < 60:
        return None
    long_rows = _runs(np.flatnonzero(rows >= 0.8 * rows.max()))
    long_cols = _runs(np.flatnonzero(cols >= 0.8 * cols.max()))
    if len(long_rows) < 2 or len(long_cols) < 2:
        return None
    inner = (int(long_cols[0].max()) + 1, int(long_rows[0].max()) + 1, int(long_cols[-1].min()) - 1,
             int(long_rows[-1].min()) - 1)
    outer = (int(long_cols[0].min()), int(long_rows[0].min()), int(long_cols[-1].max()),
             int(long_rows[-1].max()))
    return Arena(inner, outer)


def check_aspect(arena: Arena, exp: Expected) -> tuple[bool, str]:
    left, top, right, bottom = arena.inner
    aw, ah = right - left, bottom - top
    ratio, want = aw / max(ah, 1), exp.arena[0] / exp.arena[1]
    return (abs(ratio / want - 1) < 0.05 and aw > 300,
            f"{aw} x {ah} px at ({left}, {top}), aspect {ratio:.3f} (arena {want:.3f})")


def check_interior_walls(img: np.ndarray, arena: Arena) -> dict[str, tuple[bool, str]]:
    """Each vertical interior wall where a y-up drawing puts it, not where a y-down one would."""
    walls = near(img, R.WALL.rgba, 24)
    left, top, right, bottom = arena.inner
    aw, ah = right - left, bottom - top

    def wall_share(x: float, y0: float, y1: float) -> float:
        """Share of rows between heights y0 < y1 (fractions of the arena, y up) with wall at x."""
        col = int(round(left + x * aw))
        r0, r1 = int(round(bottom - y1 * ah)), int(round(bottom - y0 * ah))
        return float(walls[r0:r1, col - 2:col + 3].any(axis=1).mean()) if r1 > r0 else 0.0

    checks = {}
    for x0, y0, x1, y1 in INTERIOR_WALLS:
        if x0 != x1:
            continue  # vertical interior walls tell up from down
        lo, hi = min(y0, y1), max(y0, y1)
        up = wall_share(x0, lo + 0.03, hi - 0.03)
        down = wall_share(x0, 1 - hi + 0.03, 1 - lo - 0.03)
        distinct = (1 - hi, 1 - lo) != (lo, hi) and (hi <= 1 - hi or lo >= 1 - lo)
        checks[f"wall x={x0:g} y={lo:g}..{hi:g} drawn y-up"] = (
            up > 0.7 and (not distinct or down < 0.3),
            f"wall at {100 * up:.0f}% of its y-up place" + (f", {100 * down:.0f}% of its y-down place"
                                                             if distinct else ""))
    return checks


def check_robots_in_place(discs: np.ndarray, arena: Arena, exp: Expected) -> tuple[bool, str]:
    """Every robot drawn where the recording has it at the opening tick, y up: robot colour (``discs``,
    ``robot_mask``) over most of a ring from half its radius to its rim around its centre (rerun lightens
    a disc's centre)."""
    px = exp.radius * arena.scale(exp.arena)
    reach = int(np.ceil(px))
    yy, xx = np.mgrid[-reach:reach + 1, -reach:reach + 1]
    ring = (yy ** 2 + xx ** 2 >= (0.45 * px) ** 2) & (yy ** 2 + xx ** 2 <= (0.95 * px) ** 2)
    hits = 0
    for c, r in np.round(arena.to_px(exp.robots, exp.arena)).astype(int):
        patch = discs[max(r - reach, 0):r + reach + 1, max(c - reach, 0):c + reach + 1]
        if patch.shape == ring.shape and patch[ring].mean() >= 0.5:
            hits += 1
    n = len(exp.robots)
    return hits >= 0.9 * n and n > 0, f"{hits} of {n} robots drawn at their tick-{exp.tick} positions"


def disc_diameters(discs: np.ndarray) -> np.ndarray:
    """Diameters (px) of the round, separate robot discs (touching ones merge and are left out)."""
    labels, n = ndimage.label(discs)
    out = []
    for box in ndimage.find_objects(labels):
        h, w = box[0].stop - box[0].start, box[1].stop - box[1].start
        if abs(h - w) <= 2 and h >= 6:
            out.append(0.5 * (h + w))
    return np.array(out)


def check_robot_radius(discs: np.ndarray, arena: Arena, exp: Expected) -> tuple[bool, str]:
    """The discs drawn at the body radius: the median disc diameter is 2 r in pixels."""
    d = disc_diameters(discs)
    want = 2 * exp.radius * arena.scale(exp.arena)
    if len(d) < 3:
        return False, f"{len(d)} separate round discs (at least 3)"
    got = float(np.median(d))
    return abs(got / want - 1) < 0.12, f"median disc {got:.1f} px across, the body {want:.1f} px"


def check_contact(discs: np.ndarray, arena: Arena, exp: Expected) -> tuple[bool, str]:
    """No robot drawn over the outer wall, and a robot the recording has touching it (its rim within 1
    unit of it) drawn reaching the band's inner edge."""
    left, top, right, bottom = arena.inner
    band = np.zeros(discs.shape, dtype=bool)
    o_left, o_top, o_right, o_bottom = arena.outer
    band[o_top:o_bottom + 1, o_left:o_right + 1] = True
    band[top:bottom + 1, left:right + 1] = False
    over = int((discs & band).sum())
    x, y = exp.robots[:, 0], exp.robots[:, 1]
    # rim to wall on the left, right, bottom and top
    gap = np.stack((x, exp.arena[0] - x, y, exp.arena[1] - y), axis=1) - exp.radius
    touching = np.flatnonzero(gap.min(axis=1) <= 1.0)
    centres = np.round(arena.to_px(exp.robots, exp.arena)).astype(int)
    px = exp.radius * arena.scale(exp.arena)
    short = [i for i in touching
             if not reaches_edge(discs, centres[i], int(gap[i].argmin()), arena.inner, px)]
    return over <= 2 and not short, (f"{over} robot px over the wall band; {len(touching)} robots touching"
                                     f" the wall at this tick, {len(short)} of them drawn short of it")


def reaches_edge(discs: np.ndarray, centre: np.ndarray, side: int, inner: tuple[int, int, int, int],
                 radius_px: float) -> bool:
    """Whether the disc at ``centre`` (column, row) reaches within 2 px of the inner edge on ``side``
    (0 left, 1 right, 2 bottom, 3 top): its farthest pixel that way, within 1.3 radii, on a strip 5 px
    wide through the centre (so that the heading line does not cut it)."""
    c, r = int(centre[0]), int(centre[1])
    reach = int(1.3 * radius_px) + 2
    left, top, right, bottom = inner
    strip = {0: discs[r - 2:r + 3, max(c - reach, 0):c + 1].any(axis=0)[::-1],
             1: discs[r - 2:r + 3, c:c + reach + 1].any(axis=0),
             2: discs[r:r + reach + 1, c - 2:c + 3].any(axis=1),
             3: discs[max(r - reach, 0):r + 1, c - 2:c + 3].any(axis=1)[::-1]}[side]
    if not strip.any():
        return False
    far = int(np.flatnonzero(strip).max())
    ends = {0: c - far <= left + 2, 1: c + far >= right - 2, 2: r + far >= bottom - 2, 3: r - far <= top + 2}
    return ends[side]


def arrow_mask(img: np.ndarray) -> np.ndarray:
    return near(img, R.DELIVERED_STYLE.rgba) | near(img, R.LOST_STYLE.rgba)


def check_arrows_under_robots(img: np.ndarray, arena: Arena, exp: Expected) -> tuple[bool, str]:
    """No arrow pixel inside a robot's disc (2 px in from its rim, where the recording has it): arrows lie
    under the robots, so an arrow never hides one it passes."""
    arrows = arrow_mask(img)
    rim = exp.radius * arena.scale(exp.arena) - 2
    reach = int(np.ceil(rim))
    yy, xx = np.mgrid[-reach:reach + 1, -reach:reach + 1]
    core = yy ** 2 + xx ** 2 <= rim ** 2
    count = 0
    for c, r in np.round(arena.to_px(exp.robots, exp.arena)).astype(int):
        patch = arrows[r - reach:r + reach + 1, c - reach:c + reach + 1]
        if patch.shape == core.shape:
            count += int(patch[core].sum())
    return count <= 3, f"{count} arrow px inside robot discs"


def head_widths(mask: np.ndarray, min_length: int = 20) -> list[tuple[float, float]]:
    """(widest, median) cross-section in pixels of each arrow-shaped component of ``mask`` at least
    ``min_length`` long, across its main axis; the widest over 2 pixels along it (a head, not a speck)."""
    labels, n = ndimage.label(mask)
    out = []
    for i in range(1, n + 1):
        pts = np.argwhere(labels == i).astype(np.float64)
        if len(pts) < min_length:
            continue
        pts -= pts.mean(axis=0)
        axis = np.linalg.svd(pts, full_matrices=False)[2][0]
        along, across = pts @ axis, pts @ np.array([-axis[1], axis[0]])
        if np.ptp(along) < min_length:
            continue
        bins = np.round(along - along.min()).astype(int)
        widths = np.array([np.ptp(across[bins == b]) + 1 for b in np.unique(bins)])
        out.append((float(ndimage.minimum_filter1d(widths, 2).max()), float(np.median(widths))))
    return out


def check_arrowheads(img: np.ndarray, arena: Arena) -> tuple[bool, str]:
    """Arrows with heads that show their direction: most arrows' widest part (the head) at least
    HEAD_WIDTH_PX across and HEAD_OVER_SHAFT times the arrow's median width (the shaft); bundles of
    overlapping arrows (twice the usual median width) are left out."""
    inside = np.zeros(img.shape[:2], dtype=bool)
    left, top, right, bottom = arena.inner
    inside[top:bottom, left:right] = True
    found = [w for style in (R.DELIVERED_STYLE, R.LOST_STYLE)
             for w in head_widths(near(img, style.rgba) & inside)]
    usual = float(np.median([shaft for _, shaft in found])) if found else 0.0
    arrows = [w for w in found if w[1] <= 2 * usual]
    headed = [w for w in arrows if w[0] >= HEAD_WIDTH_PX and w[0] >= HEAD_OVER_SHAFT * w[1]]
    return len(arrows) >= 2 and len(headed) >= 0.6 * len(arrows), (
        f"{len(headed)} of {len(arrows)} arrows with a head >= {HEAD_WIDTH_PX} px and {HEAD_OVER_SHAFT} x the"
        f" shaft ({len(found) - len(arrows)} bundles left out)")


def check_lost(img: np.ndarray, arena: Arena, exp: Expected) -> tuple[bool, str]:
    left, top, right, bottom = arena.inner
    count = int(near(img, R.LOST_STYLE.rgba)[top + 3:bottom - 2, left + 3:right - 2].sum())
    if not exp.lost:
        return count == 0, f"{count} px (no lost arrow at this tick)"
    return count >= 4, f"{count} px (at least 4)"


def bars(mask: np.ndarray) -> list[tuple[int, int, int]]:
    """(centre column, top row, bottom row) of each bar in ``mask``, left to right."""
    cols = np.flatnonzero(mask.any(axis=0))
    out = []
    for run in _runs(cols):
        if len(run) < 2:
            continue
        rows = np.flatnonzero(mask[:, run].any(axis=1))
        out.append((int(run.mean()), int(rows.min()), int(rows.max())))
    return out


def check_fitness_bars(img: np.ndarray, arena: Arena, exp: Expected) -> tuple[bool, str]:
    """F_s by generation from 0: in the plot right of the arena (top third), one bar per generation in
    order, on one baseline, each as tall as its F_s on one scale."""
    mask = np.zeros(img.shape[:2], dtype=bool)
    mask[: img.shape[0] // 3, arena.outer[2] + 10:] = True
    found = bars(near(img, on_white(R.SWARM_RGBA, BAR_OPACITY), 24) & mask)
    values = np.asarray(exp.fitness, dtype=np.float64)
    if not found or not (values > 0).any():
        return False, f"{len(found)} bars, {int((values > 0).sum())} positive F_s"
    heights = np.array([b - t + 1 for _, t, b in found], dtype=np.float64)
    scale = heights.max() / values.max()
    shown = values[values * scale >= 2]  # bars shorter than 2 px are not counted
    base = [b for _, _, b in found]
    if len(shown) != len(found):
        return False, f"{len(found)} bars for {len(shown)} generations with F_s > 0"
    error = np.abs(heights - shown * scale).max()
    return (max(base) - min(base) <= 1 and error <= max(2.0, 0.05 * heights.max()),
            f"{len(found)} bars on baseline rows {min(base)}..{max(base)}, heights off F_s x {scale:.2f} px"
            f" by <= {error:.1f} px")


def check_legend(img: np.ndarray, arena: Arena, exp: Expected) -> tuple[bool, str]:
    """A food swatch in the legend (lower right) exactly when the task has food."""
    count = int(near(img, R.FOOD_STYLE.rgba)[img.shape[0] // 2:, arena.outer[2] + 10:].sum())
    if exp.food:
        return count >= 10, f"{count} food-coloured px in the legend (a food swatch)"
    return count == 0, f"{count} food-coloured px in the legend (no food in this task)"


def inspect(img: np.ndarray, exp: Expected) -> Seen:
    """Check one screenshot of the default blueprint of a recording against what it holds."""
    seen = Seen(find_arena(img))
    arena = seen.arena
    if arena is None:
        seen.checks["arena"] = (False, "no wall-coloured rectangle on screen")
        return seen
    seen.checks["arena"] = check_aspect(arena, exp)
    seen.checks.update(check_interior_walls(img, arena))
    discs = robot_mask(img)
    seen.checks["robots where the recording has them, y up"] = check_robots_in_place(discs, arena, exp)
    seen.checks["robots at their body radius"] = check_robot_radius(discs, arena, exp)
    seen.checks["robots touch the wall, never cover it"] = check_contact(discs, arena, exp)
    seen.checks["arrows under the robots"] = check_arrows_under_robots(img, arena, exp)
    seen.checks["arrowheads show the direction"] = check_arrowheads(img, arena)
    seen.checks["lost (red) transfers"] = check_lost(img, arena, exp)
    seen.checks["F_s bars by generation from 0"] = check_fitness_bars(img, arena, exp)
    seen.checks["legend of the task"] = check_legend(img, arena, exp)
    return seen
