"""Cost of the rerun recorder: per-tick time and bytes per recorded tick, on synthetic data.

Run from the repository root: ``python -m bench.recording_cost [--ticks 100000]``.

A synthetic swarm (50 robots, 150 food, 1000 x 1000 arena, roborobo-like scale: radius 5,
speed 2 per tick, comms range 64, T_e + T_l ~ 2200, T_l = 200) is precomputed for a cycle of
ticks and replayed, so the loop costs the same with and without the recorder; the difference
is the recorder's cost, including the every-tick calls and opening/closing the file. The
cycle is long (40,000 ticks) because rerun LZ4-compresses chunks: a short replayed cycle
repeats rows within a chunk and shows unrealistically small files. The with/without
comparison on a real inline run belongs with the runner's benchmark.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from swarmevo.analysis.live.rrd_writer import DEFAULT_EVERY, Recording

ARENA = 1000.0
RADIUS = 5.0
FOOD_RADIUS = 3.0
COMMS = 64.0
FULL_RUN = 500_000


class Swarm:
    """Precomputed synthetic ticks, replayed cyclically."""

    def __init__(self, n: int, n_food: int, cycle: int, food_rate: float, loss: float,
                 to_listeners: bool, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.n = n
        pos = rng.uniform(RADIUS, ARENA - RADIUS, (n, 2))
        ang = rng.uniform(0, 2 * np.pi, n)
        self.pos = np.empty((cycle, n, 2))
        self.ang = np.empty((cycle, n))
        for t in range(cycle):
            ang = ang + rng.normal(0, 0.1, n)
            pos = np.clip(pos + 2.0 * np.stack((np.cos(ang), np.sin(ang)), axis=1), RADIUS, ARENA - RADIUS)
            self.pos[t], self.ang[t] = pos, ang
        period = 2200
        phase = rng.integers(0, period, n)
        self.period = period
        self.listening = ((np.arange(cycle)[:, None] + phase) % period) >= period - 200
        ends = ((np.arange(cycle)[:, None] + phase) % period) == period - 1
        self.ends = [np.flatnonzero(row) for row in ends]
        self.food = rng.uniform(0, ARENA, (n_food, 2))
        self.food_events = rng.random(cycle) < food_rate
        self.food_new = rng.uniform(0, ARENA, (cycle, 2))
        self.food_slot = rng.integers(0, n_food, cycle)
        rays = rng.random((997, n, 8))  # only with --rays; a prime cycle that never aligns with `every`
        self.rays = np.concatenate((rays, rays), axis=2)  # the sensor columns: obstacle, food rays
        empty = np.zeros(0, dtype=np.int64)
        self.sent: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        n_pairs = 0
        for t in range(cycle):
            d = np.hypot(*(self.pos[t][:, None] - self.pos[t][None]).transpose(2, 0, 1))
            ok = (d < COMMS) & ~np.eye(n, dtype=bool) & ~self.listening[t][:, None]
            if to_listeners:
                ok &= self.listening[t][None, :]
            s, r = np.nonzero(ok)
            lost = rng.random(s.size) < loss
            self.sent.append((s[~lost], r[~lost], s[lost], r[lost]) if s.size else (empty,) * 4)
            n_pairs += s.size
        self.pairs_per_tick = n_pairs / cycle


def segment(swarm: Swarm, rec: Recording | None, start: int, ticks: int, rays: bool) -> float:
    """Seconds to run ticks [start, start + ticks) of the replay, feeding ``rec`` (None: no recorder)."""
    cycle = len(swarm.pos)
    food = swarm.food  # the food array a runner mutates in place
    t0 = time.perf_counter()
    for t in range(start, start + ticks):
        c = t % cycle
        if swarm.food_events[c]:
            food[swarm.food_slot[c]] = swarm.food_new[c]
        s, r, ls, lr = swarm.sent[c]  # the arrays a runner has at hand, fetched with or without recorder
        pos, ang, listening = swarm.pos[c], swarm.ang[c], swarm.listening[c]
        ray = swarm.rays[t % len(swarm.rays)] if rays else None
        ended, generation_done = swarm.ends[c].tolist(), t % swarm.period == 0
        if rec is not None:
            rec.world_state(t, pos, ang, listening, food, ray)
            rec.deliveries(t, s, r, ls, lr)
            for robot in ended:  # ~50 generation records per 2200 ticks
                rec.generation(robot, t // swarm.period, t, float(robot))
            if generation_done:
                rec.swarm_fitness(t // swarm.period, float(t), t)
    return time.perf_counter() - t0


def recorder(path: Path, n: int, every: int, rays: bool) -> Recording:
    walls = np.array([[0, 0, ARENA, 0], [ARENA, 0, ARENA, ARENA], [ARENA, ARENA, 0, ARENA], [0, ARENA, 0, 0]])
    return Recording(path, config_toml="[bench]\nsynthetic = true\n", walls=walls, robot_radius=RADIUS,
                     food_radius=FOOD_RADIUS, n_robots=n, every=every, record_rays=rays)


def measure(swarm: Swarm, path: Path, every: int, ticks: int, segments: int, rays: bool) -> dict:
    """Per-tick cost (min over alternating segments, so that a busy machine's spikes drop out) and size."""
    t0 = time.perf_counter()
    rec = recorder(path, swarm.n, every, rays)
    opened = time.perf_counter() - t0
    seg = ticks // segments
    base, cost = [], []
    for i in range(segments):
        base.append(segment(swarm, None, i * seg, seg, rays))
        cost.append(segment(swarm, rec, i * seg, seg, rays))
    t0 = time.perf_counter()
    rec.close()
    closed = time.perf_counter() - t0
    return dict(us=(min(cost) - min(base)) / seg * 1e6, size=path.stat().st_size,
                recorded=-(-seg * segments // every), open_close_ms=(opened + closed) * 1e3)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, default=50)
    p.add_argument("--food", type=int, default=150)
    p.add_argument("--ticks", type=int, default=100_000, help="ticks per setting (every=1: at most 20,000)")
    p.add_argument("--segments", type=int, default=10, help="alternating with/without segments per setting")
    p.add_argument("--every", type=int, nargs="*", default=sorted({1, 5, 10, 20, DEFAULT_EVERY, 50}))
    p.add_argument("--food-rate", type=float, default=0.25, help="food items eaten per tick, whole swarm")
    p.add_argument("--loss", type=float, default=0.1)
    p.add_argument("--to-listeners", action="store_true", help="deliveries only to listening robots")
    p.add_argument("--rays", action="store_true")
    p.add_argument("--cycle", type=int, default=40_000, help="ticks of synthetic data before it repeats")
    a = p.parse_args()

    swarm = Swarm(a.robots, a.food, a.cycle, a.food_rate, a.loss, a.to_listeners)
    print(f"{a.robots} robots, {a.food} food, {swarm.pairs_per_tick:.1f} deliveries/tick (loss {a.loss}), "
          f"food eaten {a.food_rate}/tick, rays {'on' if a.rays else 'off'}")
    with tempfile.TemporaryDirectory() as tmp:
        empty = Path(tmp, "empty.rrd")
        recorder(empty, a.robots, 1, a.rays).close()
        static = empty.stat().st_size
        print(f"static part (config, walls, styles, blueprint): {static / 1024:.1f} KiB\n")
        print(f"{'every':>6} {'ticks':>8} {'us/tick':>8} {'B/rec.tick':>10} {f'MB@{FULL_RUN // 1000}k':>9}"
              f" {'open+close ms':>14}")
        for every in [10**9, *a.every]:
            ticks = min(a.ticks, 20_000 * every)
            m = measure(swarm, Path(tmp, f"e{every}.rrd"), every, ticks, a.segments, a.rays)
            if every == 10**9:
                print(f"{'none':>6} {ticks:>8} {m['us']:>8.2f} {'-':>10} {'-':>9} {m['open_close_ms']:>14.0f}"
                      "   (the every-tick calls alone)")
                continue
            per_rec = (m["size"] - static) / m["recorded"]
            full = (static + per_rec * (FULL_RUN // every)) / 1e6
            print(f"{every:>6} {ticks:>8} {m['us']:>8.2f} {per_rec:>10.0f} {full:>9.1f}"
                  f" {m['open_close_ms']:>14.0f}")


if __name__ == "__main__":
    main()
