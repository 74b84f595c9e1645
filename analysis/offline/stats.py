"""Pairwise comparison of selection methods: two-sided Mann-Whitney U tests and effect sizes.

For one condition (a group of comparable runs) and one measure, every pair of selection methods
is tested; a difference is significant when the raw two-sided p < ALPHA (the 1 % level, i.e. 99 %
confidence), as in the study. Beside it: the Vargha-Delaney A12 effect size, the p-value method
scipy used, and Holm's step-down adjustment of the condition's and measure's pairs.

How p is computed (`p_method`), a rule fixed before it was applied to any study's data:

- "permutation" when the most common value makes up more than half of the pooled sample (TIE_SHARE).
  This happens to g_f and f_a when few runs reach the target: g_f then sits at the horizon's
  last generation and f_a at 0 (59 of the 60 values in the study's Rank against Random). The
  null distribution of U is then concentrated on a few widely spaced values, set by how the
  tied block splits between the two samples, and the normal approximation is wrong there: with
  59 of 60 values equal the exact two-sided p is 1 and the approximation gives 0.33. p is
  scipy's permutation p (PermutationMethod, PERMUTATION_RESAMPLES resamples, a fixed seed, so
  it is the same on every call; an exact enumeration when the arrangements are fewer). The cut
  at one half is a judgement, not derived: it is the simplest one that catches these collapsed
  measures and leaves continuous ones (f_c and f_b, which have few or no ties) as they were.
  scipy permutes samples of at least two values; a sample of one keeps the rule below.
- otherwise scipy's "auto" rule, made explicit (EXACT_MAX): "exact" when one sample has at most
  8 values and no value is tied, "asymptotic" (normal approximation with tie and continuity
  correction) otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from itertools import combinations

import numpy as np
from scipy.stats import PermutationMethod, mannwhitneyu

ALPHA = 0.01
EXACT_MAX = 8
"""scipy's "auto" rule, made explicit so the report can name it: the exact distribution of U when
one sample has at most 8 values and there are no ties, the normal approximation (with tie and
continuity correction) otherwise."""
TIE_SHARE = 0.5
"""A pooled sample whose most common value makes up more than this share is tested by permutation
(module docstring: why)."""
PERMUTATION_RESAMPLES = 9_999
"""Resamples of a permutation p (scipy's default; about 0.1 s a test of 60 values): the two-sided p
is twice the smaller one-sided estimate, so its smallest value is 2 / (9,999 + 1) = 2e-4 and its
Monte Carlo standard error is below 0.01 (about 0.0014 near p = 0.01)."""
PERMUTATION_SEED = 0
"""The permutation p's fixed seed: the same samples give the same p on every call."""


def mode_share(a: Sequence[float], b: Sequence[float]) -> float:
    """The share of the pooled sample taken by its most common value (1 when all are equal)."""
    values = np.concatenate([np.asarray(a, float), np.asarray(b, float)])
    if values.size == 0:
        return 0.0
    return float(np.unique(values, return_counts=True)[1].max() / values.size)


def p_method(a: Sequence[float], b: Sequence[float]) -> str:
    """'permutation', 'exact' or 'asymptotic': how the p-value of a and b is computed
    (TIE_SHARE, then EXACT_MAX)."""
    if mode_share(a, b) > TIE_SHARE and min(len(a), len(b)) >= 2:  # scipy permutes 2 or more
        return "permutation"
    values = np.concatenate([np.asarray(a, float), np.asarray(b, float)])
    ties = np.unique(values).size < values.size
    return "exact" if min(len(a), len(b)) <= EXACT_MAX and not ties else "asymptotic"


def mann_whitney(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, str]:
    """(U, p, method): U is the statistic of sample `a` (scipy's U1), p is two-sided."""
    method = p_method(a, b)
    how = (PermutationMethod(n_resamples=PERMUTATION_RESAMPLES, random_state=PERMUTATION_SEED)
           if method == "permutation" else method)
    result = mannwhitneyu(a, b, alternative="two-sided", method=how)
    return float(result.statistic), float(result.pvalue), method


def a12(a: Sequence[float], b: Sequence[float]) -> float:
    """Vargha-Delaney A12: P(a value of a > one of b) + P(equal) / 2, from every pair.

    0.5 is no effect; 0.56, 0.64 and 0.71 are the usual thresholds of a small, medium and
    large effect (and 0.44, 0.36, 0.29 in the other direction)."""
    x, y = np.asarray(a, float)[:, None], np.asarray(b, float)[None, :]
    return float(((x > y).sum() + 0.5 * (x == y).sum()) / (x.size * y.size))


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error), in the given order."""
    p = np.asarray(p_values, float)
    order = np.argsort(p, kind="stable")
    m = p.size
    adjusted = np.maximum.accumulate((m - np.arange(m)) * p[order])
    out = np.empty(m)
    out[order] = np.minimum(adjusted, 1.0)
    return out.tolist()


def pairwise_tests(
    samples: Mapping[str, Sequence[float]], alpha: float = ALPHA
) -> list[dict[str, object]]:
    """Test every pair of methods, in the mapping's order; methods with no values are left out."""
    present = [name for name, values in samples.items() if len(values) > 0]
    tests: list[dict[str, object]] = []
    for a, b in combinations(present, 2):
        u, p, method = mann_whitney(samples[a], samples[b])
        tests.append({
            "selection_a": a,
            "selection_b": b,
            "n_a": len(samples[a]),
            "n_b": len(samples[b]),
            "U": u,
            "A12": a12(samples[a], samples[b]),
            "p_value": p,
            "p_method": method,
            "significant": p < alpha,
        })
    for test, adjusted in zip(tests, holm([t["p_value"] for t in tests]), strict=True):
        test["p_holm"] = adjusted
    return tests


def _groups(rows: Sequence[Mapping[str, object]], keys: Sequence[str]
            ) -> list[tuple[dict[str, object], list[Mapping[str, object]]]]:
    """The rows grouped by their values of `keys`, in order of first appearance: (labels, rows)."""
    groups: dict[tuple, list[Mapping[str, object]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in keys), []).append(row)
    return [(dict(zip(keys, group, strict=True)), members) for group, members in groups.items()]


def compare_selections(
    rows: Sequence[Mapping[str, object]],
    measures: Sequence[str],
    condition_keys: Sequence[str],
    selections: Sequence[str],
    alpha: float = ALPHA,
) -> list[dict[str, object]]:
    """tests.csv rows: for each condition and measure, every pair of selection methods.

    `rows` are per-run records holding the condition keys, "selection" and the
    measures; `selections` gives the order of methods within a pair.
    """
    tests: list[dict[str, object]] = []
    for labels, members in _groups(rows, condition_keys):
        for measure in measures:
            samples = {
                s: [float(r[measure]) for r in members if r["selection"] == s] for s in selections
            }
            for test in pairwise_tests(samples, alpha):
                tests.append({**labels, "measure": measure, **test})
    return tests


LEVEL_MEASURES = ("f_c", "f_b")
"""The measures compared between levels of a varied key: absolute fitness levels. g_f and f_a
are left out because each level has its own target f_t, so they do not compare across levels."""


def compare_levels(
    rows: Sequence[Mapping[str, object]],
    key: str,
    condition_keys: Sequence[str],
    selections: Sequence[str],
    measures: Sequence[str] = LEVEL_MEASURES,
    alpha: float = ALPHA,
) -> list[dict[str, object]]:
    """levels.csv rows: for one varied `key`, every pair of its levels, per selection method and
    measure, with every other condition column held equal.

    The levels are taken in the order they first appear in `rows`; Holm's adjustment is over the
    level pairs of one method, measure and group of the other columns.
    """
    tests: list[dict[str, object]] = []
    for labels, members in _groups(rows, [k for k in condition_keys if k != key]):
        levels = list(dict.fromkeys(row[key] for row in members))
        for s in selections:
            for measure in measures:
                samples = {level: [float(r[measure]) for r in members
                                   if r["selection"] == s and r[key] == level] for level in levels}
                for test in pairwise_tests(samples, alpha):
                    a, b = test.pop("selection_a"), test.pop("selection_b")
                    tests.append({**labels, "varied": key, "level_a": a, "level_b": b,
                                  "selection": s, "measure": measure, **test})
    return tests
