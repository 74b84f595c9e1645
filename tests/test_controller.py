import numpy as np
from swarmevo.robot import controller
from swarmevo.shared.tasks import FORAGING, NAVIGATION


def test_weight_counts_match_the_study():
    assert NAVIGATION.genome_size == 22
    assert FORAGING.genome_size == 38


def test_genome_order_is_documented_row_major(rng):
    s = NAVIGATION.n_sensors
    genome = rng.normal(size=(1, NAVIGATION.genome_size))
    readings = rng.random((1, s + 2))  # the odometry after the sensors is not an input
    actions = np.zeros((1, 2))
    controller.act(genome, readings, np.array([0.3]), np.array([-0.2]), actions, np.array([True]), s)
    x = np.concatenate([readings[0, :s], [1.0], [0.3, -0.2]])
    expected = np.tanh(genome[0].reshape(2, -1) @ x)
    np.testing.assert_allclose(actions[0], expected, rtol=1e-12)


def test_inactive_robots_command_zero_and_keep_state(rng):
    genome = rng.normal(size=(2, 22)).tolist()
    previous_t, previous_r = [0.5, 0.5], [0.5, 0.5]
    actions = [[1.0, 1.0], [1.0, 1.0]]
    controller.act(genome, rng.random((2, 10)).tolist(), previous_t, previous_r, actions,
                   [False, True], 8)
    assert actions[0] == [0.0, 0.0]
    assert (previous_t[0], previous_r[0]) == (0.5, 0.5)
    assert [previous_t[1], previous_r[1]] == actions[1]
