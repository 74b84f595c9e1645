import numpy as np

from robot import controller
from world.core import n_sensors


def test_weight_counts_match_the_study():
    assert controller.genome_size(n_sensors(foraging=False)) == 22
    assert controller.genome_size(n_sensors(foraging=True)) == 38


def test_genome_order_is_documented_row_major(rng):
    s = n_sensors(False)
    genome = rng.normal(size=(1, controller.genome_size(s)))
    sensors = rng.random((1, s))
    previous = np.array([[0.3, -0.2]])
    actions = np.zeros((1, 2))
    controller.act(genome, sensors, previous.copy(), np.array([True]), actions)
    x = np.concatenate([sensors[0], [1.0], previous[0]])
    expected = np.tanh(genome[0].reshape(2, -1) @ x)
    np.testing.assert_allclose(actions[0], expected, rtol=1e-12)


def test_inactive_robots_command_zero_and_keep_state(rng):
    genome = rng.normal(size=(2, 22))
    previous = np.array([[0.5, 0.5], [0.5, 0.5]])
    actions = np.ones((2, 2))
    controller.act(genome, rng.random((2, 8)), previous, np.array([False, True]), actions)
    assert actions[0].tolist() == [0.0, 0.0]
    assert previous[0].tolist() == [0.5, 0.5]
    assert previous[1].tolist() == actions[1].tolist()
