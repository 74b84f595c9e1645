"""`swarmevo images [--out DIR] [--check] [--only NAME]`: every image the docs ship, made by one
command from runs it makes itself.

IMAGES is the registry of shipped images. An entry names the file, the README caption, the runs
it shows (a sweep of `swarmevo experiment`, or one run) and how it is drawn from them (a figure
of `swarmevo analyze`, or the recording in the rerun web viewer screenshotted in headless
Chromium). Every run is inline: bit for bit the same records from its seed on every machine, so
two makings of an image differ only in how they were rendered. Adding an image is one entry.

Without --check the images are made and written to --out (default docs/img, relative to the
working directory: run it in the checkout's root), with renderers.json, which records what drew
each one (matplotlib's version; Chromium's and rerun's). With --check they are made in a
temporary directory and compared with the shipped ones by their pixels
(analysis/offline/pictures.py), one line per image with the difference and the tolerance; the
tolerance is strict when the image is rendered by the same matplotlib minor version (Chromium
major and rerun minor version) as the shipped one, and looser otherwise, since another renderer
draws other glyphs and places edges differently (FIGURE_ACROSS, VIEWER_ACROSS). A full check
also refuses a PNG under --out that no entry makes.

Exit status: 0 made (or every image matches), 1 a mismatch or an image that could not be made,
2 bad arguments, 130 interrupted.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from swarmevo.analysis.offline.pictures import Difference, Tolerance, compare_files
from swarmevo.analysis.rundir import RunDirectory

ROOT = Path(__file__).resolve().parents[1]
"""The checkout this module is in (tests/browser_check.py is there; not in an installed wheel)."""
MANIFEST = "renderers.json"
"""Beside the images: what drew each one, by file name."""
RENDERING_DIGITS = {"matplotlib": 2, "chromium": 1, "rerun": 2}
"""Version components that change how a renderer draws (matplotlib ships its own FreeType and
text layout with each minor release); two renderers agreeing on these are the same."""

FIGURE = Tolerance(threshold=0.3, share=0.0002, reach=1)
"""A figure drawn by the same matplotlib minor version: at most 0.02 % of pixels (71 of a 770 x 462
figure) off by more than 0.3 after a shift of up to 1 px. Measured on the fitness figure: a redraw
is identical (Agg and matplotlib's own FreeType are deterministic); every curve moved by half a
pixel (other antialiasing) differs by 0.007 %; one median 2 F_s units higher at one generation by
0.046 %, a curve moved by 1 unit by 0.7 %, one generation less by 2.9 %."""
FIGURE_ACROSS = Tolerance(threshold=0.3, share=0.003, reach=3)
"""A figure drawn by another matplotlib minor version: 0.3 % beyond 3 px. matplotlib 3.11 ships
FreeType 2.14 and other hinting defaults, 3.9 and 3.10 FreeType 2.6: the glyphs differ and the
layout moves by 1-3 px (3.9 and 3.10 draw the same pixels; against 3.11, 0.05 %). A curve moved by
3 units differs by 1.0 %, one generation less by 2.1 %; one point changed (0.05 %) or a curve moved
by 1 unit (0.12 %) is below what this tolerance sees."""
VIEWER = Tolerance(threshold=0.3, share=0.001, reach=1, scale=2)
"""A screenshot by the same Chromium major and rerun minor version, on 2 x 2 block means: at most
0.1 % off by more than 0.3 beyond one block. Two screenshots of one run, on a loaded machine too:
0.000 % (the timeline's density marks differ by single pixels); the picture shifted by half a pixel
0.006 %, blurred by 1 px 0.09 %; the run's last recorded tick one record earlier (robots moved,
trails changed) 3.5 %."""
VIEWER_ACROSS = Tolerance(threshold=0.2, share=0.01, reach=1, scale=4)
"""A screenshot by another Chromium (Debian's changes every few weeks) or rerun, on 4 x 4 block
means: 1 %. Blurred by 1 px: 0.003 %; one record earlier: 4.5 %."""


class ImageError(RuntimeError):
    """An image could not be made; the message says which step failed and why."""


class Runs(Protocol):
    """What an image shows: runs made into a directory (Sweep, Run)."""

    def command(self) -> str:
        """The command that makes the same runs, for people."""

    def make(self, out: Path, workers: int) -> None:
        """Make the runs into `out` (runs already finished there are kept)."""


class Pending(Protocol):
    """A drawing under way."""

    def result(self) -> str:
        """Wait for the drawing; what rendered it. ImageError when it failed."""

    def stop(self) -> None:
        """Stop the drawing if it is still going (the command was interrupted)."""


class Drawing(Protocol):
    """How an image is drawn from its runs (ReportFigure, Screenshot), and how closely a redraw
    must match: `tolerance` for the same renderer, `across` for another one. A drawing in the
    `background` is a process of its own, which goes on while the next images' runs are made."""

    tolerance: Tolerance
    across: Tolerance
    background: bool

    def describe(self) -> str:
        """How it is drawn, for people."""

    def start(self, runs: Path, path: Path) -> Pending:
        """Start drawing the picture of the runs under `runs` into `path`."""


# --- the runs an image shows ---------------------------------------------------------------

@dataclass(frozen=True)
class Sweep:
    """The runs of `swarmevo experiment ARGS` (inline; each run's seed derived from its cell's name,
    swarmevo/experiment.py), without its report."""

    args: tuple[str, ...]

    def command(self) -> str:
        return f"swarmevo experiment {' '.join(self.args)} --out DIR"

    def make(self, out: Path, workers: int) -> None:
        from swarmevo import experiment

        args = experiment.parser().parse_args([*self.args, "--out", str(out), "--workers", str(workers)])
        outcome = experiment.sweep(experiment.pending(experiment.plan(args)), workers)
        if outcome.interrupted:
            raise KeyboardInterrupt
        if outcome.failed:
            path, error = outcome.failed[0]
            raise ImageError(f"{len(outcome.failed)} run(s) of `{self.command()}` failed, e.g. "
                             f"{path}: {error}")


@dataclass(frozen=True)
class Run:
    """One run of the defaults with these (dotted key, value) settings, inline: a lockstep
    distributed run of the same configuration has the same records, byte for byte."""

    settings: tuple[tuple[str, object], ...] = ()

    def command(self) -> str:
        sets = [f"--set {key}={value}" for key, value in self.settings]
        return " ".join(["swarmevo run --mode inline", *sets, "--out DIR"])

    def make(self, out: Path, workers: int) -> None:
        if RunDirectory(out).finished:
            return
        from swarmevo.config import resolve
        from swarmevo.runner import run

        if out.exists():
            shutil.rmtree(out)
        run(resolve(None, [], {**dict(self.settings), "run.mode": "inline"}), out, progress=False)


# --- how an image is drawn from its runs ---------------------------------------------------

@dataclass(frozen=True)
class Drawn:
    """A drawing done already, by `renderer`."""

    renderer: str

    def result(self) -> str:
        return self.renderer

    def stop(self) -> None:
        pass


@dataclass(frozen=True)
class ReportFigure:
    """A figure `swarmevo analyze` draws over the runs (its report's figures/NAME)."""

    figure: str
    tolerance: Tolerance = FIGURE
    across: Tolerance = FIGURE_ACROSS
    background = False

    def describe(self) -> str:
        return f"`swarmevo analyze DIR`: DIR/report/figures/{self.figure}"

    def start(self, runs: Path, path: Path) -> Drawn:
        """Analyse the runs and copy the figure to `path` (done when this returns)."""
        import matplotlib

        from swarmevo.analysis.offline.report import analyze

        figures = analyze(runs, runs / "report").parent / "figures"
        if not (figures / self.figure).is_file():
            made = ", ".join(sorted(p.name for p in figures.glob("*.png"))) or "none"
            raise ImageError(f"the report has no figure {self.figure} (it has: {made})")
        shutil.copyfile(figures / self.figure, path)
        return Drawn(f"matplotlib {matplotlib.__version__}")


@dataclass(frozen=True)
class Screenshot:
    """The run's recording in the rerun web viewer (`swarmevo view --web`), in headless Chromium with
    software WebGL, taken once the pixel checks of tests/browser_check.py pass and the picture has
    settled (needs a checkout and chromium). Chromium renders for half a minute or more, mostly on
    one core: it does so in the background."""

    tolerance: Tolerance = VIEWER
    across: Tolerance = VIEWER_ACROSS
    background = True

    def describe(self) -> str:
        return "`python -m tests.browser_check --run DIR`: the viewer in headless Chromium"

    def start(self, runs: Path, path: Path) -> Shot:
        if not (ROOT / "tests" / "browser_check.py").is_file():
            raise ImageError(f"the screenshot needs a checkout of swarmevo (no tests/browser_check.py "
                             f"under {ROOT})")
        return Shot(runs, path)


class Shot:
    """A screenshot taken by tests/browser_check.py in a process (and session) of its own: Ctrl-C
    reaches it once, from stop(), so that it can close its browser and server."""

    def __init__(self, runs: Path, path: Path) -> None:
        self.path = path
        self.tmp = Path(tempfile.mkdtemp(prefix="swarmevo-shot-"))
        with (self.tmp / "log.txt").open("w") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "tests.browser_check", "--run", str(runs.resolve()),
                 "--out", str(self.tmp)], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True)

    def result(self) -> str:
        try:
            code = self.proc.wait()
            lines = (self.tmp / "log.txt").read_text().strip().splitlines()
            if code != 0:
                raise ImageError("tests/browser_check.py: " + " / ".join(
                    line for line in lines[-10:] if not line.startswith("ok ")))
            shutil.copyfile(self.tmp / "viewer.png", self.path)
            return next((line.split(": ", 1)[1] for line in lines if line.startswith("renderer: ")),
                        "unknown")
        finally:
            shutil.rmtree(self.tmp, ignore_errors=True)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.tmp, ignore_errors=True)


# --- the registry --------------------------------------------------------------------------

@dataclass(frozen=True)
class Image:
    """One shipped image: its file name, its caption in the README, its runs and how it is drawn."""

    name: str
    caption: str
    runs: Runs
    draw: Drawing

    def command(self) -> str:
        """The command that remakes this image in the docs."""
        return f"swarmevo images --only {self.name}"


IMAGES: tuple[Image, ...] = (
    Image("fitness_foraging.png",
          "Median F_s per generation of the four selection methods, 3 foraging runs each (the quick "
          "preset's first 3 of 5), 20 robots, 50,000 steps",
          Sweep(("--preset", "quick", "--tasks", "foraging", "--runs", "3")),
          ReportFigure("fitness_foraging.png")),
    Image("viewer.png",
          "The rerun web viewer on a 60,000-step foraging run with loss 0.25",
          Run((("run.steps", 60_000), ("run.seed", 1), ("comms.loss", 0.25))),
          Screenshot()),
    # the main job: `swarmevo run` on defaults is distributed; a lockstep distributed run has the
    # inline run's records, byte for byte, so its figure is drawn from the inline run
    Image("fitness_main.png",
          "F_s per generation of the main job, swarmevo run on defaults (50 robots, foraging, "
          "Best, 22,000 ticks)",
          Run(), ReportFigure("fitness_foraging.png")),
)


# --- making and checking -------------------------------------------------------------------

def source_dir(work: Path, runs: Runs) -> Path:
    """Where the runs of one source are made under `work`: images that show the same runs share
    them."""
    key = hashlib.blake2b(repr(runs).encode(), digest_size=6).hexdigest()
    return work / f"{type(runs).__name__.lower()}-{key}"


@dataclass(frozen=True)
class Made:
    """One image made: where, by what renderer, and after how many seconds from the start of its
    runs (which may have been made for an image before it)."""

    path: Path
    renderer: str
    seconds: float


def make_all(images: Sequence[Image], work: Path, workers: int) -> dict[str, Made | ImageError]:
    """Make each image's runs (unless made already under `work`) and draw it into work/images/.
    Drawings in the background are started first and go on while the other images are made: on
    2 cores Chromium rendering the viewer and a sweep's runs share the machine. Returns what
    became of each image, by name; an interruption stops every drawing still going."""
    order = sorted(images, key=lambda image: not image.draw.background)
    (work / "images").mkdir(parents=True, exist_ok=True)
    done: dict[str, Made | ImageError] = {}
    pending: list[tuple[Image, Pending, float]] = []
    try:
        for image in order:
            start = time.monotonic()
            try:
                runs = source_dir(work, image.runs)
                image.runs.make(runs, workers)
                pending.append((image, image.draw.start(runs, work / "images" / image.name), start))
            except ImageError as error:
                done[image.name] = error
        for image, drawing, start in pending:
            try:
                done[image.name] = Made(work / "images" / image.name, drawing.result(),
                                        time.monotonic() - start)
            except ImageError as error:
                done[image.name] = error
    finally:
        for _, drawing, _ in pending:
            drawing.stop()
    return {image.name: done[image.name] for image in images}


def rendering(renderer: str) -> str:
    """The part of a renderer's description that changes how it draws (RENDERING_DIGITS)."""
    parts = []
    for item in renderer.split(","):
        name, _, version = item.strip().partition(" ")
        digits = RENDERING_DIGITS.get(name.lower())
        parts.append(f"{name} {'.'.join(version.split('.')[:digits])}" if digits else item.strip())
    return ", ".join(parts)


def read_manifest(directory: Path) -> dict[str, str]:
    """renderers.json under `directory` (empty when there is none)."""
    path = directory / MANIFEST
    return json.loads(path.read_text()) if path.is_file() else {}


def write_manifest(directory: Path, renderers: dict[str, str]) -> None:
    (directory / MANIFEST).write_text(json.dumps(dict(sorted(renderers.items())), indent=2) + "\n")


def compare_shipped(image: Image, shipped: Path, made: Made, shipped_renderer: str | None
                    ) -> tuple[Difference, str]:
    """The shipped image against the one made now, with the tolerance for their renderers, and a
    note saying which tolerance and why."""
    same = shipped_renderer is not None and rendering(shipped_renderer) == rendering(made.renderer)
    if same:
        tolerance, note = image.draw.tolerance, f"{rendering(made.renderer)} as shipped"
    elif shipped_renderer is None:
        tolerance, note = image.draw.tolerance, f"{made.renderer}; shipped: renderer not recorded"
    else:
        tolerance, note = image.draw.across, (f"{made.renderer}, shipped {shipped_renderer}: the "
                                              "tolerance across renderers")
    return compare_files(shipped / image.name, made.path, tolerance), note


def strays(directory: Path, registry: Sequence[Image]) -> list[str]:
    """PNG files under `directory` that no entry of the registry makes."""
    names = {image.name for image in registry}
    return sorted(p.name for p in directory.glob("*.png") if p.name not in names)


def parser(registry: Sequence[Image]) -> argparse.ArgumentParser:
    """The `swarmevo images` arguments; a bad one is one line on stderr and exit status 2."""
    from swarmevo.experiment import _Parser

    names = ", ".join(image.name for image in registry)
    p = _Parser(prog="swarmevo images",
                description="Make the images the docs ship (docs/img) from runs it makes itself, "
                            "or --check the shipped ones against what it makes now.")
    p.add_argument("--out", type=Path, default=Path("docs/img"), metavar="DIR",
                   help="where the shipped images are (default docs/img)")
    p.add_argument("--check", action="store_true",
                   help="make the images in a temporary directory and compare them with those "
                        "under --out; exit 1 on a mismatch")
    p.add_argument("--only", action="append", default=[], metavar="NAME",
                   help=f"only this image (repeatable): {names}")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="runs in parallel (default: the number of cores)")
    p.add_argument("--list", action="store_true", help="list the images, their runs and drawing")
    return p


def main(argv: list[str], registry: Sequence[Image] = IMAGES) -> int:
    """Parse, then make (or check) the chosen images; see the module docstring for the exit status."""
    args = parser(registry).parse_args(argv)
    by_name = {image.name: image for image in registry}
    unknown = [name for name in args.only if name not in by_name]
    if unknown:
        print(f"swarmevo images: --only {unknown[0]}: no such image; allowed: "
              f"{', '.join(by_name)}", file=sys.stderr)
        return 2
    if args.workers < 1:
        print(f"swarmevo images: --workers {args.workers}: allowed: an integer >= 1", file=sys.stderr)
        return 2
    chosen = [by_name[name] for name in dict.fromkeys(args.only)] or list(registry)
    if args.list:
        for image in chosen:
            print(f"{image.name}: {image.caption}\n  runs: {image.runs.command()}\n"
                  f"  drawn: {image.draw.describe()}")
        return 0
    if args.check and not args.out.is_dir():
        print(f"swarmevo images: --out {args.out}: no such directory (run in the checkout's root, "
              "or name the directory of the shipped images)", file=sys.stderr)
        return 2
    if args.out.exists() and not args.out.is_dir():
        print(f"swarmevo images: --out {args.out}: not a directory", file=sys.stderr)
        return 2
    from swarmevo.experiment import _terminate_as_interrupt  # SIGTERM stops it as Ctrl-C does

    start = time.monotonic()
    try:
        with _terminate_as_interrupt(), tempfile.TemporaryDirectory(prefix="swarmevo-images-") as tmp:
            if args.check:
                failed = _check(chosen, args.out, Path(tmp), args.workers,
                                strays(args.out, registry) if not args.only else [])
            else:
                failed = _make(chosen, args.out, Path(tmp), args.workers)
    except KeyboardInterrupt:
        print("swarmevo images: interrupted", file=sys.stderr)
        return 130
    took = f"{time.monotonic() - start:.0f} s"
    if failed and args.check:
        print(f"{args.out} does not hold what the command makes: {', '.join(failed)} ({took})")
    elif failed:
        print(f"swarmevo images: not made: {', '.join(failed)} ({took})", file=sys.stderr)
    else:
        print(f"{len(chosen)} image(s) {'match' if args.check else 'made in'} {args.out} ({took})")
    return 1 if failed else 0


def _make(chosen: Sequence[Image], out: Path, work: Path, workers: int) -> list[str]:
    """Make the images into `out` and record their renderers; the names of those not made."""
    out.mkdir(parents=True, exist_ok=True)
    renderers = read_manifest(out)
    failed = []
    for name, made in make_all(chosen, work, workers).items():
        if isinstance(made, ImageError):
            print(f"{name}: NOT MADE: {made}", file=sys.stderr)
            failed.append(name)
            continue
        shutil.copyfile(made.path, out / name)
        renderers[name] = made.renderer
        print(f"{out / name}: made in {made.seconds:.0f} s ({made.renderer})")
    write_manifest(out, renderers)
    return failed


def _check(chosen: Sequence[Image], out: Path, work: Path, workers: int, stray: list[str]
           ) -> list[str]:
    """Compare the images made now with those under `out`, one line each; the names of those that
    do not match (or are stray, missing, or could not be made)."""
    renderers = read_manifest(out)
    failed = []
    for name in stray:
        print(f"{name}: STRAY: shipped under {out}, but no entry of swarmevo/images.py makes it")
        failed.append(name)
    present = []
    for image in chosen:
        if (out / image.name).is_file():
            present.append(image)
        else:
            print(f"{image.name}: MISSING under {out}; make it with: {image.command()}")
            failed.append(image.name)
    made_now = make_all(present, work, workers)
    for image in present:
        made = made_now[image.name]
        if isinstance(made, ImageError):
            print(f"{image.name}: NOT MADE: {made}")
            failed.append(image.name)
            continue
        difference, note = compare_shipped(image, out, made, renderers.get(image.name))
        verdict = "OK" if difference.ok else "MISMATCH"
        fix = "" if difference.ok else f"; regenerate with: {image.command()}"
        print(f"{image.name}: {verdict}: {difference} ({note}; made in {made.seconds:.0f} s){fix}")
        if not difference.ok:
            failed.append(image.name)
    return failed
