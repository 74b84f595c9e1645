"""The Price decomposition of selection from lineage, on hand-made lineages whose covariances are
worked out by hand below, and in `swarmevo analyze` on hand-made run directories."""

import csv
import json
from fractions import Fraction as F
from pathlib import Path

import numpy as np
import pytest
from swarmevo.analysis.offline import lineage
from swarmevo.analysis.offline.report import analyze

from swarmevo.config import config_from_dict

COLUMNS = ("robot", "generation", "start_tick", "end_tick", "fitness", "parent",
           "parent_generation", "heard", "chosen_rank", "path", "displacement", "backward",
           "mean_vr", "mean_abs_vr", "flip_rate", "min_obstacle")
OLD_COLUMNS = ("robot", "generation", "start_tick", "end_tick", "fitness", "parent", "heard",
               "chosen_rank")
POOLS = ("robot", "generation", "sender", "sender_generation", "fitness")

# 4 robots x 4 generations. PARENT[(r, g)]: the individual row (r, g) selected for r's
# generation g + 1. (0, 1) takes a genome of generation 0, so (1, 0) has a child in cohort 2.
PARENT = {(0, 0): (3, 0), (1, 0): (3, 0), (2, 0): (2, 0), (3, 0): (3, 0),
          (0, 1): (1, 0), (1, 1): (1, 1), (2, 1): (0, 1), (3, 1): (0, 1),
          (0, 2): (0, 2), (1, 2): (3, 2), (2, 2): (3, 2), (3, 2): (1, 2),
          (0, 3): (0, 3), (1, 3): (1, 3), (2, 3): (0, 3), (3, 3): (3, 3)}
FITNESS = {0: [1, 2, 3, 6], 1: [5, 7, 2, 6], 2: [4, 1, 3, 9], 3: [2, 2, 2, 2]}
# POOL[(r, g)]: the genomes row (r, g) heard; its own is appended last
POOL = {(0, 0): [(3, 0)], (1, 0): [(3, 0), (2, 0)], (2, 0): [(1, 0)], (3, 0): [],
        (0, 1): [(1, 0), (2, 1)], (1, 1): [], (2, 1): [(0, 1), (3, 1)], (3, 1): [(0, 1)],
        (0, 2): [], (1, 2): [(3, 2)], (2, 2): [(3, 2)], (3, 2): [(1, 2)],
        (0, 3): [], (1, 3): [], (2, 3): [(0, 3)], (3, 3): []}

# Worked by hand. Cohort 0: f = (1, 2, 3, 6), mean 3. Offspring: (3, 0) -> (0,1) (1,1) (3,1);
# (2, 0) -> (2,1); (1, 0) -> (0,2). w = (0, 1, 1, 3), mean 5/4; w_own = (0, 0, 1, 1),
# w_spread = (0, 1, 0, 2). cov(w, f) = 23/4 - 15/4 = 2; cov(w_own, f) = 9/4 - 6/4 = 3/4;
# cov(w_spread, f) = 14/4 - 9/4 = 5/4. Offspring f: 5, 7, 6 | 2 | 4: Δf = 24/5 - 3 = 9/5;
# E(w δf) = (0 + (2 - 3) + (4 - 2)) / 4 = 1/4. Pools holding each (size): (0,0): own (2);
# (1,0): own (3), (2,0)'s (2), (0,1)'s (3); (2,0): own (2), (1,0)'s (3); (3,0): own (1), (0,0)'s
# (2), (1,0)'s (3). w_env = (1/2, 7/6, 5/6, 11/6), mean 13/12; mean(w_env f) = 49/12, so
# cov(w_env, f) = 49/12 - 39/12 = 5/6. reached = (0, 2, 1, 2).
# Cohort 1: f = (5, 7, 2, 6), mean 5. (0, 1) -> (2,2) (3,2); (1, 1) -> (1,2) (kept).
# w = (2, 1, 0, 0), mean 3/4; cov(w, f) = 17/4 - 15/4 = 1/2; cov(w_own, f) = 7/4 - 5/4 = 1/2;
# cov(w_spread, f) = 10/4 - 10/4 = 0. Offspring f: 3, 9 | 1: Δf = 13/3 - 5 = -2/3;
# E(w δf) = ((3 - 5) + (9 - 5) + (1 - 7)) / 4 = -1. w_env = (1/3 + 1/3 + 1/2, 1, 1/3 + 1/3,
# 1/3 + 1/2) = (7/6, 1, 2/3, 5/6), mean 11/12; mean(w_env f) = 115/24, cov = 5/24.
# reached = (2, 0, 1, 1).
W_MEAN = {0: F(5, 4), 1: F(3, 4)}
COV = {0: {"w": F(2), "w_own": F(3, 4), "w_spread": F(5, 4), "w_env": F(5, 6)},
       1: {"w": F(1, 2), "w_own": F(1, 2), "w_spread": F(0), "w_env": F(5, 24)}}
DZ = {0: F(9, 5), 1: F(-2, 3)}
E_W_DZ = {0: F(1, 4), 1: F(-1)}
REACHED = {0: [0, 2, 1, 2], 1: [2, 0, 1, 1]}


def expected(g: int, scale: float = 1.0) -> dict[str, float]:
    """Cohort g's decomposition of fitness (times `scale`), from the hand-worked numbers."""
    m, cov = W_MEAN[g], COV[g]
    values = {"w_mean": m, "dz": DZ[g], "S": cov["w"] / m, "T": E_W_DZ[g] / m,
              "S_own": cov["w_own"] / m, "S_spread": cov["w_spread"] / m,
              "S_env": cov["w_env"] / m, "S_task": (cov["w"] - cov["w_env"]) / m}
    return {k: float(v) * (1.0 if k == "w_mean" else scale) for k, v in values.items()}


def rows(scale=1.0, drop=(), parent=None):
    """generations.csv rows of the hand-made lineage: path = 2 f + 1, the other descriptors 0."""
    parent = {**PARENT, **(parent or {})}
    out = []
    for g in range(4):
        for r in range(4):
            if (r, g) in drop:
                continue
            f = scale * FITNESS[g][r]
            p, q = parent[(r, g)]
            out.append((r, g, 100 * g, 100 * g + 99, f, p, q, len(POOL[(r, g)]) + 1, 1,
                        2 * f + 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    return out


def pool_rows(scale=1.0, drop=()):
    out = []
    for (r, g), heard in POOL.items():
        if (r, g) in drop:
            continue
        for s, q in [*heard, (r, g)]:
            out.append((r, g, s, q, scale * FITNESS[q][s]))
    return out


def write_csv(path: Path, columns, table) -> None:
    lines = [",".join(columns)] + [",".join(map(str, row)) for row in table]
    path.write_text("\n".join(lines) + "\n")


def make_run(root: Path, name: str, selection="best", seed=0, scale=1.0, old=False, pools=True):
    """A finished run directory of the hand-made lineage (4 complete generations)."""
    out = root / name
    out.mkdir(parents=True)
    settings = {"run": {"mode": "inline", "task": "foraging", "selection": selection,
                        "robots": 4, "steps": 1000, "seed": seed}, "comms": {"loss": 0.0}}
    (out / "config.toml").write_text(config_from_dict(settings).to_toml())
    series = [scale * sum(FITNESS[g]) for g in range(4)]
    (out / "summary.json").write_text(json.dumps({"swarm_fitness": series}))
    table = rows(scale)
    if old:
        write_csv(out / "generations.csv", OLD_COLUMNS,
                  [(r[0], r[1], r[2], r[3], r[4], r[5], r[7], r[8]) for r in table])
    else:
        write_csv(out / "generations.csv", COLUMNS, table)
        if pools:
            write_csv(out / "pools.csv", POOLS, pool_rows(scale))
    return out


def by_cohort(sel: lineage.Selection, z: str) -> dict[int, dict[str, float]]:
    return {r["generation"]: r for r in sel.records() if r["z"] == z}


def test_the_decomposition_matches_the_hand_worked_covariances(tmp_path):
    lin = lineage.read_lineage(make_run(tmp_path, "run"))
    assert lineage.complete(lin) == 4
    sel = lineage.selection(lin)
    assert sel.names == ("fitness", *lineage.DESCRIPTORS, "reached")
    fitness = by_cohort(sel, "fitness")
    assert sorted(fitness) == [0, 1]  # cohorts 0 .. C - 3
    for g in (0, 1):
        got = fitness[g]
        assert got["n"] == 4
        for key, value in expected(g).items():
            assert got[key] == pytest.approx(value, abs=1e-12), (g, key)
        assert got["S"] + got["T"] == pytest.approx(got["dz"], abs=1e-12)
        assert got["S_own"] + got["S_spread"] == pytest.approx(got["S"], abs=1e-12)
        assert got["S_env"] + got["S_task"] == pytest.approx(got["S"], abs=1e-12)
    # path = 2 f + 1: every term doubles; a constant descriptor has none
    for g, got in by_cohort(sel, "path").items():
        for key in ("dz", "S", "T", "S_own", "S_spread", "S_env", "S_task"):
            assert got[key] == pytest.approx(2 * fitness[g][key], abs=1e-12)
    for got in by_cohort(sel, "flip_rate").values():
        assert (got["dz"], got["S"], got["T"], got["S_env"]) == (0.0, 0.0, 0.0, 0.0)


def test_offspring_counts_and_reached_per_individual(tmp_path):
    lin = lineage.read_lineage(make_run(tmp_path, "run"))
    counts, far = lineage.offspring(lin), lineage.reached(lin)
    cohort = {g: np.flatnonzero(lin.generation == g) for g in (0, 1)}
    assert lin.robot[cohort[0]].tolist() == [0, 1, 2, 3]
    assert counts["w"][cohort[0]].tolist() == [0, 1, 1, 3]
    assert counts["w_own"][cohort[0]].tolist() == [0, 0, 1, 1]
    assert counts["w_spread"][cohort[1]].tolist() == [2, 0, 0, 0]
    assert counts["w_env"][cohort[0]] == pytest.approx([1 / 2, 7 / 6, 5 / 6, 11 / 6], abs=1e-12)
    assert counts["w_env"][cohort[1]] == pytest.approx([7 / 6, 1, 2 / 3, 5 / 6], abs=1e-12)
    assert counts["w_env"].sum() == pytest.approx(16)  # one expected offspring per pool
    for g in (0, 1):
        assert far[cohort[g]].tolist() == REACHED[g]
    # reached as z: cov(w, reached) over mean(w), e.g. cohort 0: (9/4 - 5/4 * 5/4) / (5/4)
    reach = by_cohort(lineage.selection(lin), "reached")
    assert reach[0]["S"] == pytest.approx(11 / 20, abs=1e-12)
    w, z = counts["w"][cohort[1]], far[cohort[1]]
    assert reach[1]["S"] == pytest.approx(np.cov(w, z, ddof=0)[0, 1] / w.mean(), abs=1e-12)


def test_without_pools_only_the_environment_split_is_missing(tmp_path):
    lin = lineage.read_lineage(make_run(tmp_path, "run", pools=False))
    sel = lineage.selection(lin)
    assert "reached" not in sel.names and lineage.reached(lin) is None
    got = by_cohort(sel, "fitness")[0]
    assert got["S"] == pytest.approx(expected(0)["S"], abs=1e-12)
    assert np.isnan(got["S_env"]) and np.isnan(got["S_task"])


def test_an_old_run_has_no_lineage(tmp_path):
    assert lineage.read_lineage(make_run(tmp_path, "old", old=True)) is None
    assert lineage.read_lineage(tmp_path / "nowhere") is None


def test_only_cohorts_with_every_offspring_recorded(tmp_path):
    def cohorts(table, pools=None):
        columns = {c: np.array([r[k] for r in table], dtype=float) for k, c in enumerate(COLUMNS)}
        pool = None if pools is None else {c: np.array([r[k] for r in pools])
                                           for k, c in enumerate(POOLS)}
        return sorted(by_cohort(lineage.selection(lineage.lineage(columns, pool)), "fitness"))

    assert cohorts(rows(), pool_rows()) == [0, 1]
    # robot 3 stops after 3 generations: C = 3, cohort 0 only, with the same numbers
    lin_rows, lin_pools = rows(drop={(3, 3)}), pool_rows(drop={(3, 3)})
    assert cohorts(lin_rows, lin_pools) == [0]
    # (2, 3) takes (1, 1): its child (2, 4) has no row, so cohort 1 is incomplete
    assert cohorts(rows(parent={(2, 3): (1, 1)})) == [0]
    # a trailing incarnation column is ignored; a repeated (robot, generation) keeps the first row
    # (and of its pools the first: a later block of (0, 0) with (3, 0) in it is not counted)
    table, pools = rows(), pool_rows()
    table.append((0, 0, 0, 99, 100.0, 0, 0, 1, 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    pools += [(0, 0, 3, 0, 6.0), (0, 0, 0, 0, 100.0)]
    columns = {c: np.array([r[k] for r in table], dtype=float) for k, c in enumerate(COLUMNS)}
    columns["incarnation"] = np.zeros(len(table))
    pool = {c: np.array([r[k] for r in pools]) for k, c in enumerate(POOLS)}
    got = by_cohort(lineage.selection(lineage.lineage(columns, pool)), "fitness")[0]
    for key, value in expected(0).items():
        assert got[key] == pytest.approx(value, abs=1e-12), key


def test_a_cohort_without_offspring_is_left_out():
    # 2 robots x 4 generations; every row of generation >= 1 takes a genome of generation 0 or
    # of its own generation, so cohort 1 has no offspring (mean(w) = 0)
    parent = {(0, 0): (1, 0), (1, 0): (1, 0), (0, 1): (1, 0), (1, 1): (0, 0),
              (0, 2): (0, 2), (1, 2): (0, 2), (0, 3): (0, 3), (1, 3): (1, 3)}
    keys = sorted(parent, key=lambda k: (k[1], k[0]))
    columns = {"robot": np.array([k[0] for k in keys]), "generation": np.array([k[1] for k in keys]),
               "fitness": np.arange(8.0), "parent": np.array([parent[k][0] for k in keys]),
               "parent_generation": np.array([parent[k][1] for k in keys])}
    sel = lineage.selection(lineage.lineage(columns))
    assert sel.names == ("fitness",)
    assert [r["generation"] for r in sel.records()] == [0]
    assert sel.records()[0]["w_mean"] == 2.0


def read(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def test_analyze_writes_selection_csv(tmp_path):
    root = tmp_path / "sweep"
    make_run(root, "best-0", "best", seed=0)
    make_run(root, "best-1", "best", seed=1, scale=2.0)  # fitness doubled: S, T and dz double
    make_run(root, "random-0", "random", seed=2)
    make_run(root, "random-1", "random", seed=3, old=True)  # no lineage: left out
    report = analyze(root)
    table = read(report.parent / "selection.csv")  # floats to TABLE_DIGITS significant digits
    assert tuple(table[0]) == ("task", "robots", "steps", "loss", "selection", "generation", "z",
                               "runs", "w_mean", "dz", "S", "T", "S_own", "S_spread", "S_env",
                               "S_task")
    names = ("fitness", *lineage.DESCRIPTORS, "reached")
    assert [(r["selection"], r["z"], r["generation"]) for r in table] == [
        (s, z, str(g)) for s in ("best", "random") for z in names for g in (0, 1)]
    got = {(r["selection"], r["z"], int(r["generation"])): r for r in table}
    for g in (0, 1):
        best, random = got[("best", "fitness", g)], got[("random", "fitness", g)]
        assert (best["task"], best["robots"], best["runs"], random["runs"]) == ("foraging", "4",
                                                                                "2", "1")
        for key, value in expected(g, 1.5).items():  # the mean of scale 1 and scale 2
            assert float(best[key]) == pytest.approx(value, rel=1e-5, abs=1e-12), (g, key)
        for key, value in expected(g).items():
            assert float(random[key]) == pytest.approx(value, rel=1e-5, abs=1e-12), (g, key)
    assert float(got[("best", "reached", 0)]["S"]) == pytest.approx(11 / 20, rel=1e-5)
    assert (report.parent / "figures" / "selection_foraging.png").is_file()
    text = report.read_text()
    assert "Selection on fitness from lineage" in text
    assert "1 of 4 runs have no lineage records and are left out." in text
    s_env = (expected(0, 1.5)["S_env"] + expected(1, 1.5)["S_env"]) / 2
    s = (expected(0, 1.5)["S"] + expected(1, 1.5)["S"]) / 2
    assert "| best | 2 | 2 | " in text and f"{s_env:.4g} ({s_env / s:.0%})" in text


def test_analyze_of_old_runs_says_they_have_no_lineage(tmp_path):
    root = tmp_path / "sweep"
    make_run(root, "best-0", "best", seed=0, old=True)
    make_run(root, "random-0", "random", seed=1, old=True)
    out = tmp_path / "report"
    out.mkdir()
    (out / "selection.csv").write_text("stale\n")
    report = analyze(root, out)
    assert not (out / "selection.csv").exists()
    assert not list((out / "figures").glob("selection_*.png"))
    text = report.read_text()
    assert "the runs have no lineage records" in text
    assert "Selection from lineage (runs whose" not in text  # no method notes for it
    assert len(read(out / "measures.csv")) == 2


def test_analyze_notes_a_run_whose_lineage_cannot_be_read(tmp_path):
    root = tmp_path / "sweep"
    make_run(root, "best-0", "best", seed=0)
    bad = make_run(root, "random-0", "random", seed=1)
    text = (bad / "generations.csv").read_text().splitlines()
    text[1] = text[1].rsplit(",", 1)[0] + ",oops"  # a min_obstacle that is no number
    (bad / "generations.csv").write_text("\n".join(text) + "\n")
    report = analyze(root)
    assert {r["selection"] for r in read(report.parent / "selection.csv")} == {"best"}
    assert "1 of 2 runs have unreadable lineage records and are left out, e.g. `random-0`" in (
        report.read_text())


def test_large_robot_ids_give_the_same_decomposition():
    """Robot ids far apart (a binary search instead of a dense table) change nothing."""
    def decomposition(offset):
        table, pools = rows(), pool_rows()
        columns = {c: np.array([r[k] for r in table], dtype=float) for k, c in enumerate(COLUMNS)}
        pool = {c: np.array([r[k] for r in pools]) for k, c in enumerate(POOLS)}
        for name in ("robot", "parent"):
            columns[name] = columns[name] * offset
        for name in ("robot", "sender"):
            pool[name] = pool[name] * offset
        return lineage.selection(lineage.lineage(columns, pool)).table

    assert np.array_equal(decomposition(1), decomposition(10**9))


def test_analyze_with_too_few_generations_for_a_cohort(tmp_path):
    root = tmp_path / "sweep"
    for i, method in enumerate(("best", "random")):
        out = make_run(root, f"{method}-0", method, seed=i)
        short = [r for r in rows() if r[1] < 2]
        write_csv(out / "generations.csv", COLUMNS, short)
        (out / "summary.json").write_text(json.dumps({"swarm_fitness": [12.0, 20.0]}))
    report = analyze(root)
    assert not (report.parent / "selection.csv").exists()
    assert "no cohort of the 2 runs with lineage records has every offspring recorded" in (
        report.read_text())


def test_behaviour_over_the_first_and_last_generations(tmp_path):
    """4 complete generations: the f_c window is 1 generation (window_start(4) = 3), so first is
    cohort 0's mean and last cohort 3's. path = 2 f + 1: cohort 0's mean f is 3, cohort 3's 2."""
    lin = lineage.read_lineage(make_run(tmp_path, "run"))
    b = lineage.behaviour(lin, horizon=4)
    assert b["path"] == (7.0, 5.0)
    assert b["reached"] == (1.25, 0.25)  # cohort 0: (0, 2, 1, 2); cohort 3: (2, 3) heard (0, 3)
    assert "fitness" not in b and b["backward"] == (0.0, 0.0)
    assert lineage.behaviour(lin, horizon=2)["path"] == (7.0, 2 * 5 + 1)  # cohort 1's mean f is 5
    report = analyze(tmp_path)
    rows = read(report.parent / "behaviour.csv")
    path = [r for r in rows if r["descriptor"] == "path"]
    assert [(float(r["first"]), float(r["last"])) for r in path] == [(7.0, 5.0)]
    assert "Behaviour, first generations → last" in report.read_text()
