"""The recording as a person sees it, in a real browser (tests/browser_check.py), and the pixel checks
themselves (tests/screen_checks.py) on drawn pictures, right and wrong, so that each can fail."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from swarmevo.analysis.live import rrd_writer as R
from swarmevo.analysis.offline import rrd_reader as rrd
from swarmevo.world.arena import INTERIOR_WALLS

from tests import browser_check as B
from tests import screen_checks as S

ARENA = (600.0, 400.0)
LEFT, TOP = 30, 110  # the arena's inner rectangle on the picture, one pixel per unit
ROBOTS = np.array([[100, 100], [200, 300], [400, 150], [500, 320], [300, 392], [550, 60], [150, 200]], float)
"""Robot 4 touches the top wall; robot 6 lies half-way between robots 0 and 1, whose arrow passes it."""
FITNESS = np.array([8.0, 5.0, 5.0, 7.0, 4.0, 1.0, 6.0])
EXPECTED = S.Expected(arena=ARENA, robots=ROBOTS, radius=8.0, lost=True, food=True, fitness=FITNESS,
                      tick=2550)


@dataclass(frozen=True)
class Scene:
    """How a picture is drawn: right by default; each field can draw one thing wrong."""

    y_up: bool = True
    band: bool = True  # the outer wall as a band outside the arena, else a line on the wall robots cover
    radius: float = 8.0
    arrows_over_robots: bool = False
    heads: bool = True
    lost: bool = True
    bars_from_zero: bool = True
    food_swatch: bool = True


def to_px(xy: np.ndarray, y_up: bool = True) -> np.ndarray:
    return np.stack((LEFT + xy[:, 0], TOP + (ARENA[1] - xy[:, 1] if y_up else xy[:, 1])), axis=1)


def window(img: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[slice, slice, np.ndarray, np.ndarray]:
    """The rows and columns of img between the points lo and hi (x, y), and their pixel coordinates."""
    c0, r0 = np.maximum(np.floor(lo).astype(int), 0)
    c1, r1 = np.ceil(hi).astype(int) + 1
    yy, xx = np.mgrid[r0:r1, c0:c1]
    return slice(r0, r1), slice(c0, c1), xx, yy


def disc(img: np.ndarray, centre: np.ndarray, radius: float, rgba: int) -> None:
    rows, cols, xx, yy = window(img, centre - radius, centre + radius)
    img[rows, cols][(xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 <= radius ** 2] = S.rgb(rgba)


def arrow(img: np.ndarray, start: np.ndarray, end: np.ndarray, rgba: int, heads: bool) -> None:
    """A shaft and a triangular head, rerun's shape: the head twice the shaft's width, as long as wide."""
    shaft, head = (4.0, 10.0) if heads else (1.0, 2.0)  # measure as rerun's 2.5- and 1-point arrows do
    d = end - start
    length = float(np.hypot(*d))
    unit = d / length
    rows, cols, xx, yy = window(img, np.minimum(start, end) - head, np.maximum(start, end) + head)
    along = (xx - start[0]) * unit[0] + (yy - start[1]) * unit[1]
    across = np.abs(-(xx - start[0]) * unit[1] + (yy - start[1]) * unit[0])
    half = np.where(along < length - head, shaft / 2, head / 2 * (length - along) / head)
    img[rows, cols][(along >= 0) & (along <= length) & (across <= half)] = S.rgb(rgba)


def rim_to_rim(a: np.ndarray, b: np.ndarray, radius: float,
               share: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    unit = (b - a) / np.hypot(*(b - a))
    start = a + radius * unit
    return start, start + share * (b - a - 2 * radius * unit)


def picture(scene: Scene = Scene()) -> np.ndarray:
    """A screenshot-like picture of EXPECTED: the arena (inner edges at LEFT, TOP), plots, legend."""
    img = np.full((700, 1100, 3), 255, dtype=np.uint8)
    x0, y0, x1, y1 = LEFT, TOP, LEFT + int(ARENA[0]), TOP + int(ARENA[1])
    wall = S.rgb(R.WALL.rgba)
    if scene.band:
        img[y0 - 6:y1 + 6, x0 - 6:x1 + 6] = wall
        img[y0:y1, x0:x1] = 255
    else:  # a 3-pixel line centred on the wall
        img[y0 - 1:y1 + 2, x0 - 1:x1 + 2] = wall
        img[y0 + 2:y1 - 1, x0 + 2:x1 - 1] = 255
    for wx0, wy0, wx1, wy1 in INTERIOR_WALLS:
        ends = to_px(np.array([[wx0, wy0], [wx1, wy1]]) * ARENA, scene.y_up)
        for t in np.linspace(0, 1, 800):
            c, r = np.round(ends[0] + t * (ends[1] - ends[0])).astype(int)
            img[r, c] = wall
    centres = to_px(ROBOTS, scene.y_up)

    def arrows() -> None:
        for i, j, style, share in ((0, 1, R.DELIVERED_STYLE, 1.0), (2, 3, R.DELIVERED_STYLE, 1.0),
                                   (1, 2, R.LOST_STYLE, 0.5 if scene.lost else 0.0)):
            if share:
                arrow(img, *rim_to_rim(centres[i], centres[j], scene.radius, share), style.rgba, scene.heads)

    if not scene.arrows_over_robots:
        arrows()
    for i, c in enumerate(centres):
        disc(img, c, scene.radius, (R.EVALUATING if i % 2 else R.LISTENING).rgba)
        img[int(round(c[1])), int(round(c[0])):int(round(c[0] + scene.radius))] = 255  # the heading
    if scene.arrows_over_robots:
        arrows()
    bar = S.rgb(S.on_white(R.SWARM_RGBA, S.BAR_OPACITY))
    for k, value in enumerate(FITNESS):
        height = int(20 * value) if scene.bars_from_zero else int(20 * (value - 1) + 6)
        img[200 - height:201, 680 + 40 * k:710 + 40 * k] = bar
    if scene.food_swatch:
        disc(img, np.array([760.0, 450.0]), 5, R.FOOD_STYLE.rgba)
    return img


WRONG = [  # a picture drawn wrong, and the check that must fail on it
    (Scene(y_up=False), "wall x=0.5 y=0..0.18 drawn y-up"),
    (Scene(y_up=False), "robots where the recording has them, y up"),
    (Scene(radius=12.0), "robots at their body radius"),
    (Scene(band=False), "robots touch the wall, never cover it"),
    (Scene(arrows_over_robots=True), "arrows under the robots"),
    (Scene(heads=False), "arrowheads show the direction"),
    (Scene(lost=False), "lost (red) transfers"),
    (Scene(bars_from_zero=False), "F_s bars by generation from 0"),
    (Scene(food_swatch=False), "legend of the task"),
]


def test_the_checks_pass_on_a_right_picture() -> None:
    seen = S.inspect(picture(), EXPECTED)
    assert seen.ok, seen.report()
    inner, outer = (LEFT, TOP, LEFT + 599, TOP + 399), (LEFT - 6, TOP - 6, LEFT + 605, TOP + 405)
    assert seen.arena == S.Arena(inner, outer)


@pytest.mark.parametrize(("scene", "check"), WRONG, ids=[check for _, check in WRONG])
def test_each_check_fails_on_a_picture_drawn_wrong(scene: Scene, check: str) -> None:
    seen = S.inspect(picture(scene), EXPECTED)
    assert not seen.checks[check][0], seen.report()


def test_the_checks_fail_on_what_the_recording_does_not_hold() -> None:
    assert not S.inspect(picture(), replace(EXPECTED, arena=(800.0, 400.0))).checks["arena"][0]  # aspect
    assert not S.inspect(picture(), replace(EXPECTED, food=False)).checks["legend of the task"][0]
    assert not S.inspect(picture(), replace(EXPECTED, lost=False)).checks["lost (red) transfers"][0]
    other_tick = replace(EXPECTED, robots=ROBOTS + [40.0, 0.0])
    assert not S.inspect(picture(), other_tick).checks["robots where the recording has them, y up"][0]
    assert not S.inspect(picture(), replace(EXPECTED, fitness=FITNESS[::-1])).checks[
        "F_s bars by generation from 0"][0]
    assert not S.inspect(np.full((700, 1100, 3), 255, dtype=np.uint8), EXPECTED).ok  # nothing drawn yet


CHROMIUM = B.find_chromium()


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (Debian: apt-get install chromium; "
                                             ".ci/run installs it)")
def test_a_person_sees_the_recordings_right_way_up_readable_and_complete(tmp_path: Path) -> None:
    for doc, name, moves in B.RUNS:
        seen, shot, seconds = B.check(tmp_path, doc, chromium=CHROMIUM, name=name, moves=moves)
        assert seen.ok, f"{shot} after {seconds:.0f} s:\n{seen.report()}"
    # what pixels cannot show, from the recording: the blueprint opens paused, the note says how to move
    recording = tmp_path / Path(B.RUNS[0][1]).stem / "recording.rrd"
    assert rrd.read_blueprint(recording).static["time_panel"]["TimePanelBlueprint:play_state"] == [1]
    note = rrd.read(recording).static[R.NOTES]["TextDocument:text"][0]
    assert R.NAVIGATION_HELP in note and "Ctrl + scroll" in note and "Reset to default blueprint" in note
