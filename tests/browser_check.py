"""The recording as a person sees it: a run served by ``swarmevo view --web``, opened in headless
Chromium, screenshotted, and checked on its pixels (``tests/screen_checks.py``).

    python -m tests.browser_check --out shots/          # the small check runs (as tests/test_browser.py)
    python -m tests.browser_check --run RUN_DIR --out shots/
        # a run recorded already, e.g. the README's (`swarmevo images` makes docs/img/viewer.png so)

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: JSON
messages ending in a NUL byte on file descriptors 3 and 4), with the standard library only. Its
WebGL is software-rendered (SwiftShader), so the viewer takes tens of seconds to draw: the
screenshots are polled until every check passes twice in a row, the picture unchanged since the
screenshot before (the whole recording is in: on a loaded machine the viewer can still be taking in the
recording when everything is drawn), or a cap passes.

What is checked, against what the recording holds at the tick the viewer opens at: the screenshot
(``screen_checks.inspect``: the arena right way up, the robots in place at their radius touching but not
covering the wall, arrows under the robots with heads, lost arrows, F_s bars by generation from 0, the
task's legend); the viewer's own state, read in the page (paused, at the busiest tick); and, with
``gestures``, that scroll pans, Ctrl+scroll zooms and Ctrl+K "Reset to default blueprint" brings a lost
arena back, as the "how to read" note says.
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from swarmevo.analysis.live import rrd_writer as R  # noqa: E402
from swarmevo.analysis.offline import rrd_reader as rrd  # noqa: E402
from swarmevo.analysis.offline.pictures import differing  # noqa: E402
from swarmevo.comms.session import free_port  # noqa: E402

from swarmevo import viewer_page  # noqa: E402
from tests.screen_checks import Arena, Expected, Seen, find_arena, inspect  # noqa: E402

CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--ignore-gpu-blocklist", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--hide-scrollbars")
SIZE = (1600, 900)
RENDER_CAP_S = 240.0
"""Longest wait for the software-rendered viewer (it takes 35-45 s on an idle 2-core machine)."""
POLL_S = 2.0
SETTLED_SHARE = 0.0001
"""Two screenshots POLL_S apart show the same picture when at most this share of pixels differs by more
than 0.1 in a channel (analysis.offline.pictures.differing, no shift allowed)."""
GESTURE_CAP_S = 30.0
"""Longest wait for the view to answer one gesture."""

CHECK_RUN = {  # a small, dense swarm with loss: transfers (and losses) in every recorded window
    "run": {"mode": "inline", "robots": 20, "steps": 3000, "seed": 3, "record_every": 25},
    "world": {"width": 600.0, "height": 400.0, "food": 40},
    "robot": {"evaluation_ticks": 300, "evaluation_jitter": 50, "listening_ticks": 100},
    "comms": {"loss": 0.25},
}
NAV_RUN = {  # the same swarm on the navigation task: no food, in the arena or in the legend
    "run": {"mode": "inline", "task": "navigation", "robots": 20, "steps": 1500, "seed": 3,
            "record_every": 25},
    "world": {"width": 600.0, "height": 400.0},
    "robot": {"evaluation_ticks": 300, "evaluation_jitter": 50, "listening_ticks": 100},
    "comms": {"loss": 0.25},
}
RUNS = ((CHECK_RUN, "viewer.png", True), (NAV_RUN, "viewer-navigation.png", False))
"""What the browser check looks at: the run, its screenshot's name, and whether to try the gestures."""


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

    def evaluate(self, expression: str) -> object:
        """The value of a JavaScript expression in the page."""
        return self.call("Runtime.evaluate", session=True, expression=expression,
                         returnByValue=True)["result"].get("value")

    def mouse(self, kind: str, x: int, y: int, **params: object) -> None:
        self.call("Input.dispatchMouseEvent", session=True, type=kind, x=x, y=y, **params)

    def wheel(self, x: int, y: int, dy: int, ctrl: bool = False) -> None:
        """Scroll by ``dy`` pixels (down if positive) at (x, y), holding Ctrl if asked."""
        self.mouse("mouseWheel", x, y, deltaX=0, deltaY=dy, modifiers=2 if ctrl else 0)

    def command(self, name: str) -> None:
        """Run a command of rerun's command palette: Ctrl+K, its name, Enter."""
        self.key("k", "KeyK", 75, "k", ctrl=True)
        time.sleep(2.0)  # the software-rendered viewer draws a frame in 0.5-2 s
        for character in name:
            self.call("Input.insertText", session=True, text=character)
            time.sleep(0.03)
        time.sleep(2.0)
        self.key("Enter", "Enter", 13, "\r")

    def key(self, key: str, code: str, virtual: int, text: str, ctrl: bool = False) -> None:
        """Press and release one key."""
        for kind in ("keyDown", "keyUp"):
            self.call("Input.dispatchKeyEvent", session=True, type=kind, key=key, code=code,
                      windowsVirtualKeyCode=virtual, modifiers=2 if ctrl else 0,
                      **({"text": text} if kind == "keyDown" else {}))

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


def expected(run_dir: Path) -> Expected:
    """What the run's recording holds at its busiest tick, where ``swarmevo view`` opens it."""
    config = tomllib.loads((run_dir / "config.toml").read_text())
    world, recording = config["world"], run_dir / "recording.rrd"
    tick = rrd.busiest_tick(recording)
    rec = rrd.read(recording)
    ticks, positions = rec.robot_positions()
    at = int(np.searchsorted(ticks, tick if tick is not None else ticks[0]))
    lost_ticks, lost = rec.points(R.LOST, "Arrows2D:vectors")
    latest = int(np.searchsorted(lost_ticks, ticks[at], side="right")) - 1
    return Expected(arena=(float(world["width"]), float(world["height"])), robots=positions[at],
                    radius=float(world["robot_radius"]), lost=latest >= 0 and len(lost[latest]) > 0,
                    food=config["run"]["task"] == "foraging", fitness=rec.bars(R.SWARM_BARS)[1], tick=tick)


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


def viewer_state(browser: Chromium) -> list[tuple[str, int, int]]:
    """(timeline, time, play state) of each recording, as the viewer in the page says
    (``window._handle.viewer_state()``, rerun's viewer-control GetState)."""
    state = browser.evaluate("window._handle ? Array.from(window._handle.viewer_state()) : []")
    return viewer_page.cursors(bytes(state))


def check_state(browser: Chromium, exp: Expected) -> tuple[bool, str]:
    """The viewer opened paused at the busiest tick (what pixels cannot show: paused)."""
    cursors = viewer_state(browser)
    want = (R.TICK, exp.tick if exp.tick is not None else 0, viewer_page.PAUSED)
    return cursors == [want], f"cursor, play state {cursors} (want {[want]}: paused at the busiest tick)"


def settle(browser: Chromium, until: Callable[[Arena | None], bool], cap_s: float = GESTURE_CAP_S,
           ) -> Arena | None:
    """Screenshots until ``until`` holds for the arena found on one, or ``cap_s`` passes; the last arena."""
    end, arena = time.monotonic() + cap_s, None
    while time.monotonic() < end:
        time.sleep(1.0)
        arena = find_arena(pixels(browser.screenshot()))
        if until(arena):
            break
    return arena


def width(arena: Arena | None) -> int | None:
    return None if arena is None else arena.inner[2] - arena.inner[0]


def gestures(browser: Chromium, home: Arena) -> dict[str, tuple[bool, str]]:
    """What the "how to read" note says of moving about, done on the arena view: scroll pans, Ctrl+scroll
    zooms, and once a big scroll has lost the arena, Ctrl+K "Reset to default blueprint" brings it back."""
    left, top, right, bottom = home.inner
    x, y, wide = (left + right) // 2, (top + bottom) // 2, width(home)
    browser.mouse("mouseMoved", x, y)
    browser.wheel(x, y, 50)  # the whole arena stays on screen
    panned = settle(browser, lambda a: a is not None and a.inner != home.inner)
    pans = panned is not None and panned.inner != home.inner and abs(width(panned) / wide - 1) < 0.02

    def zoomed(a: Arena | None) -> bool:  # by a tenth at least
        return a is not None and abs(width(a) / wide - 1) > 0.1

    def at_home(a: Arena | None) -> bool:
        return a is not None and np.abs(np.subtract(a.inner, home.inner)).max() <= 3

    browser.wheel(x, y, 60, ctrl=True)  # out
    zoom = settle(browser, zoomed)
    browser.wheel(x, y, 6000)
    lost = settle(browser, lambda a: a is None)
    for _ in range(2):  # once more if the palette missed a key
        browser.command("Reset to default blueprint")
        back = settle(browser, at_home, GESTURE_CAP_S / 2)
        if at_home(back):
            break
    home_again = at_home(back)
    return {
        "scroll pans": (pans, f"arena at {None if panned is None else panned.inner}, from {home.inner}"),
        "Ctrl+scroll zooms": (zoomed(zoom), f"arena {width(zoom)} px wide, from {wide}"),
        "Ctrl+K, Reset to default blueprint, brings a lost arena back": (
            lost is None and home_again,
            f"lost: {lost is None}; after the reset at {None if back is None else back.inner},"
            f" from {home.inner}"),
    }


def settled(before: np.ndarray | None, now: np.ndarray) -> tuple[bool, str]:
    """Whether a screenshot shows the same picture as the one POLL_S before it, and how much changed."""
    if before is None or before.shape != now.shape:
        return False, "no screenshot before this one"
    share = float(differing(before / 255.0, now / 255.0, 0.1, 0).mean())
    return share <= SETTLED_SHARE, f"{share:.3%} of pixels changed in {POLL_S:g} s"


def look(chromium: str, url: str, exp: Expected, cap_s: float = RENDER_CAP_S,
         moves: bool = False) -> tuple[bytes, Seen, float]:
    """Open ``url`` and poll screenshots until every check passes twice in a row, each screenshot the
    same picture as the one before (the drawing has settled), or ``cap_s`` passes; then check the
    viewer's state and, with ``moves``, the gestures. Returns the settled screenshot, what it and the
    viewer show, and the seconds taken."""
    browser = Chromium(chromium)
    try:
        start = time.monotonic()
        browser.open(url)
        passed, png, seen, before = 0, b"", Seen(), None
        while time.monotonic() - start < cap_s and passed < 2:
            time.sleep(POLL_S)
            png = browser.screenshot()
            now = pixels(png)
            seen = inspect(now, exp)
            seen.checks["drawing settled"] = settled(before, now)
            before = now
            passed = passed + 1 if seen.ok else 0
        seen.checks["opens paused at the busiest tick (viewer state)"] = check_state(browser, exp)
        if moves and seen.arena is not None:
            seen.checks.update(gestures(browser, seen.arena))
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


def shoot(run_dir: Path, chromium: str | None = None, moves: bool = False) -> tuple[bytes, Seen, float]:
    """Serve the recorded run ``run_dir`` and look at it (``look``), checked against what its recording
    holds at the busiest tick (``expected``: arena size and robot radius from its config.toml), with
    ``moves`` the gestures too: the screenshot, what it and the viewer show, the seconds taken."""
    chromium = chromium or find_chromium()
    if chromium is None:
        raise RuntimeError("no chromium on PATH")
    served = Served(run_dir)
    try:
        return look(chromium, served.url, expected(run_dir), moves=moves)
    finally:
        served.close()


def check(out: Path, doc: dict = CHECK_RUN, chromium: str | None = None, name: str = "viewer.png",
          moves: bool = True) -> tuple[Seen, Path, float]:
    """Record ``doc`` under out/<name stem>, serve it, look at it (with ``moves``, the gestures too); the
    screenshot is saved as out/name."""
    png, seen, seconds = shoot(record(doc, out / Path(name).stem), chromium, moves)
    shot = out / name
    shot.write_bytes(png)
    return seen, shot, seconds


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="directory for the runs and screenshots (default: a temporary)")
    p.add_argument("--run", type=Path, metavar="RUN_DIR",
                   help="look at this recorded run (screenshot out/viewer.png, no gestures) instead of "
                        "recording the small check runs")
    a = p.parse_args()
    chromium = find_chromium()
    if chromium is None:
        print("browser_check: no chromium on PATH (Debian: apt-get install chromium)", file=sys.stderr)
        return 2
    if a.run is not None and not (a.run / "recording.rrd").is_file():
        print(f"browser_check: --run {a.run}: no recording.rrd there", file=sys.stderr)
        return 2
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        out = a.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)

        def looked() -> Iterator[tuple[Seen, Path, float]]:
            if a.run is None:
                for doc, name, moves in RUNS:
                    yield check(out, doc, chromium, name=name, moves=moves)
                return
            png, seen, seconds = shoot(a.run, chromium)
            shot = out / "viewer.png"
            shot.write_bytes(png)
            yield seen, shot, seconds

        for seen, shot, seconds in looked():
            print(seen.report())
            print(f"{shot} after {seconds:.0f} s: {'all checks pass' if seen.ok else 'CHECKS FAIL'}")
            ok = ok and seen.ok
        print(f"renderer: {renderer(chromium)}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
