"""The recording as a person sees it, in a real browser (tests/browser_check.py), and the pixel checks
themselves on drawn pictures (so that they can fail)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.live import rrd_writer as R
from analysis.offline import rrd_reader as rrd
from tests import browser_check as B
from world.arena import INTERIOR_WALLS

ARENA = (600.0, 400.0)


def rgb(rgba: int) -> list[int]:
    return [(rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255]


def picture(y_up: bool = True, robots: bool = True, lost: bool = True, fs: bool = True) -> np.ndarray:
    """A screenshot-like picture: the arena at (20..620, 100..500), plots to its right."""
    img = np.full((700, 1000, 3), 255, dtype=np.uint8)
    left, top, w, h = 20, 100, 600, 400

    def line(x0: float, y0: float, x1: float, y1: float, colour: int) -> None:  # arena fractions, y up
        for s in np.linspace(0, 1, 800):
            x, y = x0 + s * (x1 - x0), y0 + s * (y1 - y0)
            row = top + (1 - y) * h if y_up else top + y * h
            img[int(round(row)), int(round(left + x * w))] = rgb(colour)

    for x0, y0, x1, y1 in [(0, 0, 1, 0), (1, 0, 1, 1), (1, 1, 0, 1), (0, 1, 0, 0), *INTERIOR_WALLS]:
        line(x0, y0, x1, y1, R.WALL.rgba)
    if robots:
        img[200:210, 200:210] = rgb(R.EVALUATING.rgba)
        img[300:310, 400:410] = rgb(R.LISTENING.rgba)
    if lost:
        img[250, 300:320] = rgb(R.LOST_STYLE.rgba)
    if fs:
        img[50:60, 700:720] = rgb(R.SWARM_RGBA)
    return img


def test_the_checks_pass_on_a_right_picture_and_fail_on_wrong_ones() -> None:
    seen = B.inspect(picture(), ARENA, lost_expected=True)
    assert seen.ok, seen.report()
    assert seen.arena == (20, 100, 620, 500)
    upside_down = B.inspect(picture(y_up=False), ARENA, lost_expected=True)
    assert not upside_down.ok and not upside_down.checks["wall x=0.5 y=0..0.18 drawn y-up"][0]
    for wrong, check in (({"robots": False}, "evaluating (blue) robots"),
                         ({"lost": False}, "lost (red) transfers"), ({"fs": False}, "F_s plot drawn")):
        assert not B.inspect(picture(**wrong), ARENA, lost_expected=True).checks[check][0], check
    assert not B.inspect(picture(), (800.0, 400.0), lost_expected=True).checks["arena"][0]  # wrong aspect
    assert not B.inspect(np.full((700, 1000, 3), 255, dtype=np.uint8), ARENA, True).ok  # nothing drawn yet


CHROMIUM = B.find_chromium()


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (Debian: apt-get install chromium; "
                                             ".ci/run installs it)")
def test_a_person_sees_the_recording_right_way_up_readable_and_complete(tmp_path: Path) -> None:
    seen, shot, seconds = B.check(tmp_path, chromium=CHROMIUM)
    assert seen.ok, f"{shot} after {seconds:.0f} s:\n{seen.report()}"
    # what the screenshot shows is what the recording holds at its last tick, where the viewer opens
    recording = rrd.read(tmp_path / "run" / "recording.rrd")
    last = B.CHECK_RUN["run"]["steps"]
    times, lost = recording.points(R.LOST, "Arrows2D:vectors")
    assert times[-1] == last and len(lost[-1]) > 0
