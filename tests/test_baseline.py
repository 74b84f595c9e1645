"""Each level of a sweep against a baseline's runs (analysis/offline/baseline.py), on hand-made
measures.csv files with known answers."""

import csv

import pytest
from swarmevo.analysis.offline.baseline import main


def write(path, key, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["task", "selection", *([key] if key else []), "run",
                                          "f_c", "f_b"])
        w.writeheader()
        w.writerows(rows)


def test_levels_against_the_baseline_runs_kept(tmp_path, capsys):
    """Baseline runs 0-3 have f_c 10-13 and run 4 has 1000 (left out by --runs 4); level 2's four
    runs all exceed them (A12 1, exact p 2/70), level 3's equal them (A12 0.5)."""
    base = [{"task": "foraging", "selection": "best", "run": f"foraging/best/run-00{i}",
             "f_c": 10 + i, "f_b": 10 + i} for i in range(5)]
    base[4]["f_c"] = 1000
    sweep = [{"task": "foraging", "selection": "best", "comms.x": level,
              "run": f"foraging/best/comms.x={level}/run-00{i}",
              "f_c": (20 + i) if level == 2 else (10 + i), "f_b": 10 + i}
             for level in (2, 3) for i in range(4)]
    write(tmp_path / "base.csv", None, base)
    write(tmp_path / "sweep.csv", "comms.x", sweep)
    out = tmp_path / "baseline.csv"
    assert main([str(tmp_path / "base.csv"), str(tmp_path / "sweep.csv"), "--key", "comms.x",
                 "--runs", "4", "--out", str(out)]) == 0
    with open(out) as f:
        rows = {(r["level"], r["measure"]): r for r in csv.DictReader(f)}
    assert set(rows) == {(lv, m) for lv in ("2", "3") for m in ("f_c", "f_b")}
    r = rows["2", "f_c"]
    assert (r["n_baseline"], r["n_level"], r["A12"], r["p_method"]) == ("4", "4", "1.0", "exact")
    assert float(r["p_value"]) == pytest.approx(2 / 70)
    assert float(r["median_baseline"]) == 11.5
    assert float(rows["3", "f_c"]["A12"]) == 0.5
    assert "| foraging | best | 2 | f_c | 11.5 | 21.5 | 1.870 | 1.00 | 0.0286 n.s. |" in (
        capsys.readouterr().out)


def test_a_key_the_sweep_lacks_is_named(tmp_path, capsys):
    write(tmp_path / "m.csv", None, [{"task": "foraging", "selection": "best",
                                      "run": "run-000", "f_c": 1, "f_b": 1}])
    assert main([str(tmp_path / "m.csv"), str(tmp_path / "m.csv"), "--key", "comms.x"]) == 2
    assert "--key: 'comms.x' is not a column" in capsys.readouterr().err
