"""Gene drift sampling (swarmevo.drift): its rows and its file."""

import csv

from swarmevo.drift import COLUMNS, main, sample


def test_before_any_mutation_genes_are_the_initial_uniform_draw():
    rows = sample("navigation", "random", steps=200, every=100)
    assert [r[3] for r in rows] == [100, 200]
    for task, method, _seed, _step, mean_abs, max_abs, saturated in rows:
        assert (task, method) == ("navigation", "random")
        assert 0.4 < mean_abs < 0.6  # U[-1, 1]: E|gene| = 0.5; no generation has ended yet
        assert max_abs <= 1.0
        assert 0.0 <= saturated <= 1.0


def test_main_writes_one_row_per_sample(tmp_path):
    out = tmp_path / "drift.csv"
    assert main(["--tasks", "foraging", "--selections", "best", "--steps", "100",
                 "--every", "50", "--workers", "1", "--out", str(out)]) == 0
    with open(out) as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == COLUMNS
    assert [r[3] for r in rows[1:]] == ["50", "100"]


def test_bad_every_exits_2(tmp_path, capsys):
    assert main(["--steps", "10", "--every", "20", "--out", str(tmp_path / "x.csv")]) == 2
    assert "--every" in capsys.readouterr().err


def test_an_unknown_task_exits_2_naming_the_key(tmp_path, capsys):
    assert main(["--tasks", "swimming", "--out", str(tmp_path / "x.csv")]) == 2
    assert "run.task" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()
