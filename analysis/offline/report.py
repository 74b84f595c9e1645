"""`swarmevo analyze DIR`: measures, tests, figures and report.md for every finished run under DIR.

A finished run is a directory holding summary.json (written last by the runner); its config.toml
says what it ran. Runs are grouped into conditions: runs that are comparable, that is, of the
same task, swarm size, run length, loss and value of every other config key that varies among the
runs (the seed, the selection method and keys that never change a run's records aside). Within a
condition every run is cut to one generation horizon, the condition's target f_t is taken, and
the selection methods are compared.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from swarmevo.analysis.offline import figures, lineage, pressure
from swarmevo.analysis.offline.measures import MEASURES, TARGET_FRACTION, WINDOW_PERCENT, run_measures, target
from swarmevo.analysis.offline.stats import (
    ALPHA,
    EXACT_MAX,
    LEVEL_MEASURES,
    PERMUTATION_RESAMPLES,
    PERMUTATION_SEED,
    TIE_SHARE,
    compare_levels,
    compare_selections,
)
from swarmevo.analysis.rundir import RunDirectory
from swarmevo.robot.config import RobotConfig
from swarmevo.shared import selection, tasks
from swarmevo.shared.runconfig import NEUTRAL_KEYS

BASE_KEYS = {"task": "run.task", "robots": "run.robots", "steps": "run.steps", "loss": "comms.loss"}
"""The columns every condition has, and the config keys they come from."""
NOT_CONDITIONS = {"run.seed", "run.selection", *NEUTRAL_KEYS}
"""Keys that never make two runs incomparable."""
RUN_COLUMNS = ("selection", "seed", "run", "generations", "horizon", "f_t", *MEASURES, "f_0",
               "reached")
TEST_COLUMNS = ("measure", "selection_a", "selection_b", "n_a", "n_b", "U", "A12", "p_value",
                "p_method", "p_holm", "significant")
LEVEL_COLUMNS = ("varied", "level_a", "level_b", "selection", "measure", "n_a", "n_b", "U", "A12",
                 "p_value", "p_method", "p_holm", "significant")
PRESSURE_COLUMNS = ("selection", "selections", "n_mean", "n_median", "n_q1", "n_q3", "n1_share",
                    "own_kept", "own_chance", "best_promised", "best_realised", "rank_promised",
                    "rank_realised")
SELECTION_COLUMNS = ("selection", *lineage.MEAN_COLUMNS)
BEHAVIOUR_COLUMNS = ("selection", "run", "descriptor", "first", "last")
BEHAVIOUR_SHOWN = ("backward", "flip_rate", "mean_abs_vr", "path", "reached")
"""The descriptors report.md's behaviour table shows (behaviour.csv has them all)."""
TABLE_DIGITS = 6
"""Significant digits of selection.csv's and behaviour.csv's floats."""
SMOOTH = 9
"""Generations in the moving mean of the selection figures."""


@dataclass(frozen=True)
class Run:
    """One finished run: where it is, what it ran (every config key), its F_s series."""

    path: str
    directory: Path
    selection: str
    seed: int
    settings: dict[str, object]
    swarm_fitness: np.ndarray

    def value(self, column: str) -> object:
        """A condition column's value: a base column or a dotted config key."""
        return self.settings.get(BASE_KEYS.get(column, column))


def find_runs(root: Path) -> list[Path]:
    """Every run directory under root (any depth): those holding summary.json."""
    return [run_dir.path for run_dir in RunDirectory.find(root)]


def _flatten(nested: dict, prefix: str = "") -> dict[str, object]:
    flat: dict[str, object] = {}
    for key, value in nested.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def load_run(path: Path, root: Path) -> Run:
    """Read one run directory, its config through the validator (a key an older version did not
    write has its default); raises (OSError, ValueError, KeyError) if it is unreadable."""
    run_dir = RunDirectory(path)
    settings = _flatten(run_dir.config().to_dict())
    summary = json.loads(run_dir.summary_file.read_text())
    return Run(path=path.relative_to(root).as_posix() or ".", directory=path,
               selection=str(settings["run.selection"]), seed=int(settings["run.seed"]),
               settings=settings,
               swarm_fitness=np.asarray(summary["swarm_fitness"], dtype=float))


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


def condition_keys(runs: list[Run]) -> tuple[str, ...]:
    """The base columns, then every other config key whose value differs among the runs."""
    keys = {k for run in runs for k in run.settings}
    extra = sorted(k for k in keys - NOT_CONDITIONS - set(BASE_KEYS.values())
                   if len({repr(run.settings.get(k)) for run in runs}) > 1)
    return (*BASE_KEYS, *extra)


def _ordered(values, order) -> list:
    return sorted(set(values), key=lambda v: (order.index(v) if v in order else len(order), v))


def _sort_key(condition: tuple) -> tuple:
    """Tasks in their registered order, then every column's value: numbers by size (40 before
    160), anything else by its repr."""
    order = tuple(tasks.TASKS)
    task = condition[0]
    values = [(0, v, "") if isinstance(v, int | float) else (1, 0, repr(v)) for v in condition]
    return (order.index(task) if task in order else len(order), *values)


@dataclass
class Condition:
    """Comparable runs: their shared horizon G and target f_t."""

    key: tuple
    runs: list[Run]
    horizon: int
    f_t: float
    robot: RobotConfig

    def series(self, run: Run) -> np.ndarray:
        return run.swarm_fitness[:self.horizon]


def conditions_of(runs: list[Run], keys: tuple[str, ...], horizon: int | None
                  ) -> tuple[list[Condition], list[str]]:
    """Group the runs; cut each group to one horizon (its smallest G, or `horizon`: runs with
    fewer complete generations are left out) and take its target over the cut series."""
    groups: dict[tuple, list[Run]] = {}
    for run in runs:
        groups.setdefault(tuple(run.value(k) for k in keys), []).append(run)
    conditions, skipped = [], []
    for key in sorted(groups, key=_sort_key):
        members = groups[key]
        if horizon is not None:
            skipped += [f"`{r.path}`: {r.swarm_fitness.size} generations, fewer than the horizon "
                        f"{horizon}" for r in members if r.swarm_fitness.size < horizon]
            members = [r for r in members if r.swarm_fitness.size >= horizon]
            if not members:
                continue
        g = horizon if horizon is not None else min(r.swarm_fitness.size for r in members)
        robot = RobotConfig(**{k.split(".", 1)[1]: v for k, v in members[0].settings.items()
                               if k.startswith("robot.")})
        conditions.append(Condition(key, members, g, target([r.swarm_fitness[:g] for r in members]),
                                    robot))
    return conditions, skipped


def measure_rows(conditions: list[Condition], keys: tuple[str, ...]) -> list[dict[str, object]]:
    """measures.csv: one row per run, measured over its condition's horizon against its f_t."""
    rows = []
    for c in conditions:
        labels = dict(zip(keys, c.key, strict=True))
        for run in c.runs:
            rows.append({**labels, "selection": run.selection, "seed": run.seed, "run": run.path,
                         "generations": int(run.swarm_fitness.size), "horizon": c.horizon,
                         "f_t": c.f_t, **run_measures(c.series(run), c.f_t)})
    return rows


def _write_csv(path: Path, columns: tuple[str, ...], rows: list[dict[str, object]],
               digits: int | None = None) -> None:
    """A CSV of `rows`; with `digits`, floats to that many significant digits (for the long
    per-generation tables, whose full precision would only make them large)."""
    if digits is not None:
        rows = [{k: float(f"{v:.{digits}g}") if isinstance(v, float) else v for k, v in r.items()}
                for r in rows]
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


def _label(key: str, value: object) -> str:
    text = f"{value:g}" if isinstance(value, float) else str(value).lower() \
        if isinstance(value, bool) else str(value)
    return f"{key}-{text}"


def _slug(key: tuple, keys: tuple[str, ...], varying: set[str]) -> str:
    return "_".join([str(key[0])] + [_label(k, v) for k, v in zip(keys[1:], key[1:], strict=True)
                                     if k in varying])


def _title(key: tuple, keys: tuple[str, ...]) -> str:
    labels = dict(zip(keys, key, strict=True))
    extra = [f"{k} = {_fmt(v)}" for k, v in labels.items() if k not in BASE_KEYS]
    return ", ".join([f"{labels['task']}, {labels['robots']} robots, {labels['steps']} steps, "
                      f"loss {labels['loss']:g}", *extra])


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


def _method_notes(keys: tuple[str, ...], horizon: int | None, lineage_notes: bool = False
                  ) -> list[str]:
    cut = (f"the configured horizon G = {horizon} (runs with fewer complete generations are left "
           "out)" if horizon is not None else "the smallest G of the condition's runs")
    return [
        "## How the measures are computed", "",
        "- A **condition** is a group of comparable runs: same " + ", ".join(
            f"`{k}`" for k in keys) + " (the keys that vary among these runs; the seed and the "
        "selection method aside). Every statement below is per condition.",
        "- Per run, F_s(g) is the sum of each robot's fitness in its own g-th generation, over the "
        "generations **every robot completed** (summary.json's `swarm_fitness`). Runs end with "
        f"slightly different numbers of them, so every run of a condition is cut to one horizon: "
        f"{cut}. The horizon of each condition is in the table of targets.",
        "- Generations are numbered from 0. The f_c window starts at generation "
        f"floor({WINDOW_PERCENT} G / 100) (G = 250: generations 230 to 249, the last 8 %); "
        "f_c is the mean F_s over the window, f_b is F_s at its first generation.",
        f"- f_t is {TARGET_FRACTION:.0%} of the highest F_s over the condition's runs of every "
        "method, within the horizon; it is never pooled across conditions. g_f is the first "
        "generation with F_s >= f_t, or G - 1 if the run never reaches it; "
        "f_a = sum over g of max(0, F_s(g) - f_t).",
        "- Beside the study's four measures: f_0, the mean F_s over as many first generations as "
        "the f_c window holds (f_c > f_0: the run learned), and how many runs reach f_t at all.",
        "- Median curves: median and inter-quartile band over a method's runs, per generation, "
        "up to the horizon.",
        "- Tests: two-sided Mann-Whitney U (scipy.stats.mannwhitneyu) for every pair of selection "
        f"methods, per condition and measure; significant when the raw p < {ALPHA:g}, as in the "
        "study. The p-value is by permutation (scipy's PermutationMethod, "
        f"{PERMUTATION_RESAMPLES:,} resamples, seed {PERMUTATION_SEED}) when one value makes up "
        f"more than {TIE_SHARE:.0%} of the pooled sample, exact when one sample has at most "
        f"{EXACT_MAX} runs and no value is tied, asymptotic (normal approximation with tie and "
        "continuity correction) otherwise; tests.csv names the method of each test. A12 is the "
        "Vargha-Delaney effect size of the first method over the second (0.5: no effect; 0.71 "
        "and 0.29 mark large effects). tests.csv also gives U and Holm's adjustment of the six "
        "pairs of a condition and measure (`p_holm`).",
        *(_LINEAGE_NOTES if lineage_notes else ()),
        "",
    ]


_LINEAGE_NOTES = (
    "- Selection from lineage (runs whose generations.csv has `parent_generation`; "
    "analysis/offline/lineage.py holds the definitions): an individual is one robot's "
    "generation, cohort g the individuals of generation g. Its offspring count w is the number "
    "of rows that name it as parent; w = w_own + w_spread, w_own = 1 when the robot kept its own "
    "genome (retention), w_spread its offspring in other robots. From pools.csv, w_env = the sum "
    "over the pools holding it of 1 / the pool's size, the offspring a choice blind to fitness "
    "would give it (environment-driven: meeting listeners, keeping its place in its own pool), "
    "and w_task = w - w_env, what the choice by fitness adds. Per cohort and value z, Price's "
    "equation mean(w) Δz = cov(w, z) + E(w δz) (δz: the mean z of an individual's offspring minus "
    "its own) splits the change Δz of the mean into selection S = cov(w, z) / mean(w) and "
    "transmission T = Δz - S; S = S_own + S_spread = S_env + S_task, each part the covariance of "
    "its w with z over mean(w) (population covariances). z is fitness, each behaviour descriptor "
    "and `reached` (how many other robots' pools held the individual). Cohorts 0 to G - 3 (their "
    "offspring are all recorded); selection.csv and the tables give the mean over a method's "
    "runs, the tables over the cohorts too, and a part's share is its mean over the mean S.",
)


def _condition_section(c: Condition, keys, members, tests, press, selected, figure_names
                       ) -> list[str]:
    selections = _ordered([r["selection"] for r in members], selection.names())
    generations = [r["generations"] for r in members]
    lines = [f"## {_title(c.key, keys)}", "",
             f"{len(members)} runs; generations per run {min(generations)} to {max(generations)}, "
             f"cut to the horizon G = {c.horizon}; target f_t = {c.f_t:.4g}.", "",
             "Measures, median [Q1, Q3]:", ""]
    lines += _table(["selection", "runs", *MEASURES, "f_0", "reach f_t", "f_c > f_0"], [
        [s, sum(r["selection"] == s for r in members),
         *(_quartiles([r[m] for r in members if r["selection"] == s]) for m in (*MEASURES, "f_0")),
         sum(r["reached"] for r in members if r["selection"] == s),
         sum(r["f_c"] > r["f_0"] for r in members if r["selection"] == s)]
        for s in selections])
    lines += [f"Mann-Whitney U tests, two-sided p (A12 of the first method) per pair and measure; "
              f"**n.s.** = not significant at p < {ALPHA:g}:", ""]
    pairs = list(dict.fromkeys((t["selection_a"], t["selection_b"]) for t in tests))
    cells = {(t["selection_a"], t["selection_b"], t["measure"]):
             f"{t['p_value']:.3g} ({t['A12']:.2f})" + ("" if t["significant"] else " **n.s.**")
             for t in tests}
    lines += _table(["pair", *MEASURES],
                    [[f"{a} vs {b}", *(cells.get((a, b, m), "") for m in MEASURES)]
                     for a, b in pairs])
    if press:
        lines += _pressure_table(press)
    lines += _selection_table(selected, len(c.runs))
    lines += _behaviour_table(selected)
    for caption, name in figure_names:
        lines += [f"![{caption}](figures/{name})", ""]
    return lines


def _pressure_table(rows: list[dict[str, object]]) -> list[str]:
    lines = ["Selection pressure: n is the local population size at selection (own genome "
             "included); P(best) the share of selections that chose a fittest entry, E[rank] the "
             "mean normalised rank of the chosen entry (0 best, 1 worst), each as the operator's "
             "formula promises at the sizes that occurred and as the runs realised it "
             "(`chosen_rank` in generations.csv); the own genome's share against 1/n, what chance "
             "gives. Selections with n = 1 are left out of every share but their own.", ""]
    return lines + _table(
        ["selection", "selections", "n median [Q1, Q3]", "share n = 1", "own kept",
         "own by chance", "P(best) formula", "P(best) realised", "E[rank] formula",
         "E[rank] realised"],
        [[r["selection"], r["selections"], f"{r['n_median']:g} [{r['n_q1']:g}, {r['n_q3']:g}]",
          r["n1_share"], r["own_kept"], r["own_chance"], r["best_promised"], r["best_realised"],
          r["rank_promised"], r["rank_realised"]] for r in rows])


class Lineages(NamedTuple):
    """A condition's selection from lineage: per method, the mean over its runs of every cohort's
    decomposition (lineage.condition_means) and how many runs it has; how many runs have no
    lineage records, and why those whose records cannot be read were left out."""

    means: dict[str, list[dict]]
    runs: dict[str, int]
    missing: int
    unreadable: list[str]
    behaviour: dict[str, list[tuple[str, dict[str, tuple[float, float]]]]]


def _selection_table(chosen: Lineages, total: int) -> list[str]:
    """Per method: the mean over cohorts of S, T and the parts of S on fitness, with their shares;
    one line instead when no run of the condition has lineage records."""
    means, runs, missing, unreadable, _ = chosen
    if missing == total:
        return ["Selection from lineage: the runs have no lineage records (generations.csv "
                "without `parent_generation`).", ""]
    notes = [f"{missing} of {total} runs have no lineage records and are left out."] if missing \
        else []
    if unreadable:
        notes.append(f"{len(unreadable)} of {total} runs have unreadable lineage records and are "
                     f"left out, e.g. {unreadable[0]}.")
    notes = [x for note in notes for x in (note, "")]
    if not means:
        decomposed = sum(runs.values())
        head = (f"no cohort of the {decomposed} runs with lineage records has every offspring "
                "recorded (it takes 3 complete generations)" if decomposed
                else "no run's lineage records could be read")
        return [f"Selection from lineage: {head}.", ""] + notes
    lines = ["Selection on fitness from lineage (Price decomposition; selection.csv, z = fitness): "
             "the mean over cohorts of Δf, S, T and the parts of S: environment-driven (S_env, "
             "what a choice blind to fitness gives) against task-driven (S_task), and retention "
             "(S_own) against spread (S_spread); each part's share of S in brackets.", ""]
    rows = []
    for s, table in means.items():
        share = lineage.shares(table)
        if share:
            rows.append([s, runs[s], share["cohorts"], share["dz"], share["S"], share["T"],
                         *(f"{_fmt(share[c])} ({share[c + '_share']:.0%})"
                           for c in ("S_env", "S_task", "S_own", "S_spread"))])
    lines += _table(["selection", "runs", "cohorts", "Δf", "S", "T", "S_env", "S_task", "S_own",
                     "S_spread"], rows)
    return lines + notes


def _selections(c: Condition, selections: list[str]) -> Lineages:
    """Read every run's lineage and decompose its cohorts up to the condition's horizon - 3."""
    by_method: dict[str, list[lineage.Selection]] = {}
    behaviour: dict[str, list[tuple[str, dict[str, tuple[float, float]]]]] = {}
    missing, unreadable = 0, []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # a run whose generations.csv has no rows
        for run in c.runs:
            try:
                lin = lineage.read_lineage(run.directory)
            except ValueError as error:  # a malformed generations.csv or pools.csv
                unreadable.append(f"`{run.path}`: {error}")
                continue
            if lin is None:
                missing += 1
            else:
                by_method.setdefault(run.selection, []).append(
                    lineage.selection(lin, c.horizon - 3))
                behaviour.setdefault(run.selection, []).append(
                    (run.path, lineage.behaviour(lin, c.horizon)))
    means = {s: lineage.condition_means(by_method[s]) for s in selections if s in by_method}
    return Lineages({s: table for s, table in means.items() if table},
                    {s: len(runs) for s, runs in by_method.items()}, missing, unreadable,
                    {s: behaviour[s] for s in selections if s in behaviour})


def _behaviour_table(chosen: Lineages) -> list[str]:
    """Per method: the median over runs of each shown descriptor over the first and the last
    generations (the f_0 and f_c windows); nothing without lineage."""
    shown = [d for d in BEHAVIOUR_SHOWN if any(d in b for runs in chosen.behaviour.values()
                                               for _, b in runs)]
    if not shown:
        return []
    rows = []
    for s, runs in chosen.behaviour.items():
        cells = []
        for d in shown:
            first = [b[d][0] for _, b in runs if d in b]
            last = [b[d][1] for _, b in runs if d in b]
            cells.append(f"{_fmt(float(np.median(first)))} → {_fmt(float(np.median(last)))}"
                         if first else "")
        rows.append([s, len(runs), *cells])
    return ["Behaviour, first generations → last (the f_0 and f_c windows; median over runs of "
            "the swarm's mean; behaviour.csv has every run):", ""] + _table(
        ["selection", "runs", *shown], rows)


def _draw_selection(chosen: Lineages, title: str, figure_dir: Path, slug: str
                    ) -> list[tuple[str, str]]:
    """The figure of S and T on fitness per generation, one line per method; none without
    lineage."""
    series = {}
    for s, table in chosen.means.items():
        picked = [r for r in table if r["z"] == "fitness"]
        if picked:
            columns = [np.array([r[c] for r in picked], dtype=float) for c in ("generation", "S", "T")]
            series[f"{s} (n={chosen.runs[s]})"] = tuple(columns)
    if not series:
        return []
    name = f"selection_{slug}.png"
    figures.selection_curves(series, figure_dir / name, f"Selection and transmission of fitness: "
                             f"{title}", SMOOTH)
    return [("selection S and transmission T of fitness per generation", name)]


def _pressures(c: Condition, selections: list[str]) -> dict[str, pressure.Pressure]:
    by_method: dict[str, list[np.ndarray]] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # a run whose generations.csv has no rows
        for run in c.runs:
            table = pressure.read_selections(RunDirectory(run.directory).generations_file,
                                             c.horizon)
            if table is not None:
                by_method.setdefault(run.selection, []).append(table)
    return {s: pressure.Pressure.of(by_method[s]) for s in selections if s in by_method}


def _draw_condition(c: Condition, keys, members, tests, press, figure_dir, slug
                    ) -> list[tuple[str, str]]:
    selections = _ordered([r["selection"] for r in members], selection.names())
    series = {s: [c.series(run) for run in c.runs if run.selection == s] for s in selections}
    curves, boxes = f"fitness_{slug}.png", f"measures_{slug}.png"
    title = _title(c.key, keys)
    figures.fitness_curves(series, figure_dir / curves, f"Median $F_s$: {title}")
    values = {m: {s: [r[m] for r in members if r["selection"] == s] for s in selections}
              for m in MEASURES}
    not_significant = {m: [(t["selection_a"], t["selection_b"]) for t in tests
                           if t["measure"] == m and not t["significant"]] for m in MEASURES}
    figures.measure_boxes(values, not_significant, figure_dir / boxes,
                          f"{title} (brackets: not significantly different)")
    names = [("median swarm fitness per generation", curves), ("measures per method", boxes)]
    if any(p.sizes.size for p in press.values()):
        name = f"pressure_{slug}.png"
        top = max(int(p.sizes.max()) for p in press.values() if p.sizes.size)
        at = np.arange(2, max(top, 2) + 1)
        realised, promised = {}, {}
        for s, p in press.items():
            count, share = p.by_size(at)
            realised[s] = (at, np.where(count >= 20, share, np.nan))
            promised[s] = np.array([(pressure.promised(s, int(n), c.robot) or (np.nan,))[0]
                                    for n in at])
        figures.pressure_by_size({s: p.sizes for s, p in press.items()}, realised, promised,
                                 figure_dir / name, f"Selection pressure: {title}")
        names.append(("local population sizes and the pressure realised", name))
    return names


def _level_table(tests: list[dict[str, object]], members: list[dict]) -> list[str]:
    """One row per method, measure and pair of levels: both medians, A12, p."""
    def median(key, level, s, m):
        return float(np.median([r[m] for r in members if r["selection"] == s and r[key] == level]))
    rows = []
    for t in tests:
        s, m = t["selection"], t["measure"]
        rows.append([s, m, f"{_fmt(t['level_a'])} vs {_fmt(t['level_b'])}",
                     median(t["varied"], t["level_a"], s, m),
                     median(t["varied"], t["level_b"], s, m), t["A12"],
                     t["p_value"], "yes" if t["significant"] else "no"])
    return _table(["selection", "measure", "levels", "median a", "median b", "A12 (a > b)", "p",
                   f"p < {ALPHA:g}"], rows)


POOL_PANELS = {"n1_share": "P(n = 1)", "n_mean": "mean n",
               "best_realised": "P(best) realised", "S": "S (fitness, per cohort)"}
"""What the pools figure against a varied key shows, per method and level."""


def _pools_by_level(key, levels, members, keys, pools) -> dict[str, dict[object, dict]]:
    """Per method and level: its condition's pressure row with the lineage S and T beside it."""
    out: dict[str, dict[object, dict]] = {}
    for v in levels:
        at = [r for r in members if r[key] == v]
        condition = tuple(at[0][k] for k in keys)
        for s, row in pools.get(condition, {}).items():
            out.setdefault(s, {})[v] = row
    return out


def _pool_table(key, levels, members, by_level) -> list[str]:
    """One row per method and level: runs, pools, pressure realised, f_c, f_0, and S and T (reach
    f_t is left out: each level has its own target)."""
    rows = []
    for s, at in by_level.items():
        for v in levels:
            if v not in at:
                continue
            row, runs = at[v], [r for r in members if r["selection"] == s and r[key] == v]
            rows.append([s, v, len(runs), row["n_mean"],
                         f"{_fmt(row['n_median'])} [{_fmt(row['n_q1'])}, {_fmt(row['n_q3'])}]",
                         row["n1_share"], row["best_realised"], row["rank_realised"],
                         float(np.median([r["f_c"] for r in runs])),
                         float(np.median([r["f_0"] for r in runs])),
                         row.get("S", "—"), row.get("T", "—")])
    return _table(["selection", key, "runs", "n mean", "n median [Q1, Q3]", "P(n = 1)",
                   "P(best) realised", "E[rank] realised", "f_c median", "f_0 median", "S", "T"],
                  rows)


def _against_sections(rows, keys, varying, selections, figure_dir, pools
                      ) -> tuple[list[str], list[dict[str, object]]]:
    """For each key that varies: each measure against its levels, one line per method, and the
    levels tested against each other, for every combination of the other condition columns;
    then the pools, the pressure realised and the lineage S and T against the same levels.
    `pools[condition][method]` is the condition's pressure row with S and T where lineage
    records exist."""
    lines, level_tests = [], []
    for key in [k for k in keys[1:] if k in varying]:
        others = [k for k in keys if k != key]
        groups: dict[tuple, list[dict]] = {}
        for r in rows:
            groups.setdefault(tuple(r[k] for k in others), []).append(r)
        made = []
        for group in sorted(groups, key=_sort_key):
            members = groups[group]
            levels = _ordered([r[key] for r in members], [])
            if len(levels) < 2:
                continue
            methods = _ordered([r["selection"] for r in members], selection.names())
            points = {m: {s: {v: [r[m] for r in members if r["selection"] == s and r[key] == v]
                              for v in levels
                              if any(r["selection"] == s and r[key] == v for r in members)}
                          for s in methods} for m in MEASURES}
            labels = dict(zip(others, group, strict=True))
            slug = "_".join([str(labels["task"])] + [_label(k, v) for k, v in labels.items()
                                                     if k in varying and k != "task"])
            name = f"against_{key}_{slug}.png"
            title = ", ".join(f"{k} {_fmt(v)}" for k, v in labels.items()
                              if k == "task" or k in varying)
            figures.measures_against(points, figure_dir / name, title, key)
            ordered = sorted(members, key=lambda r: levels.index(r[key]))
            tests = compare_levels(ordered, key, keys, selections)
            level_tests += tests
            by_level = _pools_by_level(key, levels, members, keys, pools)
            pool_name = f"pools_against_{key}_{slug}.png"
            figures.pools_against({panel: {s: {v: at[v][panel] for v in levels if v in at
                                               and panel in at[v]}
                                           for s, at in by_level.items()}
                                   for panel in POOL_PANELS},
                                  POOL_PANELS, figure_dir / pool_name, title, key)
            made.append([f"![measures against {key}: {title}](figures/{name})", "",
                         f"Levels of `{key}` against each other, {title}:", "",
                         *_level_table(tests, members),
                         f"Pools, pressure and selection against `{key}`, {title}: the local "
                         "population size n (mean, median and quartiles) and P(n = 1) over every "
                         "selection; P(best) and "
                         "E[rank] as realised, over the selections with n > 1; f_c and f_0 "
                         "medians over runs; S and T the lineage mean over cohorts (z = fitness; "
                         "— where the runs have no lineage records).", "",
                         *_pool_table(key, levels, members, by_level),
                         f"![pools, pressure and selection against {key}: {title}]"
                         f"(figures/{pool_name})", ""])
        if made:
            lines += [f"## Measures against `{key}`", "",
                      "Median and inter-quartile range over runs, per selection method and level. "
                      "Each level is its own condition, with its own horizon and target, so g_f "
                      "and f_a are measured against that level's f_t; the tables test the levels "
                      f"against each other on {' and '.join(LEVEL_MEASURES)} only, which do not "
                      "depend on a target (two-sided Mann-Whitney, per method; levels.csv).", ""]
            lines += [x for block in made for x in block]
    return lines, level_tests


FIGURE_PREFIXES = ("fitness_", "measures_", "loss_", "pressure_", "against_", "selection_",
                   "pools_")


def analyze(root: Path, out: Path | None = None, horizon: int | None = None) -> Path:
    """Analyse every finished run under root; write the report into `out` (default root/report).

    Writes measures.csv, tests.csv, pressure.csv, selection.csv (runs with lineage records
    only), figures/*.png and report.md; returns the path of report.md. `horizon` cuts every run
    to that many generations (default: per condition, its smallest). Raises FileNotFoundError
    when root holds no usable run.
    """
    root = Path(root)
    out = Path(out) if out is not None else root / "report"
    runs, skipped = load_runs(root)
    if not runs:
        why = (f"{len(skipped)} run(s) found, none usable, e.g. {skipped[0]}" if skipped
               else "no finished run (a directory with summary.json)")
        raise FileNotFoundError(f"{why} under {root}")
    keys = condition_keys(runs)
    conditions, cut = conditions_of(runs, keys, horizon)
    skipped += cut
    if not conditions:
        raise FileNotFoundError(f"no run under {root} reaches the horizon {horizon}")
    rows = measure_rows(conditions, keys)
    selections = _ordered([r["selection"] for r in rows], selection.names())
    tests = compare_selections(rows, MEASURES, keys, selections)

    figure_dir = out / "figures"
    figure_dir.mkdir(parents=True, exist_ok=True)
    for old in figure_dir.glob("*.png"):  # figures of an earlier analysis, maybe other conditions
        if old.name.startswith(FIGURE_PREFIXES):
            old.unlink()
    varying = {k for i, k in enumerate(keys) if len({repr(c.key[i]) for c in conditions}) > 1}
    selected = [_selections(c, _ordered([r.selection for r in c.runs], selection.names()))
                for c in conditions]
    lines = ["# swarmevo experiment report", "",
             f"{len(rows)} finished runs found under `{root}`, {len(conditions)} condition(s).", ""]
    if skipped:
        lines += [f"Skipped {len(skipped)} run(s):", ""] + [f"- {s}" for s in skipped] + [""]
    lines += _settings_section([r for c in conditions for r in c.runs])
    lines += _method_notes(keys, horizon, any(chosen.means for chosen in selected))
    lines += ["## Horizons and targets", ""] + _table(
        ["condition", "runs", "horizon G", "highest F_s", "f_t (80 %)"],
        [[_title(c.key, keys), len(c.runs), c.horizon, c.f_t / TARGET_FRACTION, c.f_t]
         for c in conditions])
    pressure_rows, selection_rows, behaviour_rows = [], [], []
    pools: dict[tuple, dict[str, dict]] = {}
    for c, chosen in zip(conditions, selected, strict=True):
        labels = dict(zip(keys, c.key, strict=True))
        members = [r for r in rows if tuple(r[k] for k in keys) == c.key]
        condition_tests = [t for t in tests if tuple(t[k] for k in keys) == c.key]
        press = _pressures(c, _ordered([r.selection for r in c.runs], selection.names()))
        summaries = [{**labels, "selection": s, **p.summary(s, c.robot)} for s, p in press.items()]
        pressure_rows += summaries
        pools[c.key] = {row["selection"]: {**row, **{k: v for k, v in
                                                    lineage.shares(chosen.means.get(
                                                        row["selection"], [])).items()
                                                    if k in ("S", "T")}}
                        for row in summaries}
        slug = _slug(c.key, keys, varying)
        names = _draw_condition(c, keys, members, condition_tests, press, figure_dir, slug)
        names += _draw_selection(chosen, _title(c.key, keys), figure_dir, slug)
        selection_rows += [{**labels, "selection": s, **row} for s, table in chosen.means.items()
                           for row in table]
        behaviour_rows += [{**labels, "selection": s, "run": str(path), "descriptor": d,
                            "first": first, "last": last}
                           for s, runs in chosen.behaviour.items() for path, b in runs
                           for d, (first, last) in b.items()]
        lines += _condition_section(c, keys, members, condition_tests, summaries, chosen, names)
    against, level_tests = _against_sections(rows, keys, varying, selections, figure_dir,
                                              pools)
    lines += against
    _write_csv(out / "measures.csv", (*keys, *RUN_COLUMNS), rows)
    _write_csv(out / "tests.csv", (*keys, *TEST_COLUMNS), tests)
    _write_csv(out / "pressure.csv", (*keys, *PRESSURE_COLUMNS), pressure_rows)
    if level_tests:
        _write_csv(out / "levels.csv", (*keys, *LEVEL_COLUMNS), level_tests)
    else:  # of an earlier analysis with a varied key
        (out / "levels.csv").unlink(missing_ok=True)
    if selection_rows:
        _write_csv(out / "selection.csv", (*keys, *SELECTION_COLUMNS), selection_rows,
                   digits=TABLE_DIGITS)
    else:  # of an earlier analysis of runs with lineage records
        (out / "selection.csv").unlink(missing_ok=True)
    if behaviour_rows:
        _write_csv(out / "behaviour.csv", (*keys, *BEHAVIOUR_COLUMNS), behaviour_rows,
                   digits=TABLE_DIGITS)
    else:
        (out / "behaviour.csv").unlink(missing_ok=True)
    lines += ["## Files", "",
              "- `measures.csv`: one row per run (its condition's horizon and f_t alongside).",
              "- `tests.csv`: one row per condition, measure and pair of selection methods.",
              "- `pressure.csv`: one row per condition and method: population sizes, and the "
              "selection pressure the formula promises and the runs realised.",
              *(["- `levels.csv`: one row per varied key, group of the other columns, method, "
                 "measure and pair of levels."] if level_tests else []),
              *(["- `selection.csv`: one row per condition, method, generation (cohort) and z: the "
                 "mean over the method's runs of the Price decomposition of selection from "
                 "lineage (`runs`: how many runs have that cohort)."] if selection_rows else []),
              *(["- `behaviour.csv`: one row per run and behaviour descriptor: its swarm mean "
                 "over the first and the last generations (the f_0 and f_c windows)."]
                if behaviour_rows else []),
              "- `figures/`: the PNG figures above.", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report


def main(argv: list[str]) -> int:
    """`swarmevo analyze DIR [--out REPORT_DIR] [--horizon G]`: exit 0, or 2 when DIR holds no
    finished run."""
    parser = argparse.ArgumentParser(prog="swarmevo analyze", description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="directory holding run directories (any depth)")
    parser.add_argument("--out", type=Path, default=None,
                        help="directory for report.md, measures.csv, tests.csv, pressure.csv, "
                             "selection.csv, figures/ (default: DIR/report)")
    parser.add_argument("--horizon", type=int, default=None, metavar="G",
                        help="cut every run to its first G generations (default: each condition's "
                             "smallest number of complete generations)")
    args = parser.parse_args(argv)
    if not args.dir.is_dir():
        print(f"swarmevo analyze: DIR: {args.dir} is not a directory", file=sys.stderr)
        return 2
    if args.horizon is not None and args.horizon < 1:
        print(f"swarmevo analyze: --horizon: {args.horizon} is not allowed; allowed: an integer "
              ">= 1", file=sys.stderr)
        return 2
    try:
        report = analyze(args.dir, args.out, args.horizon)
    except FileNotFoundError as error:
        print(f"swarmevo analyze: DIR: {error}", file=sys.stderr)
        return 2
    print(report)
    return 0
