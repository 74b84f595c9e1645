import numpy as np
import pytest
from swarmevo.robot.config import RobotConfig
from swarmevo.robot.mutation import mutate
from swarmevo.shared.runconfig import ConfigError
from swarmevo.shared.selection import (
    METHODS,
    rank_probabilities,
    select_best,
    select_random,
    select_rank,
    select_tournament,
    selection,
)

DRAWS = 20_000


def frequencies(op, fitness, rng, draws=DRAWS):
    counts = np.bincount([op(fitness, rng) for _ in range(draws)], minlength=fitness.size)
    return counts / draws


def within(observed, p, draws=DRAWS, sigmas=5.0):
    se = np.sqrt(p * (1 - p) / draws)
    return np.all(np.abs(observed - p) <= sigmas * se + 1e-12)


def test_best_picks_the_maximum(rng):
    fitness = np.array([1.0, 7.0, 3.0, -2.0])
    assert all(select_best(fitness, rng) == 1 for _ in range(100))


def test_best_breaks_ties_uniformly(rng):
    fitness = np.array([5.0, 1.0, 5.0, 5.0])
    f = frequencies(select_best, fitness, rng)
    assert f[1] == 0
    assert within(f[[0, 2, 3]], np.full(3, 1 / 3))


def test_rank_frequencies_match_the_formula(rng):
    fitness = np.array([0.5, 3.0, 1.0, 2.0, -1.0])
    n = fitness.size
    f = frequencies(select_rank, fitness, rng)
    by_rank = f[np.argsort(-fitness)]
    expected = np.array([(n + 1 - i) / (n * (n + 1) / 2) for i in range(1, n + 1)])
    np.testing.assert_allclose(rank_probabilities(n), expected)
    assert within(by_rank, expected)


def test_tournament_never_picks_the_worst(rng):
    for n in (2, 3, 6):
        fitness = rng.permutation(np.arange(n, dtype=float))
        worst = int(np.argmin(fitness))
        picks = {select_tournament(fitness, rng, 2) for _ in range(3000)}
        assert worst not in picks


def test_tournament_samples_without_replacement(rng):
    # With replacement, the worst of 2 would win whenever it is drawn twice (p = 1/4).
    fitness = np.array([0.0, 1.0])
    f = frequencies(lambda fit, r: select_tournament(fit, r, 2), fitness, rng, 4000)
    assert f[0] == 0.0
    # binary tournament over 3 distinct values: P(best)=2/3, P(middle)=1/3, P(worst)=0
    fitness = np.array([2.0, 0.0, 1.0])
    f = frequencies(lambda fit, r: select_tournament(fit, r, 2), fitness, rng)
    assert within(f, np.array([2 / 3, 0.0, 1 / 3]))


def test_tournament_smaller_population_than_k(rng):
    assert select_tournament(np.array([3.0]), rng, 2) == 0
    assert select_tournament(np.array([1.0, 4.0, 2.0]), rng, 5) == 1


def test_random_is_uniform_and_ignores_fitness(rng):
    fitness = np.array([100.0, 0.0, -5.0, 2.0])
    f = frequencies(select_random, fitness, rng)
    assert within(f, np.full(4, 0.25))


def test_selection_by_name_and_unknown(rng):
    assert selection("best", RobotConfig())(np.array([0.0, 1.0]), rng) == 1
    with pytest.raises(ConfigError, match="run.selection: 'roulette' is not allowed; allowed: best"):
        selection("roulette", RobotConfig())


def test_tournament_size_comes_from_the_robot_config(rng):
    # k = n: the whole pool competes, the fittest always wins
    fit = np.array([0.0, 3.0, 1.0, 2.0])
    pick = selection("tournament", RobotConfig(tournament_k=4))
    assert {pick(fit, rng) for _ in range(200)} == {1}


@pytest.mark.parametrize("name", ["best", "rank", "tournament", "random"])
@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_each_rank_law_is_what_the_operator_does(rng, name, n):
    m = METHODS[name]
    params = m.params(RobotConfig(tournament_k=3 if name == "tournament" else 2))
    law = m.rank_law(n, params)
    assert law.shape == (n,) and law.sum() == pytest.approx(1.0)
    fitness = rng.permutation(np.arange(n, dtype=float))  # distinct: rank i is fitness n - i
    picks = frequencies(lambda f, r: m.select(f, r, **params), fitness, rng)
    assert within(picks[np.argsort(-fitness)], law)


def test_mutation_variance(rng):
    genome = np.zeros(38)
    children = np.array([mutate(genome, 0.5, rng) for _ in range(4000)])
    var = children.var(axis=0, ddof=1)
    # sample variance of 4000 normals: relative standard error sqrt(2/3999) ~ 2.2 %
    assert np.all(np.abs(var / 0.25 - 1) < 0.12)
    assert abs(children.mean()) < 0.01
    assert np.abs(mutate(genome, 5.0, rng, clip=1.0)).max() <= 1.0
    assert np.array_equal(genome, np.zeros(38))


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_rank_ties_are_chosen_uniformly(rng, n):
    # The robot's own genome is last in the pool: a stable sort used to rank it last among equals.
    f = frequencies(select_rank, np.full(n, 3.0), rng)
    assert within(f, np.full(n, 1 / n))


def test_rank_tied_blocks_share_their_ranks(rng):
    fitness = np.array([3.0, 1.0, 3.0, 1.0, 2.0])
    p = rank_probabilities(5)  # ranks 1..5: the 3s hold ranks 1-2, the 2 rank 3, the 1s ranks 4-5
    expected = np.array([(p[0] + p[1]) / 2, (p[3] + p[4]) / 2, (p[0] + p[1]) / 2,
                         (p[3] + p[4]) / 2, p[2]])
    assert within(frequencies(select_rank, fitness, rng), expected)


def test_rank_without_ties_draws_as_plain_linear_ranking():
    # The tie rule must not change a pool without ties, draw for draw.
    fitness = np.array([0.5, 3.0, 1.0, 2.0, -1.0])
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    order = np.argsort(-fitness)
    plain = [int(order[b.choice(5, p=rank_probabilities(5))]) for _ in range(500)]
    assert [select_rank(fitness, a) for _ in range(500)] == plain


@pytest.mark.parametrize("n,k", [(2, 2), (4, 2), (5, 3), (3, 8)])
def test_tournament_ties_are_chosen_uniformly(rng, n, k):
    f = frequencies(lambda fit, r: select_tournament(fit, r, k), np.full(n, 1.0), rng)
    assert within(f, np.full(n, 1 / n))


def test_tournament_tie_among_the_best_is_fair(rng):
    # Entries 0 and 3 tie for best; with k = n every tournament holds both.
    fitness = np.array([2.0, 1.0, 0.0, 2.0])
    f = frequencies(lambda fit, r: select_tournament(fit, r, 4), fitness, rng)
    assert within(f, np.array([0.5, 0.0, 0.0, 0.5]))


@pytest.mark.parametrize("n", [2, 4, 6])
def test_best_ties_are_chosen_uniformly(rng, n):
    assert within(frequencies(select_best, np.full(n, 0.0), rng), np.full(n, 1 / n))
