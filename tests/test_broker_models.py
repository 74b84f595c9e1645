"""The broker's delay and loss models: latency + jitter, independent and Gilbert–Elliott loss."""

import csv
from pathlib import Path

import numpy as np
import pytest

from comms.broker import Broker, Deliveries
from comms.config import CommsConfig
from swarmevo.config import ConfigError, config_from_dict
from swarmevo.inline import run_inline
from swarmevo.launcher import run_distributed

GENES = 3


def route(broker: Broker, tick: int, broadcasting: np.ndarray, listening: np.ndarray,
          positions: np.ndarray) -> Deliveries:
    """One tick; a broadcast's generation is its send tick, so deliveries show when they left."""
    n = len(positions)
    genomes = np.full((n, GENES), float(tick))
    return broker.route(tick, broadcasting, np.full(n, tick), np.arange(n) * 1.0, genomes,
                        positions, listening)


def jitter_delays(seed: int, latency: int = 3, jitter: int = 4, n: int = 12,
                  sends: int = 5) -> list[tuple[int, int, int, int]]:
    """(delivery tick, send tick, sender, receiver) of everything delivered, in delivery order."""
    b = Broker(CommsConfig(latency=latency, jitter=jitter), n, GENES, np.random.default_rng(seed))
    pos = np.zeros((n, 2))
    bc = np.arange(n) < n // 2
    everyone = np.ones(n, dtype=bool)
    got = []
    for t in range(sends + latency + jitter + 1):
        d = route(b, t, bc if t < sends else ~everyone, everyone, pos)
        got += [(t, int(g), int(s), int(r)) for g, s, r in
                zip(d.generations, d.senders, d.receivers, strict=True)]
    assert b.pending == 0
    return got


def test_jitter_delays_lie_within_latency_plus_jitter_and_are_seeded():
    got = jitter_delays(seed=5)
    n, sends = 12, 5
    assert len(got) == sends * (n // 2) * (n - 1)  # every in-range pair, exactly once
    assert len({(g, s, r) for _, g, s, r in got}) == len(got)
    delays = [t - g for t, g, _, _ in got]
    assert min(delays) >= 3 and max(delays) <= 7
    assert set(delays) == {3, 4, 5, 6, 7}  # 330 draws of U{0..4}: every value appears
    for tick in {t for t, *_ in got}:  # (send tick, sender, receiver) order within a tick
        rows = [(g, s, r) for t, g, s, r in got if t == tick]
        assert rows == sorted(rows)
    assert jitter_delays(seed=5) == got
    assert jitter_delays(seed=6) != got


def test_jitter_with_zero_latency_and_listening_at_delivery():
    b = Broker(CommsConfig(jitter=2), 2, GENES, np.random.default_rng(1))
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    bc, none = np.array([True, False]), np.array([False, False])
    total = 0
    for t in range(200):
        listening = np.array([False, t % 2 == 0])
        total += route(b, t, bc if t < 197 else none, listening, pos).receivers.size
    assert b.pending == 0 and b.lost == 0
    assert 0 < total < 197  # deliveries due while robot 1 is deaf are gone, not counted lost


def burst_config(**kw: float) -> CommsConfig:
    values = dict(loss_model="burst", burst_p_good_bad=0.05, burst_p_bad_good=0.25,
                  burst_loss_good=0.02, burst_loss_bad=0.9)
    values.update(kw)
    return CommsConfig(**values)


def burst_se(c: CommsConfig, attempts: int) -> float:
    """Standard error of the drop rate over `attempts` of stationary Gilbert–Elliott chains.

    Drop indicator D = f(S) + noise; Var(sum) / N -> p(1 - p) + Var(f(S)) * 2λ / (1 - λ), with
    λ = 1 - p_gb - p_bg the chain's second eigenvalue."""
    p = c.burst_loss_rate
    bad = c.burst_bad_share
    var_f = bad * (1 - bad) * (c.burst_loss_bad - c.burst_loss_good) ** 2
    lam = 1.0 - c.burst_p_good_bad - c.burst_p_bad_good
    return float(np.sqrt((p * (1 - p) + var_f * 2 * lam / (1 - lam)) / attempts))


def burst_drop_matrix(c: CommsConfig, seed: int, ticks: int, n: int = 6) -> np.ndarray:
    """ticks x links drop indicators; senders 0..n/2-1 to receivers n/2..n-1, one attempt per
    link per tick."""
    b = Broker(c, n, GENES, np.random.default_rng(seed))
    pos = np.zeros((n, 2))
    bc = np.arange(n) < n // 2
    half = n // 2
    drops = np.zeros((ticks, half * half), dtype=bool)
    for t in range(ticks):
        d = route(b, t, bc, ~bc, pos)
        s, r = b.lost_pairs
        drops[t, s * half + (r - half)] = True
        assert d.receivers.size + s.size == half * half
    assert b.lost == int(drops.sum()) and b.deliveries == drops.size - b.lost
    return drops


def test_burst_loss_rate_is_the_stationary_rate_and_drops_are_correlated():
    c = burst_config()
    assert c.burst_bad_share == pytest.approx(1 / 6)
    assert c.burst_loss_rate == pytest.approx(5 / 6 * 0.02 + 1 / 6 * 0.9)
    drops = burst_drop_matrix(c, seed=11, ticks=4000)
    rate = drops.mean()
    assert abs(rate - c.burst_loss_rate) <= 3 * burst_se(c, drops.size)
    after_drop = drops[1:][drops[:-1]]
    assert after_drop.mean() > rate + 0.3  # theory: ~0.71 vs ~0.17
    assert np.array_equal(burst_drop_matrix(c, seed=11, ticks=300), drops[:300])


def test_burst_se_is_wider_than_binomial_and_independent_loss_unchanged():
    c = burst_config()
    p = c.burst_loss_rate
    assert burst_se(c, 10_000) > 2 * np.sqrt(p * (1 - p) / 10_000)
    # a chain that never leaves the good state with burst_loss_good = q is independent loss q
    flat = burst_drop_matrix(burst_config(burst_p_good_bad=0.0, burst_p_bad_good=0.0,
                                          burst_loss_good=0.3), seed=2, ticks=2000)
    se = np.sqrt(0.3 * 0.7 / flat.size)
    assert abs(flat.mean() - 0.3) <= 3 * se
    after = flat[1:][flat[:-1]].mean()
    assert abs(after - 0.3) <= 3 * np.sqrt(0.3 * 0.7 / flat[:-1].sum())


@pytest.mark.parametrize("comms, key", [
    ({"loss_model": "burst", "loss": 0.1}, "comms.loss"),
    ({"loss_model": "gilbert"}, "comms.loss_model"),
    ({"jitter": -1}, "comms.jitter"),
    ({"jitter": 1.5}, "comms.jitter"),
    ({"burst_loss_bad": 1.5}, "comms.burst_loss_bad"),
    ({"burst_p_good_bad": "x"}, "comms.burst_p_good_bad"),
])
def test_bad_model_settings_name_the_key(comms, key):
    with pytest.raises(ConfigError, match=key):
        config_from_dict({"comms": comms})


def small(robots: int = 10, steps: int = 3000, **comms) -> object:
    return config_from_dict({
        "run": {"robots": robots, "steps": steps, "seed": 2, "record": False,
                "selection": "tournament", "robots_per_process": 2},
        "world": {"width": 500.0, "height": 400.0, "food": 40},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40},
        "comms": comms,
    })


@pytest.mark.parametrize("p", [0.0, 0.25, 0.5, 0.9])
def test_inline_delivered_fraction_is_one_minus_loss(tmp_path, p):
    s = run_inline(small(loss=p), tmp_path / "run", progress=False)
    attempts = s["deliveries"] + s["lost"]
    assert attempts > 1000
    se = np.sqrt(p * (1 - p) / attempts)
    assert abs(s["deliveries"] / attempts - (1 - p)) <= 3 * se + 1e-12
    assert s["generations_complete"] >= 5
    with open(tmp_path / "run" / "generations.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == s["generation_rows"] > 0
    if p < 1:  # still evolves: some generation starts from a genome heard from another robot
        assert any(r["parent"] != r["robot"] for r in rows)


def test_lockstep_equals_inline_with_jitter_and_burst_loss(tmp_path: Path):
    cfg = small(robots=4, steps=900, latency=2, jitter=3, loss_model="burst",
                burst_loss_good=0.1, burst_loss_bad=0.8)
    inline = run_inline(cfg, tmp_path / "inline", progress=False)
    dist = run_distributed(cfg, tmp_path / "dist", progress=False)
    a = (tmp_path / "inline" / "generations.csv").read_bytes()
    assert a.count(b"\n") > 10
    assert a == (tmp_path / "dist" / "generations.csv").read_bytes()
    assert dist["ok"] and inline["lost"] > 0
    for key in ("broadcasts", "deliveries", "lost", "swarm_fitness"):
        assert dist[key] == inline[key], key
