"""The shipped images (docs/img) are what `swarmevo images` makes today, and the picture comparison
behind that check can fail: a changed picture is rejected, a re-render with antialias noise is not."""

from __future__ import annotations

import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from swarmevo.analysis.offline import figures
from swarmevo.analysis.offline.pictures import Tolerance, compare, read

from swarmevo import experiment
from swarmevo import images as I
from tests import browser_check

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "docs" / "img"


# --- the comparison ------------------------------------------------------------------------

def series(rng: np.random.Generator, generations: int = 20) -> dict[str, list[np.ndarray]]:
    """Four methods of three runs each, F_s in 0..50 per generation."""
    return {m: [rng.uniform(0, 50, generations) for _ in range(3)]
            for m in ("best", "rank", "tournament", "random")}


def drawn(path: Path, data: dict[str, list[np.ndarray]]) -> np.ndarray:
    figures.fitness_curves(data, path, "Median $F_s$: foraging, 20 robots")
    return read(path)


@pytest.fixture(scope="module")
def figure(tmp_path_factory) -> tuple[Path, dict[str, list[np.ndarray]], np.ndarray]:
    data = series(np.random.default_rng(7))
    path = tmp_path_factory.mktemp("figure") / "a.png"
    return path, data, drawn(path, data)


def test_a_redraw_and_antialias_noise_match(figure, tmp_path: Path) -> None:
    path, data, shipped = figure
    assert compare(shipped, drawn(tmp_path / "b.png", data), I.FIGURE).share == 0.0
    # every value a little higher: the curves move by a fraction of a pixel, their antialiased
    # edges change (about 6 px per unit here)
    for offset in (0.03, 0.08):
        noisy = drawn(tmp_path / "noisy.png", {m: [r + offset for r in runs] for m, runs in data.items()})
        assert 0 < np.abs(noisy - shipped).max()
        assert compare(shipped, noisy, I.FIGURE).ok, offset
    # pixel noise below the threshold, and the whole picture one pixel to the right
    rng = np.random.default_rng(1)
    assert compare(shipped, np.clip(shipped + rng.uniform(-0.2, 0.2, shipped.shape), 0, 1), I.FIGURE).ok
    assert compare(shipped, np.pad(shipped, ((0, 0), (1, 0), (0, 0)), mode="edge")[:, :-1], I.FIGURE).ok


def test_a_moved_curve_or_a_missing_generation_is_rejected(figure, tmp_path: Path) -> None:
    path, data, shipped = figure
    moved = drawn(tmp_path / "moved.png", {m: [r + (3.0 if m == "rank" else 0.0) for r in runs]
                                            for m, runs in data.items()})
    shorter = drawn(tmp_path / "shorter.png", {m: [r[:-1] for r in runs] for m, runs in data.items()})
    point = {m: [r.copy() for r in runs] for m, runs in data.items()}
    for run in point["best"]:
        run[10] += 4.0
    one_point = drawn(tmp_path / "point.png", point)
    for picture, name in ((moved, "a curve moved by 3 units"), (shorter, "a generation missing"),
                          (one_point, "one generation's median 4 units higher")):
        difference = compare(shipped, picture, I.FIGURE)
        assert not difference.ok and difference.share > 2 * I.FIGURE.share, (name, difference)
    for picture in (moved, shorter):  # the tolerance across matplotlib versions still sees these
        assert not compare(shipped, picture, I.FIGURE_ACROSS).ok


def test_a_picture_of_another_size_is_rejected(figure, tmp_path: Path) -> None:
    path, data, shipped = figure
    difference = compare(shipped, shipped[:-1], I.FIGURE)
    assert not difference.ok and "size 770x461 px, not 770x462 px" in str(difference)


def test_screenshots_compare_on_block_means() -> None:
    """A screenshot-like picture: 40 discs (robots) on white. Moved by half a pixel it matches; with
    one disc moved it does not; a moment later (every disc moved a little) it does not match with the
    tolerance across renderers either."""
    rng = np.random.default_rng(3)
    centres = rng.uniform([20, 20], [380, 280], (40, 2))
    one = np.zeros((40, 2))
    one[0] = (10.0, 0.0)

    def scene(shift: float = 0.0, moved: np.ndarray | None = None) -> np.ndarray:
        y, x = np.mgrid[0:300, 0:400].astype(float)
        img = np.ones((300, 400, 3))
        for cx, cy in centres + (0.0 if moved is None else moved):
            inside = np.clip(8.5 - np.hypot(x - cx - shift, y - cy - shift), 0, 1)
            img -= inside[:, :, None] * np.array([0.8, 0.5, 0.1])
        return np.clip(img, 0, 1)

    shipped = scene()
    assert compare(shipped, scene(shift=0.5), I.VIEWER).ok
    assert compare(shipped, scene(shift=0.5), I.VIEWER_ACROSS).ok
    assert not compare(shipped, scene(moved=one), I.VIEWER).ok
    assert not compare(shipped, scene(moved=rng.normal(0, 6, (40, 2))), I.VIEWER_ACROSS).ok


def test_a_callers_rcparams_change_no_figure_and_are_restored(figure, tmp_path: Path) -> None:
    path, data, shipped = figure
    with matplotlib.rc_context({"lines.linewidth": 5.0, "font.size": 20.0, "axes.grid": True}):
        again = drawn(tmp_path / "styled.png", data)
        assert matplotlib.rcParams["lines.linewidth"] == 5.0
    assert np.array_equal(again, shipped)


def test_read_composites_alpha_over_white(tmp_path: Path) -> None:
    rgba = np.zeros((4, 5, 4))
    rgba[..., 0], rgba[..., 3] = 1.0, 0.5  # half-transparent red
    matplotlib.image.imsave(tmp_path / "x.png", rgba)
    assert np.allclose(read(tmp_path / "x.png"), [1.0, 0.5, 0.5], atol=1 / 255)


# --- the command, on a registry of its own --------------------------------------------------

@dataclass(frozen=True)
class Nothing:
    """Runs that take no time: a directory."""

    def command(self) -> str:
        return "nothing"

    def make(self, out: Path, workers: int) -> None:
        out.mkdir(parents=True, exist_ok=True)


@dataclass(frozen=True)
class Square:
    """A grey square on white at x, 'rendered' by some version of matplotlib."""

    x: int
    renderer: str = "matplotlib 1.2.3"
    tolerance: Tolerance = I.FIGURE
    across: Tolerance = I.FIGURE_ACROSS
    background = False

    def describe(self) -> str:
        return "a square"

    def start(self, runs: Path, path: Path) -> I.Drawn:
        img = np.ones((60, 80, 3))
        img[20:40, self.x:self.x + 20] = 0.3
        matplotlib.image.imsave(path, img)
        return I.Drawn(self.renderer)


def registry(x: int = 10, renderer: str = "matplotlib 1.2.3") -> tuple[I.Image, ...]:
    return (I.Image("square.png", "a square", Nothing(), Square(x, renderer)),)


def test_the_command_makes_then_checks_its_images(tmp_path: Path, capsys) -> None:
    out = tmp_path / "img"
    assert I.main(["--out", str(out)], registry()) == 0
    assert I.read_manifest(out) == {"square.png": "matplotlib 1.2.3"}
    assert I.main(["--out", str(out), "--check"], registry()) == 0
    assert "square.png: OK: 0.000% of pixels differ" in capsys.readouterr().out

    assert I.main(["--out", str(out), "--check"], registry(x=30)) == 1
    said = capsys.readouterr().out
    assert "square.png: MISMATCH:" in said and "(tolerance <= 0.020% of pixels" in said
    assert "regenerate with: swarmevo images --only square.png" in said

    # another renderer version that draws alike: the tolerance across renderers, named
    assert I.main(["--out", str(out), "--check"], registry(renderer="matplotlib 1.3.0")) == 0
    assert "shipped matplotlib 1.2.3: the tolerance across renderers" in capsys.readouterr().out
    assert I.main(["--out", str(out), "--check"], registry(renderer="matplotlib 1.2.9")) == 0
    assert "matplotlib 1.2 as shipped" in capsys.readouterr().out


def test_a_full_check_refuses_a_stray_or_missing_image(tmp_path: Path, capsys) -> None:
    out = tmp_path / "img"
    assert I.main(["--out", str(out)], registry()) == 0
    shutil.copyfile(out / "square.png", out / "old.png")
    assert I.main(["--out", str(out), "--check"], registry()) == 1
    assert "old.png: STRAY" in capsys.readouterr().out
    assert I.main(["--out", str(out), "--check", "--only", "square.png"], registry()) == 0
    (out / "old.png").unlink()
    (out / "square.png").unlink()
    assert I.main(["--out", str(out), "--check"], registry()) == 1
    assert "square.png: MISSING" in capsys.readouterr().out


def test_bad_arguments_are_one_line_and_exit_2(tmp_path: Path, capsys) -> None:
    assert I.main(["--only", "nope.png"], registry()) == 2
    assert capsys.readouterr().err.strip() == ("swarmevo images: --only nope.png: no such image; "
                                               "allowed: square.png")
    assert I.main(["--check", "--out", str(tmp_path / "none")], registry()) == 2
    assert "no such directory" in capsys.readouterr().err
    assert I.main(["--workers", "0"], registry()) == 2


def test_renderer_versions_compare_by_what_changes_drawing() -> None:
    assert I.rendering("matplotlib 3.11.2") == I.rendering("matplotlib 3.11.5") == "matplotlib 3.11"
    assert I.rendering("chromium 150.0.7871.100, rerun 0.41.0") == "chromium 150, rerun 0.41"


def test_one_runs_report_figure_is_an_image_of_one_entry(tmp_path: Path) -> None:
    """As the main job's fitness plot will be: Run() of its settings and the report's figure."""
    small = (("run.robots", 10), ("run.steps", 3000), ("run.record", False), ("world.width", 300.0),
             ("world.height", 300.0), ("robot.evaluation_ticks", 300), ("robot.evaluation_jitter", 50),
             ("robot.listening_ticks", 60))
    image = I.Image("fitness_run.png", "one run", I.Run(small), I.ReportFigure("fitness_foraging.png"))
    made = I.make_all([image], tmp_path, workers=1)["fitness_run.png"]
    assert isinstance(made, I.Made) and made.renderer.startswith("matplotlib ")
    assert read(made.path).shape == (462, 770, 3)
    with pytest.raises(I.ImageError, match=r"the report has no figure fitness_nowhere.png \(it has: "
                                           r"fitness_foraging.png, "):
        I.ReportFigure("fitness_nowhere.png").start(I.source_dir(tmp_path, image.runs), tmp_path / "x.png")


# --- the registry and the docs --------------------------------------------------------------

def test_every_shipped_image_is_made_by_an_entry_and_shown_with_its_caption() -> None:
    names = [image.name for image in I.IMAGES]
    assert len(set(names)) == len(names)
    assert I.strays(SHIPPED, I.IMAGES) == []
    assert set(I.read_manifest(SHIPPED)) == set(names)
    readme = (ROOT / "README.md").read_text()
    shown = dict((name, caption) for caption, name in re.findall(r"!\[([^\]]*)\]\(docs/img/([^)]+)\)",
                                                                  readme))
    assert shown == {image.name: image.caption for image in I.IMAGES}


def test_the_fitness_figure_shows_the_quick_presets_first_runs() -> None:
    """Its caption says so: the same runs (settings, seeds) as the quick preset's foraging runs."""
    (sweep,) = [image.runs for image in I.IMAGES if image.name == "fitness_foraging.png"]
    mine = experiment.plan(experiment.parser().parse_args([*sweep.args, "--out", "x"]))
    quick = experiment.plan(experiment.parser().parse_args(["--preset", "quick", "--out", "x"]))
    assert len(mine) == 12 and all(job in quick for job in mine)


# --- the shipped images against what the command makes now ---------------------------------

CHROMIUM = browser_check.find_chromium()


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> dict[str, I.Made | I.ImageError]:
    """Every image made now, at once (the viewer only where chromium is installed): the screenshot
    is taken while the sweep runs."""
    chosen = [image for image in I.IMAGES if CHROMIUM is not None or not isinstance(image.draw, I.Screenshot)]
    return I.make_all(chosen, tmp_path_factory.mktemp("images"), os.cpu_count() or 1)


@pytest.mark.parametrize("image", I.IMAGES, ids=lambda image: image.name)
def test_the_shipped_image_is_what_the_command_makes(image: I.Image, made) -> None:
    if image.name not in made:
        pytest.skip("no chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)")
    now = made[image.name]
    assert not isinstance(now, I.ImageError), f"{image.name} could not be made: {now}"
    difference, note = I.compare_shipped(image, SHIPPED, now, I.read_manifest(SHIPPED).get(image.name))
    assert difference.ok, (f"docs/img/{image.name}: {difference} ({note}); made now: {now.path}; "
                           f"regenerate with: {image.command()}")
