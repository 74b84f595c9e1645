"""Mann-Whitney comparisons of selection methods against known tables and scipy."""

import itertools

import pytest
from scipy.stats import PermutationMethod, mannwhitneyu
from swarmevo.analysis.offline.stats import (
    PERMUTATION_RESAMPLES,
    PERMUTATION_SEED,
    a12,
    compare_selections,
    holm,
    mann_whitney,
    mode_share,
    p_method,
    pairwise_tests,
)


def _u_by_counting(a, b):
    """U of sample a: pairs where a wins, ties counting one half."""
    return sum((x > y) + 0.5 * (x == y) for x, y in itertools.product(a, b))


def test_fully_separated_samples_have_the_exact_p():
    low, high = [1, 2, 3, 4, 5], [6, 7, 8, 9, 10]
    # exact null distribution: 2 of the C(10, 5) = 252 orderings are this extreme (two-sided)
    assert mann_whitney(low, high) == (0.0, pytest.approx(2 / 252), "exact")
    assert mann_whitney(high, low) == (25.0, pytest.approx(2 / 252), "exact")


def test_a_table_with_ties_matches_scipy_two_sided():
    a = [3.0, 3.0, 4.0, 5.0, 7.0, 8.0, 8.5]
    b = [1.0, 2.0, 3.0, 3.0, 6.0, 8.5]
    u, p, method = mann_whitney(a, b)
    assert u == _u_by_counting(a, b) and method == "asymptotic"  # ties: the normal approximation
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


def test_a12_of_hand_made_samples():
    assert a12([1, 2, 3], [4, 5, 6]) == 0.0
    assert a12([4, 5, 6], [1, 2, 3]) == 1.0
    assert a12([1, 2, 3], [1, 2, 3]) == 0.5
    # a = [2, 4], b = [1, 2, 3]: pairs a > b: 2>1, 4>1, 4>2, 4>3 = 4; one tie (2, 2): (4 + 0.5) / 6
    assert a12([2, 4], [1, 2, 3]) == pytest.approx(0.75)
    for a, b in (([3.0, 3.0, 4.0, 9.0], [1.0, 3.0, 8.0]), ([0.5] * 5, [0.5, 0.7])):
        assert a12(a, b) == pytest.approx(_u_by_counting(a, b) / (len(a) * len(b)))
        assert a12(a, b) + a12(b, a) == pytest.approx(1.0)


def test_the_p_method_follows_scipys_auto_rule_and_is_the_one_used():
    assert p_method(range(30), range(30, 60)) == "asymptotic"  # both samples larger than 8
    assert p_method(range(8), range(30, 90)) == "exact"
    assert p_method([1, 2, 2], [3, 4]) == "asymptotic"  # a tie
    for a, b in ((list(range(6)), [2.5, 7, 8, 9]), (list(range(30)), [x + 0.5 for x in range(30)])):
        assert mann_whitney(a, b)[1] == mannwhitneyu(a, b, alternative="two-sided").pvalue


def test_holm_adjusts_step_down():
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    tests = pairwise_tests({"a": [1, 2, 3, 4, 5], "b": [6, 7, 8, 9, 10], "c": [11, 12, 13, 14, 15]})
    assert [t["p_holm"] for t in tests] == pytest.approx(holm([t["p_value"] for t in tests]))
    assert all(t["p_holm"] >= t["p_value"] for t in tests)
    assert {t["p_method"] for t in tests} == {"exact"} and tests[0]["A12"] == 0.0


def test_a_pooled_sample_mostly_one_value_is_tested_by_permutation():
    """59 of 60 values equal, as g_f of Rank against Random: U is 465 or 435 with probability 1/2
    each, both as far from its mean 450, so the exact two-sided p is 1; the normal approximation
    gives 0.33."""
    a, b = [251.0] * 30, [251.0] * 29 + [200.0]
    assert mode_share(a, b) == pytest.approx(59 / 60)
    u, p, method = mann_whitney(a, b)
    assert (u, method) == (_u_by_counting(a, b), "permutation")
    assert p == pytest.approx(1.0, abs=0.03)
    assert mannwhitneyu(a, b, alternative="two-sided").pvalue == pytest.approx(0.334, abs=1e-3)
    assert mann_whitney(list(a), list(b)) == (u, p, method)  # the same p on every call


def test_a_tied_block_does_not_hide_a_real_difference():
    """Half of b reaches a target that no run of a reaches: 45 of 60 values tied at the horizon."""
    a = [251.0] * 30
    b = [251.0] * 15 + [100.0 + 5 * k for k in range(15)]
    u, p, method = mann_whitney(a, b)
    assert method == "permutation" and p < 1e-3
    reference = mannwhitneyu(a, b, alternative="two-sided", method=PermutationMethod(
        n_resamples=PERMUTATION_RESAMPLES, random_state=PERMUTATION_SEED))
    assert (u, p) == (reference.statistic, reference.pvalue)
    assert [t["p_method"] for t in pairwise_tests({"rank": a, "tournament": b})] == ["permutation"]


def test_the_permutation_rule_needs_more_than_half_of_the_pool_tied():
    quarter = [0.0] * 15 + [float(k) for k in range(1, 16)]
    other = [float(k) for k in range(16, 46)]
    assert mode_share(quarter, other) == 0.25 and p_method(quarter, other) == "asymptotic"
    assert p_method([0.0] * 30, other) == "asymptotic"  # 30 of 60: not more than half
    assert p_method([0.0] * 30, [0.0] + other[1:]) == "permutation"  # 31 of 60
    assert p_method([5.0] * 4, [5.0] * 4) == "permutation"  # all equal: p = 1
    assert mann_whitney([5.0] * 4, [5.0] * 4)[1] == 1.0
    assert p_method([5.0], [5.0] * 4) == "asymptotic"  # scipy cannot permute a sample of one


def test_untied_and_lightly_tied_pairs_keep_their_method_and_p():
    untied = (list(range(6)), [2.5, 7, 8, 9]), (list(range(30)), [x + 0.5 for x in range(30)])
    for (a, b), method in zip(untied, ("exact", "asymptotic"), strict=True):
        assert mann_whitney(a, b) == (mannwhitneyu(a, b, alternative="two-sided").statistic,
                                      mannwhitneyu(a, b, alternative="two-sided").pvalue, method)
    a, b = [1.0, 2.0, 2.0, 3.0, 4.0, 5.0], [2.0, 6.0, 7.0, 8.0]  # 3 of 10 tied: as before
    assert mann_whitney(a, b) == (mannwhitneyu(a, b).statistic, mannwhitneyu(a, b).pvalue,
                                  "asymptotic")
