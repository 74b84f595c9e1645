"""A selection method added in this file alone (docs/extending.md), run inline, in a small
experiment (whose worker processes import this module through run.plugins) and through analyze."""

import csv
import json

import numpy as np
from swarmevo.analysis.offline.report import analyze
from swarmevo.shared.selection import register

from swarmevo.config import config_from_dict
from swarmevo.experiment import main as experiment
from swarmevo.runner import run


@register("worst")
def select_worst(fitness: np.ndarray, rng: np.random.Generator) -> int:
    """The least fit entry (ties: the first): the opposite of selection pressure."""
    return int(np.argmin(fitness))


def test_a_method_registered_here_runs_inline(tmp_path):
    config = config_from_dict({"run": {"mode": "inline", "task": "navigation",
                                       "selection": "worst", "robots": 8,
                                       "steps": 6000, "plugins": __name__, "record": False},
                               "world": {"width": 300.0, "height": 300.0},
                               "robot": {"evaluation_ticks": 300, "evaluation_jitter": 50,
                                         "listening_ticks": 60}})
    summary = run(config, tmp_path / "one")
    assert summary["generations_complete"] >= 10
    with open(tmp_path / "one" / "generations.csv") as f:
        rows = list(csv.DictReader(f))
    # navigation fitness is a float: ties are rare, and the least fit entry ranks n-th of n
    chose = [(int(r["heard"]), int(r["chosen_rank"])) for r in rows if int(r["heard"]) > 1]
    assert len(chose) > 20 and all(rank <= n for n, rank in chose)
    assert sum(rank == n for n, rank in chose) >= 0.95 * len(chose)


def test_a_method_registered_here_runs_in_an_experiment_and_through_analyze(tmp_path):
    out = tmp_path / "sweep"
    argv = ["--plugin", __name__, "--tasks", "navigation", "--selections", "best,worst",
            "--runs", "3", "--steps", "4000", "--robots", "8", "--vary", "world.width=300",
            "--vary", "world.height=300", "--workers", "2", "--out", str(out)]
    assert experiment(argv) == 0
    run_000 = out / "navigation" / "worst" / "run.robots=8" / "world.width=300" / \
        "world.height=300" / "run-000"
    config = (run_000 / "config.toml").read_text()
    assert f'plugins = "{__name__}"' in config
    report = analyze(out)
    with open(report.parent / "pressure.csv") as f:
        pressure = {r["selection"]: r for r in csv.DictReader(f)}
    assert float(pressure["best"]["best_realised"]) == 1.0
    assert float(pressure["worst"]["rank_realised"]) > 0.8
    assert pressure["worst"]["best_promised"] == "nan"  # no rank law registered: no formula
    text = report.read_text()
    assert "best vs worst" in text
    assert json.loads((run_000 / "summary.json").read_text())["generations_complete"] >= 1
