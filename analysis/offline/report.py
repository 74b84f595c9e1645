"""`swarmevo analyze DIR`: measures, tests, figures and report.md for every finished run under DIR.

A finished run is a directory holding summary.json (written last by the
runner); its config.toml says which task, selection, swarm size, run length
and loss it ran. Runs are grouped into conditions (task, robots, steps, loss);
within a condition the selection methods are compared.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.offline import figures
from analysis.offline.measures import MEASURES, TARGET_FRACTION, WINDOW_PERCENT, run_measures, target
from analysis.offline.stats import ALPHA, compare_selections

SELECTION_ORDER = ("best", "rank", "tournament", "random")
TASK_ORDER = ("navigation", "foraging")
CONDITION_KEYS = ("task", "robots", "steps", "loss")
TARGET_KEYS = ("task", "robots")
MEASURE_COLUMNS = ("task", "selection", "robots", "steps", "loss", "seed", "run",
                   "generations", "f_t", *MEASURES)
TEST_COLUMNS = (*CONDITION_KEYS, "measure", "selection_a", "selection_b", "n_a", "n_b",
                "U", "p_value", "significant")


@dataclass(frozen=True)
class Run:
    """One finished run: where it is, what it ran, its F_s series."""

    path: str
    task: str
    selection: str
    robots: int
    steps: int
    loss: float
    seed: int
    settings: dict[str, object]
    swarm_fitness: np.ndarray

    def key(self, names: tuple[str, ...]) -> tuple:
        return tuple(getattr(self, n) for n in names)


def find_runs(root: Path) -> list[Path]:
    """Every run directory under root (any depth): those holding summary.json."""
    return sorted(p.parent for p in root.rglob("summary.json"))


def _flatten(nested: dict, prefix: str = "") -> dict[str, object]:
    flat: dict[str, object] = {}
    for key, value in nested.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def load_run(path: Path, root: Path) -> Run:
    """Read one run directory; raises (OSError, ValueError, KeyError) if it is unreadable."""
    config = tomllib.loads((path / "config.toml").read_text())
    summary = json.loads((path / "summary.json").read_text())
    run = config["run"]
    return Run(
        path=path.relative_to(root).as_posix() or ".",
        task=str(run["task"]),
        selection=str(run["selection"]),
        robots=int(run["robots"]),
        steps=int(run["steps"]),
        loss=float(config.get("comms", {}).get("loss", 0.0)),
        seed=int(run["seed"]),
        settings=_flatten(config),
        swarm_fitness=np.asarray(summary["swarm_fitness"], dtype=float),
    )


def load_runs(root: Path) -> tuple[list[Run], list[str]]:
    """All readable runs with at least one complete generation, and why others were skipped."""
    runs, skipped = [], []
    for path in find_runs(root):
        try:
            run = load_run(path, root)
        except (OSError, ValueError, KeyError, TypeError) as error:
            skipped.append(f"`{path.relative_to(root).as_posix()}`: unreadable ({error})")
            continue
        if run.swarm_fitness.size == 0:
            skipped.append(f"`{run.path}`: no generation completed by every robot")
            continue
        runs.append(run)
    return runs, skipped


def _ordered(values, order) -> list:
    return sorted(set(values), key=lambda v: (order.index(v) if v in order else len(order), v))


def measure_rows(runs: list[Run]) -> tuple[list[dict[str, object]], dict[tuple, float]]:
    """Per-run measures (measures.csv rows) and the target f_t per (task, robots)."""
    groups: dict[tuple, list[np.ndarray]] = {}
    for run in runs:
        groups.setdefault(run.key(TARGET_KEYS), []).append(run.swarm_fitness)
    targets = {key: target(series) for key, series in groups.items()}
    rows = []
    for run in runs:
        f_t = targets[run.key(TARGET_KEYS)]
        rows.append({
            "task": run.task, "selection": run.selection, "robots": run.robots,
            "steps": run.steps, "loss": run.loss, "seed": run.seed, "run": run.path,
            "generations": int(run.swarm_fitness.size), "f_t": f_t,
            **run_measures(run.swarm_fitness, f_t),
        })
    return rows, targets


def _write_csv(path: Path, columns: tuple[str, ...], rows: list[dict[str, object]]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _table(header: list[str], rows: list[list[object]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return lines + [""]


def _quartiles(values: list[float]) -> str:
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    return f"{median:.4g} [{q1:.4g}, {q3:.4g}]"


def _slug(condition: tuple, varying: set[str]) -> str:
    parts = [str(condition[0])]
    parts += [f"{k}-{v:g}" if isinstance(v, float) else f"{k}-{v}"
              for k, v in zip(CONDITION_KEYS[1:], condition[1:], strict=True) if k in varying]
    return "_".join(parts)


def _title(condition: tuple) -> str:
    task, robots, steps, loss = condition
    return f"{task}, {robots} robots, {steps} steps, loss {loss:g}"


def _settings_section(runs: list[Run]) -> list[str]:
    keys = sorted({k for run in runs for k in run.settings})
    values = {k: {repr(run.settings.get(k)) for run in runs} for k in keys}
    common = [[f"`{k}`", next(iter(v))] for k, v in values.items() if len(v) == 1]
    varying = [[f"`{k}`", f"{len(v)} values" if len(v) > 8 else ", ".join(sorted(v))]
               for k, v in values.items() if len(v) > 1]
    lines = ["## Settings", "", "Common to every run (from each run's config.toml):", ""]
    lines += _table(["key", "value"], common)
    if varying:
        lines += ["Varying between runs:", ""] + _table(["key", "values"], varying)
    return lines


def _method_notes(rows: list[dict[str, object]]) -> list[str]:
    return [
        "## How the measures are computed", "",
        "- Every measure uses, per run, only the generations that **every robot completed** "
        "(summary.json's `swarm_fitness`, F_s(g) = sum of each robot's fitness in its own g-th "
        "generation). Runs can therefore differ in their number of generations G "
        f"(here {min(r['generations'] for r in rows)} to {max(r['generations'] for r in rows)}).",
        "- Generations are numbered from 0. The f_c window starts at generation "
        f"floor({WINDOW_PERCENT} G / 100) (G = 250: generations 230 to 249, the last 8 %); "
        "f_c is the mean F_s over the window, f_b is F_s at its first generation.",
        "- f_t is 80 % of the highest F_s over all runs of all selection methods of a task "
        "(and swarm size; all loss levels and run lengths together). g_f is the first generation "
        "with F_s >= f_t, or the last generation G - 1 if the run never reaches it; "
        "f_a = sum over g of max(0, F_s(g) - f_t).",
        "- Median curves: a generation is plotted while at least half of a method's runs have "
        "it; its median and inter-quartile band use the runs that have it.",
        "- Tests: two-sided Mann-Whitney U (scipy.stats.mannwhitneyu, default method) for every "
        f"pair of selection methods, per condition and measure; significant when p < {ALPHA:g}. "
        "U is the statistic of the first method of the pair.",
        "",
    ]


def _condition_section(condition, members, tests, figure_names) -> list[str]:
    selections = _ordered([r["selection"] for r in members], SELECTION_ORDER)
    generations = [r["generations"] for r in members]
    lines = [f"## {_title(condition)}", "",
             f"{len(members)} runs; generations per run {min(generations)} to {max(generations)}; "
             f"target f_t = {members[0]['f_t']:.4g}.", "",
             "Measures, median [Q1, Q3]:", ""]
    lines += _table(["selection", "runs", *MEASURES], [
        [s, sum(r["selection"] == s for r in members),
         *(_quartiles([r[m] for r in members if r["selection"] == s]) for m in MEASURES)]
        for s in selections])
    lines += [f"Mann-Whitney U tests, two-sided p per pair and measure; **n.s.** = not "
              f"significant at p < {ALPHA:g} (U statistics in tests.csv):", ""]
    pairs = list(dict.fromkeys((t["selection_a"], t["selection_b"]) for t in tests))
    cells = {(t["selection_a"], t["selection_b"], t["measure"]):
             f"{t['p_value']:.3g}" + ("" if t["significant"] else " **n.s.**") for t in tests}
    lines += _table(["pair", *MEASURES],
                    [[f"{a} vs {b}", *(cells.get((a, b, m), "") for m in MEASURES)]
                     for a, b in pairs])
    for caption, name in figure_names:
        lines += [f"![{caption}](figures/{name})", ""]
    return lines


def _draw_condition(condition, members, runs, tests, figure_dir, slug) -> list[tuple[str, str]]:
    selections = _ordered([r["selection"] for r in members], SELECTION_ORDER)
    series = {s: [run.swarm_fitness for run in runs if run.selection == s] for s in selections}
    curves, boxes = f"fitness_{slug}.png", f"measures_{slug}.png"
    figures.fitness_curves(series, figure_dir / curves, f"Median $F_s$: {_title(condition)}")
    values = {m: {s: [r[m] for r in members if r["selection"] == s] for s in selections}
              for m in MEASURES}
    not_significant = {m: [(t["selection_a"], t["selection_b"]) for t in tests
                           if t["measure"] == m and not t["significant"]] for m in MEASURES}
    figures.measure_boxes(values, not_significant, figure_dir / boxes,
                          f"{_title(condition)} (brackets: not significantly different)")
    return [("median swarm fitness per generation", curves), ("measures per method", boxes)]


def _loss_section(rows, figure_dir, varying) -> list[str]:
    """F_s (as f_c) against loss per selection method, for each task, swarm size and run length."""
    lines = ["## Swarm fitness against packet loss", "",
             "f_c (mean F_s over the last 8 % of generations), median and IQR over runs, "
             "per selection method.", ""]
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault((r["task"], r["robots"], r["steps"]), []).append(r)
    for (task, robots, steps), members in sorted(groups.items(), key=lambda kv: _sort_key(kv[0])):
        if len({r["loss"] for r in members}) < 2:
            continue
        points: dict[str, dict[float, list[float]]] = {}
        for s in _ordered([r["selection"] for r in members], SELECTION_ORDER):
            for r in members:
                if r["selection"] == s:
                    points.setdefault(s, {}).setdefault(r["loss"], []).append(r["f_c"])
        name = f"loss_{_slug((task, robots, steps, 0.0), varying - {'loss'})}.png"
        figures.loss_curves(points, figure_dir / name,
                            f"{task}, {robots} robots, {steps} steps", "f_c")
        lines += [f"![f_c against loss: {task}, {robots} robots](figures/{name})", ""]
    return lines


def _sort_key(condition: tuple) -> tuple:
    task = condition[0]
    return (TASK_ORDER.index(task) if task in TASK_ORDER else len(TASK_ORDER), *condition)


def analyze(root: Path, out: Path | None = None) -> Path:
    """Analyse every finished run under root; write the report into `out` (default root/report).

    Writes measures.csv, tests.csv, figures/*.png and report.md; returns the
    path of report.md. Raises FileNotFoundError when root holds no usable run.
    """
    root = Path(root)
    out = Path(out) if out is not None else root / "report"
    runs, skipped = load_runs(root)
    if not runs:
        raise FileNotFoundError(f"no finished run (a directory with summary.json) under {root}")
    rows, targets = measure_rows(runs)
    selections = _ordered([r.selection for r in runs], SELECTION_ORDER)
    tests = compare_selections(rows, MEASURES, CONDITION_KEYS, selections)

    figure_dir = out / "figures"
    figure_dir.mkdir(parents=True, exist_ok=True)
    for old in figure_dir.glob("*.png"):  # figures of an earlier analysis, maybe other conditions
        if old.name.startswith(("fitness_", "measures_", "loss_")):
            old.unlink()
    _write_csv(out / "measures.csv", MEASURE_COLUMNS, rows)
    _write_csv(out / "tests.csv", TEST_COLUMNS, tests)

    conditions = sorted({run.key(CONDITION_KEYS) for run in runs}, key=_sort_key)
    varying = {k for i, k in enumerate(CONDITION_KEYS) if len({c[i] for c in conditions}) > 1}
    lines = ["# swarmevo experiment report", "",
             f"{len(runs)} finished runs found under `{root}`, "
             f"{len(conditions)} condition(s) (task, robots, steps, loss).", ""]
    if skipped:
        lines += [f"Skipped {len(skipped)} run(s):", ""] + [f"- {s}" for s in skipped] + [""]
    lines += _settings_section(runs) + _method_notes(rows)
    lines += ["## Targets", ""] + _table(
        ["task", "robots", "highest F_s", "f_t (80 %)"],
        [[*key, f_t / TARGET_FRACTION, f_t]
         for key, f_t in sorted(targets.items(), key=lambda kv: _sort_key(kv[0]))])
    for condition in conditions:
        members = [r for r in rows if tuple(r[k] for k in CONDITION_KEYS) == condition]
        in_condition = [run for run in runs if run.key(CONDITION_KEYS) == condition]
        condition_tests = [t for t in tests if tuple(t[k] for k in CONDITION_KEYS) == condition]
        names = _draw_condition(condition, members, in_condition, condition_tests, figure_dir,
                                _slug(condition, varying))
        lines += _condition_section(condition, members, condition_tests, names)
    if "loss" in varying:
        lines += _loss_section(rows, figure_dir, varying)
    lines += ["## Files", "", "- `measures.csv`: one row per run (f_t of its task alongside).",
              "- `tests.csv`: one row per condition, measure and pair of selection methods.",
              "- `figures/`: the PNG figures above.", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report


def main(argv: list[str]) -> int:
    """`swarmevo analyze DIR [--out REPORT_DIR]`: exit 0, or 2 when DIR holds no finished run."""
    parser = argparse.ArgumentParser(prog="swarmevo analyze", description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="directory holding run directories (any depth)")
    parser.add_argument("--out", type=Path, default=None,
                        help="directory for report.md, measures.csv, tests.csv, figures/ "
                             "(default: DIR/report)")
    args = parser.parse_args(argv)
    if not args.dir.is_dir():
        print(f"swarmevo analyze: DIR: {args.dir} is not a directory", file=sys.stderr)
        return 2
    try:
        report = analyze(args.dir, args.out)
    except FileNotFoundError as error:
        print(f"swarmevo analyze: DIR: {error}", file=sys.stderr)
        return 2
    print(report)
    return 0
