"""The analysis on hand-made run directories with known answers: conditions, one horizon per
condition, targets per condition, realised selection pressure; and sharded sweeps."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from swarmevo.analysis.offline.report import analyze
from swarmevo.analysis.rundir import GENERATION_COLUMNS

from swarmevo.config import config_from_dict
from swarmevo.experiment import main as experiment


def make_run(root: Path, name: str, series, selection="best", loss=0.0, seed=0, extra=None,
             rows=()):
    """A finished run directory: config.toml, summary.json with F_s, generations.csv rows."""
    out = root / name
    out.mkdir(parents=True)
    settings = {"run": {"mode": "inline", "task": "foraging", "selection": selection,
                        "robots": 4, "steps": 1000, "seed": seed}, "comms": {"loss": loss}}
    for key, value in (extra or {}).items():
        section, _, k = key.partition(".")
        settings.setdefault(section, {})[k] = value
    (out / "config.toml").write_text(config_from_dict(settings).to_toml())
    (out / "summary.json").write_text(json.dumps({"swarm_fitness": list(map(float, series))}))
    header = GENERATION_COLUMNS[:8]  # the columns these tests give; no lineage records
    lines = [",".join(header)] + [",".join(map(str, r)) for r in rows]
    (out / "generations.csv").write_text("\n".join(lines) + "\n")
    return out


def read(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def test_each_condition_has_one_horizon_and_its_own_target(tmp_path):
    root = tmp_path / "sweep"
    # loss 0: G = 12 and 10 -> horizon 10; the best run's peak 20 lies beyond it
    make_run(root, "a", [0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 20, 20], "best", seed=1)
    make_run(root, "b", [0, 1, 1, 1, 1, 2, 2, 2, 2, 2], "rank", seed=2)
    # loss 0.5: its own target (80 % of 100), never pooled with loss 0
    make_run(root, "c", [0, 50, 100, 100, 100], "best", loss=0.5, seed=3)
    make_run(root, "d", [0, 10, 20, 30, 40, 90], "rank", loss=0.5, seed=4)
    # a varied key makes its own condition too
    make_run(root, "e", [5, 5, 5], "best", extra={"comms.range": 40.0}, seed=5)
    make_run(root, "f", [1, 2, 3], "rank", extra={"comms.range": 40.0}, seed=6)
    report = analyze(root)
    rows = {r["run"]: r for r in read(report.parent / "measures.csv")}
    assert set(rows["a"]) >= {"comms.range", "horizon", "f_t"}
    assert [rows[k]["horizon"] for k in "abcdef"] == ["10", "10", "5", "5", "3", "3"]
    assert float(rows["a"]["f_t"]) == float(rows["b"]["f_t"]) == pytest.approx(8.0)
    assert float(rows["c"]["f_t"]) == float(rows["d"]["f_t"]) == pytest.approx(80.0)
    assert float(rows["e"]["f_t"]) == pytest.approx(4.0)
    # measured on the cut series: a reaches 8 at g = 8; b never, so g_f = G - 1 = 9
    assert (rows["a"]["g_f"], rows["b"]["g_f"], rows["d"]["g_f"]) == ("8", "9", "4")
    assert float(rows["a"]["f_a"]) == pytest.approx(2.0)  # only F_s(9) = 10 above 8
    assert float(rows["a"]["f_c"]) == pytest.approx(10.0)  # window of G = 10 starts at 9
    text = report.read_text()
    assert "cut to the horizon G = 10" in text and "cut to the horizon G = 5" in text
    tests = read(report.parent / "tests.csv")
    assert len(tests) == 3 * 4  # one pair, four measures, three conditions
    assert {"A12", "p_method", "p_holm"} <= set(tests[0])


def test_a_configured_horizon_leaves_out_shorter_runs(tmp_path):
    root = tmp_path / "sweep"
    make_run(root, "long", range(12), "best", seed=1)
    make_run(root, "short", range(10), "rank", seed=2)
    make_run(root, "other", range(12), "rank", seed=3)
    report = analyze(root, horizon=11)
    rows = read(report.parent / "measures.csv")
    assert sorted(r["run"] for r in rows) == ["long", "other"]
    assert {r["horizon"] for r in rows} == {"11"}
    assert float(rows[0]["f_t"]) == pytest.approx(0.8 * 10)
    assert "`short`: 10 generations, fewer than the horizon 11" in report.read_text()


def test_realised_pressure_from_the_records(tmp_path):
    root = tmp_path / "sweep"
    # robot, generation, start, end, fitness, parent, heard, chosen_rank
    rows = [(0, 0, 0, 9, 1.0, 0, 1, 1),   # alone: n = 1, left out of the shares
            (1, 0, 0, 9, 1.0, 2, 3, 1),   # chose a fittest of 3, not its own
            (2, 0, 0, 9, 1.0, 2, 2, 2),   # kept its own, the worse of 2
            (3, 0, 0, 9, 1.0, 0, 4, 3)]   # the third of 4
    make_run(root, "r", [1.0], "rank", rows=rows)
    make_run(root, "b", [2.0], "best", rows=[(0, 0, 0, 9, 1.0, 1, 2, 1)], seed=1)
    report = analyze(root)
    press = {r["selection"]: r for r in read(report.parent / "pressure.csv")}
    r = press["rank"]
    assert (r["selections"], float(r["n1_share"])) == ("4", 0.25)
    assert float(r["best_realised"]) == pytest.approx(1 / 3)
    assert float(r["rank_realised"]) == pytest.approx((0 + 1 + 2 / 3) / 3)
    assert float(r["own_kept"]) == pytest.approx(1 / 3)
    assert float(r["own_chance"]) == pytest.approx((1 / 3 + 1 / 2 + 1 / 4) / 3)
    # the formula at the sizes that occurred: rank's P(best) = 2 / (n + 1), E[rank] = 1/3
    assert float(r["best_promised"]) == pytest.approx((2 / 4 + 2 / 3 + 2 / 5) / 3)
    assert float(r["rank_promised"]) == pytest.approx(1 / 3)
    assert (float(press["best"]["best_promised"]), float(press["best"]["best_realised"])) == (1, 1)
    assert (report.parent / "figures" / "pressure_foraging.png").is_file()


def test_sharded_sweep_gives_the_unsharded_report(tmp_path):
    common = ["--tasks", "foraging", "--selections", "best,random", "--runs", "3", "--steps",
              "3000", "--robots", "5", "--workers", "2"]
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert experiment([*common, "--out", str(whole)]) == 0
    for i in (1, 2, 3, 4):
        assert experiment([*common, "--out", str(parts), "--shard", f"{i}/4"]) == 0
    analyze(parts)
    for name in ("measures.csv", "tests.csv", "pressure.csv"):
        assert (parts / "report" / name).read_text() == (whole / "report" / name).read_text()
    text = [(d / "report" / "report.md").read_text().replace(str(d), "DIR") for d in (whole, parts)]
    assert text[0] == text[1]
    assert np.unique([r["seed"] for r in read(whole / "report" / "measures.csv")]).size == 6


def test_levels_of_a_varied_key_are_tested_against_each_other(tmp_path):
    """Range 40: run i's F_s is 1 - i / 10 throughout; range 80: 3 + i. So f_c and f_b of every run
    at 80 exceed every run at 40 (A12 = 0 for 40 against 80), exactly, with no ties."""
    root = tmp_path / "sweep"
    for i in range(4):
        for method in ("best", "random"):
            make_run(root, f"r40-{method}-{i}", [1.0 - i / 10] * 20, method, seed=i,
                     extra={"comms.range": 40.0})
            make_run(root, f"r80-{method}-{i}", [3.0 + i] * 20, method, seed=10 + i,
                     extra={"comms.range": 80.0})
    report = analyze(root)
    tests = read(report.parent / "levels.csv")
    assert {(t["selection"], t["measure"]) for t in tests} == {
        (s, m) for s in ("best", "random") for m in ("f_c", "f_b")}
    for t in tests:
        assert (t["varied"], t["level_a"], t["level_b"], t["comms.range"]) == (
            "comms.range", "40.0", "80.0", "")
        assert (t["n_a"], t["n_b"], t["U"], t["A12"]) == ("4", "4", "0.0", "0.0")
        assert t["p_method"] == "exact"
        assert float(t["p_value"]) == pytest.approx(2 / 70)  # 2 of C(8, 4) orderings as extreme
    text = report.read_text()
    assert "Levels of `comms.range` against each other" in text
    assert "| best | f_c | 40 vs 80 | 0.85 | 4.5 | 0 |" in text


def test_no_varied_key_no_levels_file(tmp_path):
    root = tmp_path / "sweep"
    for i, method in enumerate(("best", "random")):
        make_run(root, f"run-{i}", [1.0, 2.0, 3.0], method, seed=i)
    out = tmp_path / "report"
    (out).mkdir()
    (out / "levels.csv").write_text("stale\n")
    analyze(root, out)
    assert not (out / "levels.csv").exists()


def test_numeric_levels_are_reported_in_numeric_order(tmp_path):
    root = tmp_path / "sweep"
    for i, level in enumerate((160.0, 40.0)):
        for method in ("best", "random"):
            make_run(root, f"{level:g}-{method}", [1.0, 2.0, 3.0], method, seed=i,
                     extra={"comms.range": level})
    text = analyze(root).read_text()
    assert text.index("comms.range = 40\n") < text.index("comms.range = 160\n")
    assert [r["comms.range"] for r in read(root / "report" / "measures.csv")][::2] == [
        "40.0", "160.0"]


def test_pools_and_pressure_are_tabled_against_a_varied_key(tmp_path):
    """Range 40: of 4 rank selections, 2 alone (n = 1), 1 chose a fittest of 2, 1 the worse of 2;
    range 80: none alone, both of 2 chose a fittest of 3. So P(n = 1) is 0.5 and 0, mean n 1.5
    and 3, P(best) realised 0.5 and 1, E[rank] realised 0.5 and 0."""
    root = tmp_path / "sweep"
    # robot, generation, start, end, fitness, parent, heard, chosen_rank
    at40 = [(0, 0, 0, 9, 1.0, 0, 1, 1), (1, 0, 0, 9, 1.0, 1, 1, 1),
            (2, 0, 0, 9, 1.0, 3, 2, 1), (3, 0, 0, 9, 1.0, 3, 2, 2)]
    at80 = [(0, 0, 0, 9, 1.0, 1, 3, 1), (1, 0, 0, 9, 1.0, 0, 3, 1)]
    for i in range(2):
        make_run(root, f"r40-{i}", [1.0 + i] * 5, "rank", seed=i, rows=at40 if i == 0 else (),
                 extra={"comms.range": 40.0})
        make_run(root, f"r80-{i}", [3.0 + i] * 5, "rank", seed=10 + i, rows=at80 if i == 0 else (),
                 extra={"comms.range": 80.0})
    report = analyze(root)
    text = report.read_text()
    assert "Pools, pressure and selection against `comms.range`, task foraging" in text
    # selection, level, runs, n mean, n median [Q1, Q3], P(n = 1), P(best), E[rank], f_c, f_0, S, T
    assert "| rank | 40 | 2 | 1.5 | 1.5 [1, 2] | 0.5 | 0.5 | 0.5 | 1.5 | 1.5 | — | — |" in text
    assert "| rank | 80 | 2 | 3 | 3 [3, 3] | 0 | 1 | 0 | 3.5 | 3.5 | — | — |" in text
    assert (report.parent / "figures" / "pools_against_comms.range_foraging.png").is_file()
    assert read(report.parent / "pressure.csv")[0]["n_mean"] == "1.5"
