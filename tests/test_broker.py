import numpy as np
from swarmevo.comms.broker import Broker
from swarmevo.comms.config import CommsConfig


def route_once(broker, positions, broadcasting, listening, tick=0, n_genes=3):
    n = len(positions)
    genomes = np.arange(n * n_genes, dtype=float).reshape(n, n_genes)
    return broker.route(tick, broadcasting, np.arange(n), np.arange(n) * 1.5, genomes,
                        positions, listening)


def test_range_is_centre_to_centre_and_only_listeners_receive():
    b = Broker(CommsConfig(range=80), 4, 3, np.random.default_rng(0))
    pos = np.array([[0.0, 0.0], [80.0, 0.0], [80.01, 0.0], [80.0, 79.0]])
    bc = np.array([True, False, False, True])
    ls = np.array([False, True, True, False])
    d = route_once(b, pos, bc, ls)
    assert list(zip(d.senders.tolist(), d.receivers.tolist(), strict=True)) == [(0, 1), (3, 1), (3, 2)]
    assert d.fitness.tolist() == [0.0, 4.5, 4.5]
    assert np.array_equal(d.genomes[1], [9.0, 10.0, 11.0])
    assert (b.broadcasts, b.deliveries, b.lost) == (2, 3, 0)


def test_loss_rate_statistics():
    n = 40
    rng = np.random.default_rng(1)
    pos = rng.uniform(0, 100, (n, 2))
    bc = np.arange(n) % 2 == 0
    for p in (0.0, 0.25, 0.5, 0.9):
        b = Broker(CommsConfig(range=200, loss=p), n, 3, np.random.default_rng(2))
        for t in range(200):
            route_once(b, pos, bc, ~bc, t)
        attempts = b.deliveries + b.lost
        assert attempts == 200 * 20 * 20
        se = np.sqrt(p * (1 - p) / attempts)
        assert abs(b.lost / attempts - p) <= 3 * se + 1e-12


def test_same_seed_same_drops_and_sender_order():
    n = 10
    pos = np.zeros((n, 2))
    bc = np.arange(n) < 5
    outs = []
    for _ in range(2):
        b = Broker(CommsConfig(loss=0.5), n, 3, np.random.default_rng(7))
        d = route_once(b, pos, bc, ~bc)
        outs.append((d.senders.tolist(), d.receivers.tolist()))
    assert outs[0] == outs[1]
    assert outs[0][0] == sorted(outs[0][0])


def test_latency_delivers_later_to_those_then_listening():
    b = Broker(CommsConfig(latency=2), 2, 3, np.random.default_rng(0))
    pos = np.array([[0.0, 0.0], [10.0, 0.0]])
    bc, none = np.array([True, False]), np.array([False, False])
    assert route_once(b, pos, bc, none, tick=0).receivers.size == 0
    assert b.pending == 1
    assert route_once(b, pos, np.array([False, False]), none, tick=1).receivers.size == 0
    d = route_once(b, pos, np.array([False, False]), np.array([False, True]), tick=2)
    assert d.receivers.tolist() == [1] and d.generations.tolist() == [0]
    assert b.pending == 0
