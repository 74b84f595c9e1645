"""The recording as a person sees it: a run served by ``swarmevo view --web``, opened in headless
Chromium, screenshotted, and checked on its pixels.

    python -m tests.browser_check --out shots/              # the small check run (as tests/test_browser.py)
    python -m tests.browser_check --run RUN_DIR --out shots/  # a run recorded already, e.g. the README's
                                                            # (`swarmevo images` makes docs/img/viewer.png so)

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: JSON
messages ending in a NUL byte on file descriptors 3 and 4), with the standard library only. Its
WebGL is software-rendered (SwiftShader), so the viewer takes tens of seconds to draw: the
screenshots are polled until the arena, the robots and the F_s plot are drawn and the picture has
stopped changing (the whole recording is in: on a loaded machine the viewer can still be taking in
the recording, at an earlier tick, when everything is drawn), or a cap passes.

What is checked, on the arena found by its wall colour (the arena's bounding walls are its
longest lines): its aspect ratio; the interior walls where a y-up drawing puts them (one hangs
from the bottom boundary); blue and orange robot pixels; red (lost genome) pixels; and F_s-coloured
pixels in the plot right of the arena.
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from analysis.live import rrd_writer as R  # noqa: E402
from analysis.offline.pictures import differing  # noqa: E402
from world.arena import INTERIOR_WALLS  # noqa: E402

CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--ignore-gpu-blocklist", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--hide-scrollbars")
SIZE = (1600, 900)
RENDER_CAP_S = 240.0
"""Longest wait for the software-rendered viewer (it takes 35-45 s on an idle 2-core machine)."""
POLL_S = 3.0
SETTLED_SHARE = 0.0001
"""Two screenshots POLL_S apart show the same picture when at most this share of pixels differs by more
than 0.1 in a channel (analysis.offline.pictures.differing, no shift allowed)."""
TOLERANCE = 40
"""Largest difference per channel between a pixel and a colour that counts as that colour."""

CHECK_RUN = {  # a small, dense swarm with loss: transfers (and losses) in every recorded window
    "run": {"mode": "inline", "robots": 20, "steps": 3000, "seed": 3, "record_every": 25},
    "world": {"width": 600.0, "height": 400.0, "food": 40},
    "robot": {"evaluation_ticks": 300, "evaluation_jitter": 50, "listening_ticks": 100},
    "comms": {"loss": 0.25},
}


def find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


class Chromium:
    """A headless Chromium with one page, driven over ``--remote-debugging-pipe``."""

    def __init__(self, executable: str, size: tuple[int, int] = SIZE) -> None:
        to_child, self._to_child = os.pipe()
        self._from_child, from_child = os.pipe()
        self._profile = tempfile.mkdtemp(prefix="swarmevo-chromium-")

        def fds_3_and_4() -> None:  # in the child: the pipe ends where Chromium expects them
            a, b = os.dup(to_child), os.dup(from_child)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [executable, *CHROMIUM_FLAGS, f"--user-data-dir={self._profile}",
             f"--window-size={size[0]},{size[1]}", "--remote-debugging-pipe", "about:blank"],
            preexec_fn=fds_3_and_4, close_fds=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True)
        os.close(to_child)
        os.close(from_child)
        for fd in (self._to_child, self._from_child):
            os.set_inheritable(fd, False)
        self._buffer, self._id = b"", 0
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        self.call("Emulation.setDeviceMetricsOverride", session=True, width=size[0], height=size[1],
                  deviceScaleFactor=1, mobile=False)

    def call(self, method: str, session: bool = False, **params: object) -> dict:
        """Send one command and wait for its answer (events in between are skipped)."""
        self._id += 1
        message: dict = {"id": self._id, "method": method, "params": params}
        if session:
            message["sessionId"] = self.session
        os.write(self._to_child, json.dumps(message).encode() + b"\0")
        while True:
            answer = self._receive()
            if answer.get("id") == self._id:
                if "error" in answer:
                    raise RuntimeError(f"{method}: {answer['error']}")
                return answer["result"]

    def _receive(self) -> dict:
        while b"\0" not in self._buffer:
            chunk = os.read(self._from_child, 1 << 20)
            if not chunk:
                raise EOFError("chromium closed its debugging pipe")
            self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(raw)

    def open(self, url: str) -> None:
        self.call("Page.navigate", session=True, url=url)

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", session=True, format="png")["data"])

    def close(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=30)
        for fd in (self._to_child, self._from_child):
            os.close(fd)
        shutil.rmtree(self._profile, ignore_errors=True)


def pixels(png: bytes) -> np.ndarray:
    """A PNG as an (H, W, 3) uint8 array (Pillow comes with matplotlib)."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def near(img: np.ndarray, rgba: int, tolerance: int = TOLERANCE) -> np.ndarray:
    """Mask of the pixels within ``tolerance`` per channel of the colour 0xRRGGBBAA."""
    rgb = np.array([(rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255], dtype=np.int16)
    return (np.abs(img.astype(np.int16) - rgb) <= tolerance).all(axis=2)


@dataclass
class Seen:
    """What one screenshot shows: the arena's rectangle on screen and the check results."""

    arena: tuple[int, int, int, int] | None = None  # left, top, right, bottom
    checks: dict[str, tuple[bool, str]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(ok for ok, _ in self.checks.values())

    def report(self) -> str:
        return "\n".join(f"{'ok  ' if ok else 'FAIL'} {name}: {why}"
                         for name, (ok, why) in self.checks.items())


def find_arena(img: np.ndarray) -> tuple[int, int, int, int] | None:
    """The rectangle of the arena's boundary walls: the rows and columns with the longest wall-coloured
    runs in the left part of the screen (the arena view), or None if none is drawn yet."""
    h, w = img.shape[:2]
    mask = near(img, R.WALL.rgba, 24)[:, : int(0.7 * w)]
    rows, cols = mask.sum(axis=1), mask.sum(axis=0)
    if rows.max(initial=0) < 100 or cols.max(initial=0) < 60:
        return None
    long_rows = np.flatnonzero(rows >= 0.8 * rows.max())
    long_cols = np.flatnonzero(cols >= 0.8 * cols.max())
    return int(long_cols.min()), int(long_rows.min()), int(long_cols.max()), int(long_rows.max())


def inspect(img: np.ndarray, arena_size: tuple[float, float], lost_expected: bool) -> Seen:
    """Check one screenshot of the default blueprint of a recording of an arena of ``arena_size``."""
    seen = Seen(find_arena(img))
    if seen.arena is None:
        seen.checks["arena"] = (False, "no wall-coloured rectangle on screen")
        return seen
    left, top, right, bottom = seen.arena
    aw, ah = right - left, bottom - top
    ratio, want = aw / max(ah, 1), arena_size[0] / arena_size[1]
    seen.checks["arena"] = (abs(ratio / want - 1) < 0.05 and aw > 300,
                            f"{aw} x {ah} px at ({left}, {top}), aspect {ratio:.3f} (arena {want:.3f})")
    walls = near(img, R.WALL.rgba, 24)

    def wall_share(x: float, y0: float, y1: float) -> float:
        """Share of rows between heights y0 < y1 (fractions of the arena, y up) with wall at x."""
        col = int(round(left + x * aw))
        r0, r1 = int(round(bottom - y1 * ah)), int(round(bottom - y0 * ah))
        return float(walls[r0:r1, col - 2:col + 3].any(axis=1).mean()) if r1 > r0 else 0.0

    for x0, y0, x1, y1 in INTERIOR_WALLS:
        if x0 != x1:
            continue  # vertical interior walls tell up from down
        lo, hi = min(y0, y1), max(y0, y1)
        up = wall_share(x0, lo + 0.03, hi - 0.03)
        down = wall_share(x0, 1 - hi + 0.03, 1 - lo - 0.03)
        distinct = (1 - hi, 1 - lo) != (lo, hi) and (hi <= 1 - hi or lo >= 1 - lo)
        seen.checks[f"wall x={x0:g} y={lo:g}..{hi:g} drawn y-up"] = (
            up > 0.7 and (not distinct or down < 0.3),
            f"wall at {100 * up:.0f}% of its y-up place" + (f", {100 * down:.0f}% of its y-down place"
                                                             if distinct else ""))
    inside = np.zeros(img.shape[:2], dtype=bool)
    inside[top + 3:bottom - 2, left + 3:right - 2] = True
    for name, style, least in (("evaluating (blue) robots", R.EVALUATING, 20),
                               ("listening (orange) robots", R.LISTENING, 20),
                               ("lost (red) transfers", R.LOST_STYLE, 4 if lost_expected else None)):
        count = int((near(img, style.rgba) & inside).sum())
        if least is None:
            seen.checks[name] = (count == 0, f"{count} px (no loss in the run)")
        else:
            seen.checks[name] = (count >= least, f"{count} px (at least {least})")
    plot = np.zeros(img.shape[:2], dtype=bool)
    plot[: img.shape[0] // 3, right + 10:] = True
    count = int((near(img, R.SWARM_RGBA) & plot).sum())
    seen.checks["F_s plot drawn"] = (count >= 40, f"{count} F_s-coloured px right of the arena, top third")
    return seen


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Served:
    """``swarmevo view RUN --web --no-browser`` on free ports; ``url`` is the page it prints."""

    def __init__(self, run_dir: Path, timeout: float = 60.0) -> None:
        self.port, self.data_port = free_port(), free_port()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "swarmevo", "view", str(run_dir), "--web", "--no-browser",
             "--port", str(self.port), "--data-port", str(self.data_port)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        line = self.proc.stdout.readline()  # "swarmevo view: RUN/recording.rrd at URL (Ctrl-C stops)"
        if " at http" not in line:
            self.close()
            raise RuntimeError(f"swarmevo view did not serve: {line}{self.proc.stderr.read()}")
        self.url = line.split(" at ", 1)[1].split()[0]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=15)


def settled(before: np.ndarray | None, now: np.ndarray) -> tuple[bool, str]:
    """Whether a screenshot shows the same picture as the one POLL_S before it, and how much changed."""
    if before is None or before.shape != now.shape:
        return False, "no screenshot before this one"
    share = float(differing(before / 255.0, now / 255.0, 0.1, 0).mean())
    return share <= SETTLED_SHARE, f"{share:.3%} of pixels changed in {POLL_S:g} s"


def look(chromium: str, url: str, arena_size: tuple[float, float], lost_expected: bool,
         cap_s: float = RENDER_CAP_S) -> tuple[bytes, Seen, float]:
    """Open ``url`` and poll screenshots until every check passes twice in a row, each screenshot the
    same picture as the one before (the drawing has settled), or ``cap_s`` passes; returns the last
    screenshot, what it shows, and the seconds taken."""
    browser = Chromium(chromium)
    try:
        start = time.monotonic()
        browser.open(url)
        passed, png, seen, before = 0, b"", Seen(), None
        while time.monotonic() - start < cap_s and passed < 2:
            time.sleep(POLL_S)
            png = browser.screenshot()
            now = pixels(png)
            seen = inspect(now, arena_size, lost_expected)
            seen.checks["drawing settled"] = settled(before, now)
            before = now
            passed = passed + 1 if seen.ok else 0
        return png, seen, time.monotonic() - start
    finally:
        browser.close()


def renderer(chromium: str) -> str:
    """What drew the screenshot: Chromium's version and the rerun (web viewer) version."""
    import rerun

    try:
        found = subprocess.run([chromium, "--version"], capture_output=True, text=True, timeout=60)
        words = found.stdout.split()
    except (OSError, subprocess.TimeoutExpired):
        words = []
    version = next((w for w in words if w[:1].isdigit()), "unknown")
    return f"chromium {version}, rerun {rerun.__version__}"


def record(doc: dict, out: Path) -> Path:
    from swarmevo.config import config_from_dict
    from swarmevo.inline import run_inline

    run_inline(config_from_dict(doc), out, progress=False)
    return out


def shoot(run_dir: Path, chromium: str | None = None) -> tuple[bytes, Seen, float]:
    """Serve the recorded run ``run_dir`` and look at it (``look``), checked against its config.toml's
    arena size and loss: the screenshot, what it shows, the seconds taken."""
    chromium = chromium or find_chromium()
    if chromium is None:
        raise RuntimeError("no chromium on PATH")
    config = tomllib.loads((run_dir / "config.toml").read_text())
    world = config.get("world", {})
    size = (float(world.get("width", 1400.0)), float(world.get("height", 800.0)))
    lost_expected = config.get("comms", {}).get("loss", 0.0) > 0
    served = Served(run_dir)
    try:
        return look(chromium, served.url, size, lost_expected)
    finally:
        served.close()


def check(out: Path, doc: dict = CHECK_RUN, chromium: str | None = None) -> tuple[Seen, Path, float]:
    """Record ``doc`` under ``out``, serve it, look at it; the screenshot is saved as out/viewer.png."""
    png, seen, seconds = shoot(record(doc, out / "run"), chromium)
    shot = out / "viewer.png"
    shot.write_bytes(png)
    return seen, shot, seconds


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="directory for the run and the screenshot (default: a temporary)")
    p.add_argument("--run", type=Path, metavar="RUN_DIR",
                   help="look at this recorded run instead of recording the small check run")
    a = p.parse_args()
    chromium = find_chromium()
    if chromium is None:
        print("browser_check: no chromium on PATH (Debian: apt-get install chromium)", file=sys.stderr)
        return 2
    if a.run is not None and not (a.run / "recording.rrd").is_file():
        print(f"browser_check: --run {a.run}: no recording.rrd there", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        out = a.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        if a.run is not None:
            png, seen, seconds = shoot(a.run, chromium)
            shot = out / "viewer.png"
            shot.write_bytes(png)
        else:
            seen, shot, seconds = check(out, chromium=chromium)
        print(seen.report())
        print(f"renderer: {renderer(chromium)}")
        print(f"{shot} after {seconds:.0f} s: {'all checks pass' if seen.ok else 'CHECKS FAIL'}")
    return 0 if seen.ok else 1


if __name__ == "__main__":
    sys.exit(main())
