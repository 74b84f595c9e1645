"""Pairwise comparison of selection methods: two-sided Mann-Whitney U tests.

For one task (more exactly one condition: task, swarm size, run length, loss)
and one measure, every pair of selection methods is tested; a difference is
significant when p < ALPHA (the 1 % level, i.e. 99 % confidence).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from itertools import combinations

from scipy.stats import mannwhitneyu

ALPHA = 0.01


def mann_whitney(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """(U, p): U is the statistic of sample `a` (scipy's U1), p is two-sided.

    scipy's default method: exact for small samples without ties, otherwise
    the normal approximation with tie and continuity correction.
    """
    result = mannwhitneyu(a, b, alternative="two-sided")
    return float(result.statistic), float(result.pvalue)


def pairwise_tests(
    samples: Mapping[str, Sequence[float]], alpha: float = ALPHA
) -> list[dict[str, object]]:
    """Test every pair of methods, in the mapping's order; methods with no values are left out."""
    present = [name for name, values in samples.items() if len(values) > 0]
    tests: list[dict[str, object]] = []
    for a, b in combinations(present, 2):
        u, p = mann_whitney(samples[a], samples[b])
        tests.append({
            "selection_a": a,
            "selection_b": b,
            "n_a": len(samples[a]),
            "n_b": len(samples[b]),
            "U": u,
            "p_value": p,
            "significant": p < alpha,
        })
    return tests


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
    conditions: dict[tuple, list[Mapping[str, object]]] = {}
    for row in rows:
        conditions.setdefault(tuple(row[k] for k in condition_keys), []).append(row)
    tests: list[dict[str, object]] = []
    for condition, members in conditions.items():
        labels = dict(zip(condition_keys, condition, strict=True))
        for measure in measures:
            samples = {
                s: [float(r[measure]) for r in members if r["selection"] == s] for s in selections
            }
            for test in pairwise_tests(samples, alpha):
                tests.append({**labels, "measure": measure, **test})
    return tests
