import numpy as np

from comms.tasks import FORAGING, NAVIGATION
from robot import controller


def test_weight_counts_match_the_study():
    assert NAVIGATION.genome_size == 22
    assert FORAGING.genome_size == 38


def test_genome_order_is_documented_row_major(rng):
    s = NAVIGATION.n_sensors
    genome = rng.normal(size=(1, NAVIGATION.genome_size))
    readings = rng.random((1, s + 2))  # the odometry after the sensors is not an input
    previous = np.array([[0.3, -0.2]])
    actions = np.zeros((1, 2))
    controller.act(genome, readings, previous.copy(), actions, np.array([True]), s)
    x = np.concatenate([readings[0, :s], [1.0], previous[0]])
    expected = np.tanh(genome[0].reshape(2, -1) @ x)
    np.testing.assert_allclose(actions[0], expected, rtol=1e-12)


def test_inactive_robots_command_zero_and_keep_state(rng):
    genome = rng.normal(size=(2, 22)).tolist()
    previous = [[0.5, 0.5], [0.5, 0.5]]
    actions = [[1.0, 1.0], [1.0, 1.0]]
    controller.act(genome, rng.random((2, 10)).tolist(), previous, actions, [False, True], 8)
    assert actions[0] == [0.0, 0.0]
    assert previous[0] == [0.5, 0.5]
    assert previous[1] == actions[1]
