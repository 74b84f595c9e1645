"""Mann-Whitney comparisons of selection methods against known tables and scipy."""

import itertools

import pytest
from scipy.stats import mannwhitneyu

from analysis.offline.stats import compare_selections, mann_whitney, pairwise_tests


def _u_by_counting(a, b):
    """U of sample a: pairs where a wins, ties counting one half."""
    return sum((x > y) + 0.5 * (x == y) for x, y in itertools.product(a, b))


def test_fully_separated_samples_have_the_exact_p():
    low, high = [1, 2, 3, 4, 5], [6, 7, 8, 9, 10]
    # exact null distribution: 2 of the C(10, 5) = 252 orderings are this extreme (two-sided)
    assert mann_whitney(low, high) == pytest.approx((0.0, 2 / 252))
    assert mann_whitney(high, low) == pytest.approx((25.0, 2 / 252))


def test_a_table_with_ties_matches_scipy_two_sided():
    a = [3.0, 3.0, 4.0, 5.0, 7.0, 8.0, 8.5]
    b = [1.0, 2.0, 3.0, 3.0, 6.0, 8.5]
    u, p = mann_whitney(a, b)
    assert u == _u_by_counting(a, b)
    reference = mannwhitneyu(a, b, alternative="two-sided")
    assert (u, p) == (reference.statistic, reference.pvalue)
    assert p != pytest.approx(mannwhitneyu(a, b, alternative="greater").pvalue)


def test_every_pair_is_tested_once_in_order_with_the_1_percent_level():
    samples = {
        "best": [10, 11, 12, 13, 14],
        "rank": [5, 6, 7, 8, 9],          # fully below best: p = 2/252 < 0.01
        "tournament": [5.5, 6.5, 7.5, 8.5, 9.5],
        "random": [0, 1, 2, 3],           # 4 vs 5, fully separated: p = 2/126 > 0.01
    }
    tests = pairwise_tests(samples)
    assert [(t["selection_a"], t["selection_b"]) for t in tests] == list(
        itertools.combinations(samples, 2))
    by_pair = {(t["selection_a"], t["selection_b"]): t for t in tests}
    assert by_pair["best", "rank"]["significant"] is True
    assert by_pair["best", "rank"]["p_value"] == pytest.approx(2 / 252)
    assert by_pair["rank", "tournament"]["significant"] is False
    assert by_pair["best", "random"]["p_value"] == pytest.approx(2 / 126)
    assert by_pair["best", "random"]["significant"] is False
    assert (by_pair["best", "random"]["n_a"], by_pair["best", "random"]["n_b"]) == (5, 4)


def test_methods_without_runs_are_left_out():
    tests = pairwise_tests({"best": [1, 2], "rank": [], "random": [3, 4]})
    assert [(t["selection_a"], t["selection_b"]) for t in tests] == [("best", "random")]


def test_compare_selections_tests_each_condition_and_measure_separately():
    rows = []
    for task, shift in (("navigation", 0.0), ("foraging", 100.0)):
        for selection, base in (("best", 10.0), ("random", 0.0)):
            for k in range(5):
                rows.append({"task": task, "loss": 0.0, "selection": selection,
                             "f_c": shift + base + k, "g_f": float(k)})
    tests = compare_selections(rows, ["f_c", "g_f"], ["task", "loss"], ["best", "rank", "random"])
    assert [(t["task"], t["measure"]) for t in tests] == [
        ("navigation", "f_c"), ("navigation", "g_f"), ("foraging", "f_c"), ("foraging", "g_f")]
    for t in tests:
        assert (t["selection_a"], t["selection_b"], t["loss"]) == ("best", "random", 0.0)
        assert t["significant"] is (t["measure"] == "f_c")
