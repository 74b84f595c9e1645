"""Each level of a sweep against a baseline: per task, method and level, f_c and f_b of the level's
runs against those of the baseline's runs of the same task and method (two-sided Mann-Whitney
and A12, stats.pairwise_tests), from two measures.csv files written by `swarmevo analyze`.

A sweep that varies one key away from the study's settings (burst loss at mean loss 0.5, say)
has no level at the study's own settings; its baseline is another analysis that has them (the
study's runs). `--runs K` keeps the baseline's run-000 to run-(K-1) of each task and method:
the seeds a sweep's cell at the study's settings gets (swarmevo/experiment.py), so every sweep
of docs/robustness.md is compared with the same baseline runs.

    python -m swarmevo.analysis.offline.baseline docs/study/paper/measures.csv \\
        docs/study/robust-burst/measures.csv --key comms.burst_length --runs 10 \\
        --out docs/study/robust-burst/baseline.csv
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from swarmevo.analysis.offline.stats import ALPHA, LEVEL_MEASURES, pairwise_tests

COLUMNS = ("task", "selection", "level", "measure", "n_baseline", "n_level", "median_baseline",
           "median_level", "A12", "U", "p_value", "p_method", "significant")
"""baseline.csv: one row per task, method, level and measure; A12 and U of the level's runs
over the baseline's."""
RUN_INDEX = re.compile(r"run-(\d+)$")


def _index(run: str) -> int:
    match = RUN_INDEX.search(run)
    if match is None:
        raise ValueError(f"run {run!r} does not end in run-<index>")
    return int(match.group(1))


def compare(baseline: Sequence[dict], sweep: Sequence[dict], key: str, runs: int | None = None,
            measures: Sequence[str] = LEVEL_MEASURES, alpha: float = ALPHA) -> list[dict]:
    """Rows of baseline.csv, in the sweep's order of tasks, methods and levels."""
    kept = [r for r in baseline if runs is None or _index(str(r["run"])) < runs]
    out = []
    cells = dict.fromkeys((r["task"], r["selection"], r[key]) for r in sweep)
    for task, method, level in cells:
        base = [r for r in kept if (r["task"], r["selection"]) == (task, method)]
        at = [r for r in sweep if (r["task"], r["selection"], r[key]) == (task, method, level)]
        if not base:
            continue
        for m in measures:
            a, b = [float(r[m]) for r in at], [float(r[m]) for r in base]
            (test,) = pairwise_tests({"level": a, "baseline": b}, alpha)
            out.append({"task": task, "selection": method, "level": level, "measure": m,
                        "n_baseline": test["n_b"], "n_level": test["n_a"],
                        "median_baseline": float(np.median(b)), "median_level": float(np.median(a)),
                        **{c: test[c] for c in ("A12", "U", "p_value", "p_method", "significant")}})
    return out


def _read(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def table(rows: Sequence[dict], key: str) -> list[str]:
    """The rows as a markdown table (level's median over the baseline's, A12, p)."""
    lines = [f"| task | selection | {key} | measure | baseline median | level median | ratio | "
             "A12 (level > baseline) | p |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['selection']} | {r['level']} | {r['measure']} | "
                     f"{r['median_baseline']:.4g} | {r['median_level']:.4g} | "
                     f"{r['median_level'] / r['median_baseline']:.3f} | {r['A12']:.2f} | "
                     f"{r['p_value']:.3g}{'' if r['significant'] else ' n.s.'} |")
    return lines


def main(argv: list[str]) -> int:
    """Exit 0; 2 on a missing file or a key the sweep's measures.csv does not have."""
    parser = argparse.ArgumentParser(prog="python -m swarmevo.analysis.offline.baseline",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("baseline", type=Path, help="measures.csv of the baseline runs")
    parser.add_argument("sweep", type=Path, help="measures.csv of the sweep")
    parser.add_argument("--key", required=True, help="the sweep's varied column")
    parser.add_argument("--runs", type=int, default=None, metavar="K",
                        help="keep the baseline's runs run-000 to run-(K-1) (default: all)")
    parser.add_argument("--out", type=Path, default=None, help="write baseline.csv here")
    args = parser.parse_args(argv)
    for name in ("baseline", "sweep"):
        if not getattr(args, name).is_file():
            print(f"{parser.prog}: {name}: {getattr(args, name)} is not a file", file=sys.stderr)
            return 2
    if args.runs is not None and args.runs < 1:
        print(f"{parser.prog}: --runs: {args.runs} is not allowed; allowed: an integer >= 1",
              file=sys.stderr)
        return 2
    sweep = _read(args.sweep)
    if sweep and args.key not in sweep[0]:
        print(f"{parser.prog}: --key: {args.key!r} is not a column of {args.sweep}; its columns: "
              f"{', '.join(sweep[0])}", file=sys.stderr)
        return 2
    rows = compare(_read(args.baseline), sweep, args.key, args.runs)
    if args.out is not None:
        with open(args.out, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS, lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
    print("\n".join(table(rows, args.key)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
