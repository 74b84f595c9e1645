"""The broker's delay and loss models: latency + jitter, independent and burst (Gilbert) loss."""

import csv
from pathlib import Path

import numpy as np
import pytest
from swarmevo.comms.broker import Broker, Deliveries
from swarmevo.comms.config import CommsConfig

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
    values = dict(loss_model="burst", loss=0.5, burst_length=10.0)
    values.update(kw)
    return CommsConfig(**values)


def burst_drop_matrix(c: CommsConfig, seed: int, ticks: int, n: int = 6,
                      every: int = 1) -> np.ndarray:
    """ticks x links drop indicators (-1 on ticks with no attempt); senders 0..n/2-1 to
    receivers n/2..n-1, one attempt per link every `every` ticks, through Broker.route."""
    b = Broker(c, n, GENES, np.random.default_rng(seed))
    pos = np.zeros((n, 2))
    bc = np.arange(n) < n // 2
    half = n // 2
    drops = np.full((ticks, half * half), -1, dtype=np.int8)
    for t in range(ticks):
        if t % every:
            route(b, t, np.zeros(n, dtype=bool), ~bc, pos)
            continue
        d = route(b, t, bc, ~bc, pos)
        s, r = b.lost_pairs
        drops[t] = 0
        drops[t, s * half + (r - half)] = 1
        assert d.receivers.size + s.size == half * half
    assert b.lost == int((drops == 1).sum()) and b.deliveries == int((drops == 0).sum())
    return drops


def runs_of_losses(drops: np.ndarray) -> np.ndarray:
    """Lengths of the runs of consecutive losses on each link (column), whole runs only (a run
    cut by the first or the last attempt is left out)."""
    lengths = []
    for col in drops.T:
        x = col[col >= 0].astype(int)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], x, [0]])))
        starts, ends = edges[::2], edges[1::2]
        whole = (starts > 0) & (ends < x.size)
        lengths.extend((ends - starts)[whole].tolist())
    return np.array(lengths)


@pytest.mark.parametrize("loss, length", [(0.5, 2.0), (0.5, 10.0), (0.5, 100.0), (0.2, 30.0),
                                          (0.5, 1.0)])
def test_burst_loss_has_the_asked_mean_loss_and_mean_burst_length(loss, length):
    """On links attempted every tick, the measured share of losses and mean length of a run of
    losses are within 3 standard errors of comms.loss and comms.burst_length. The errors: links
    are independent chains, so the per-link loss rates are independent (their spread over
    links gives the error of their mean); a chain's sojourns in the bad state are independent
    geometric lengths (their spread gives the error of the mean run). (0.5, 1.0) is the
    strictly alternating chain, (0.5, 2.0) independent loss."""
    c = burst_config(loss=loss, burst_length=length)
    ticks = max(4000, int(400 * length))
    drops = burst_drop_matrix(c, seed=11, ticks=ticks, n=16)
    per_link = drops.mean(axis=0)
    se_loss = per_link.std(ddof=1) / np.sqrt(per_link.size)
    runs = runs_of_losses(drops)
    assert runs.size > 200
    se_run = max(runs.std(ddof=1), 1e-9) / np.sqrt(runs.size)
    assert abs(per_link.mean() - loss) <= 3 * se_loss + 1e-12
    assert abs(runs.mean() - length) <= 3 * se_run + 1e-12
    assert np.array_equal(burst_drop_matrix(c, seed=11, ticks=300, n=16), drops[:300])


def test_burst_chain_runs_on_the_tick_clock():
    """Attempted every 7th tick, a link's drop rate is still comms.loss and its drops after a
    drop follow the chain 7 ticks on: P(drop | drop 7 ticks earlier) = loss + (1 - loss) lam^7
    (0.5 + 0.5 * 0.8^7 = 0.605 for loss 0.5, burst length 10), not the one-tick 0.9 a chain
    stepped per attempt would give."""
    c = burst_config()
    drops = burst_drop_matrix(c, seed=3, ticks=70_000, n=12, every=7)[::7].astype(int)
    rate = drops.mean()
    assert abs(rate - 0.5) <= 3 * drops.mean(axis=0).std(ddof=1) / np.sqrt(drops.shape[1])
    after = np.array([col[1:][col[:-1] == 1].mean() for col in drops.T])  # per link
    want = 0.5 + 0.5 * c.burst_lambda ** 7
    assert abs(after.mean() - want) <= 3 * after.std(ddof=1) / np.sqrt(after.size)
    assert abs(after.mean() - 0.9) > 0.2


def test_burst_length_of_independent_loss_is_independent():
    """burst_length = 1 / (1 - loss) makes lam = 0: each attempt is lost with `loss`, whatever
    came before."""
    c = burst_config(loss=0.3, burst_length=1 / 0.7)
    assert abs(c.burst_lambda) < 1e-12
    drops = burst_drop_matrix(c, seed=2, ticks=3000).astype(int)
    se = np.sqrt(0.3 * 0.7 / drops.size)
    assert abs(drops.mean() - 0.3) <= 3 * se
    after = drops[1:][drops[:-1] == 1]
    assert abs(after.mean() - 0.3) <= 3 * np.sqrt(0.3 * 0.7 / after.size)


@pytest.mark.parametrize("comms, key", [
    ({"loss_model": "burst", "loss": 1.0}, "comms.loss"),
    ({"loss_model": "burst", "loss": 0.8, "burst_length": 3.0}, "comms.burst_length"),
    ({"loss_model": "gilbert"}, "comms.loss_model"),
    ({"jitter": -1}, "comms.jitter"),
    ({"jitter": 1.5}, "comms.jitter"),
    ({"burst_length": 0.5}, "comms.burst_length"),
    ({"burst_length": "x"}, "comms.burst_length"),
    ({"burst_p_good_bad": 0.1}, "comms.burst_p_good_bad"),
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
    cfg = small(robots=4, steps=900, latency=2, jitter=3, loss_model="burst", loss=0.4,
                burst_length=6.0)
    inline = run_inline(cfg, tmp_path / "inline", progress=False)
    dist = run_distributed(cfg, tmp_path / "dist", progress=False)
    a = (tmp_path / "inline" / "generations.csv").read_bytes()
    assert a.count(b"\n") > 10
    assert a == (tmp_path / "dist" / "generations.csv").read_bytes()
    assert dist["ok"] and inline["lost"] > 0
    for key in ("broadcasts", "deliveries", "lost", "swarm_fitness"):
        assert dist[key] == inline[key], key


def test_burst_at_the_independent_length_gives_independent_loss_records(tmp_path: Path):
    """At loss 0.5, burst_length 2 = 1 / (1 - loss) makes lam exactly 0: the burst model then
    drops the same deliveries as independent loss, draw for draw (docs/robustness.md: the burst
    sweep's first level), so the records are the same bytes."""
    a = run_inline(small(loss=0.5), tmp_path / "independent", progress=False)
    b = run_inline(small(loss=0.5, loss_model="burst", burst_length=2.0), tmp_path / "burst",
                   progress=False)
    assert a["lost"] > 1000 and (a["lost"], a["deliveries"]) == (b["lost"], b["deliveries"])
    for name in ("generations.csv", "pools.csv"):
        assert (tmp_path / "independent" / name).read_bytes() == \
            (tmp_path / "burst" / name).read_bytes()
