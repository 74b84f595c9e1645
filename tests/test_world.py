import math

import numpy as np
import pytest
from swarmevo.shared.tasks import FORAGING, NAVIGATION
from swarmevo.world import arena, sensors
from swarmevo.world.config import WorldConfig
from swarmevo.world.core import World


def reference_readings(positions, angles, food, walls, r, rf, rng_, with_food, n_rays=8,
                       food_through_walls=True):
    """Brute force: every ray against every wall, robot and food disc, same formulas."""
    n = len(positions)
    out = np.ones((n, 2 * n_rays if with_food else n_rays))
    ray = np.arange(n_rays) * (2 * math.pi / n_rays)
    rc, rs = np.cos(ray), np.sin(ray)
    for i in range(n):
        px, py = positions[i]
        ca, sa = math.cos(angles[i]), math.sin(angles[i])
        for k in range(n_rays):
            ux, uy = ca * rc[k] - sa * rs[k], sa * rc[k] + ca * rs[k]
            hits = [sensors.ray_segment.py_func(px, py, ux, uy, *w) for w in walls]
            wall = min([h for h in hits if h >= 0], default=math.inf)
            hits += [sensors.ray_disc.py_func(px, py, ux, uy, *positions[j], r)
                     for j in range(n) if j != i]
            hits = [h for h in hits if h >= 0]
            out[i, k] = sensors.activation.py_func(min(hits) if hits else -1.0, r, rng_)
            if with_food:
                fh = [sensors.ray_disc.py_func(px, py, ux, uy, *f, rf) for f in food]
                fh = [h for h in fh if h >= 0 and (food_through_walls or h < wall)]
                out[i, n_rays + k] = sensors.activation.py_func(min(fh) if fh else -1.0, r, rng_)
    return out


@pytest.mark.parametrize("crowded", [False, True])
@pytest.mark.parametrize("through_walls", [True, False])
def test_sensor_kernel_matches_brute_force(crowded, through_walls, rng):
    cfg = WorldConfig(width=400, height=300, food=60, food_rays_through_walls=through_walls) \
        if crowded else WorldConfig(food_rays_through_walls=through_walls)
    n = 60 if crowded else 50
    world = World(cfg, n, FORAGING, np.random.default_rng(3 if crowded else 4))
    for _ in range(50):
        world.step(rng.uniform(-1, 1, (n, 2)))
    got = world.sensors
    want = reference_readings(world.positions, world.angles, world.food, world.walls,
                              cfg.robot_radius, cfg.food_radius, cfg.sensor_range, True,
                              food_through_walls=through_walls)
    assert np.array_equal(got, want)
    assert (got < 1).any()


def test_food_behind_a_wall_is_seen_only_through_walls():
    seen = []
    for through in (True, False):
        cfg = WorldConfig(interior_walls=False, food=1, food_rays_through_walls=through)
        world = World(cfg, 1, FORAGING, np.random.default_rng(0))
        # facing the right wall from 30 away; the food item 20 beyond it (outside the arena)
        world.food[0] = (cfg.width + 20.0, 400.0)
        world.place(0, (cfg.width - 30.0, 400.0), 0.0)
        seen.append(world.sensors[0, 8])
    assert seen[0] < 1.0 and seen[1] == 1.0


def test_ray_against_wall_reads_exact_activation():
    cfg = WorldConfig(interior_walls=False)
    world = World(cfg, 1, NAVIGATION, np.random.default_rng(0))
    # centre 40 from the right wall, facing it: rim-to-wall 32 of range 64 -> 0.5
    world.place(0, (cfg.width - 40.0, 400.0), 0.0)
    got = world.sensors.copy()
    assert got[0, 0] == 0.5
    # the rays at +-45 degrees meet the same wall at 40 sqrt(2) from the centre
    assert got[0, 1] == pytest.approx((40 * math.sqrt(2) - 8) / 64, abs=1e-12)
    assert got[0, 7] == pytest.approx(got[0, 1], abs=1e-12)
    assert np.all(got[0, 2:7] == 1.0)
    # facing away: the ray behind (k = 4) sees it
    world.place(0, (cfg.width - 40.0, 400.0), math.pi)
    assert world.sensors[0, 4] == pytest.approx(0.5, abs=1e-12)
    # touching the wall reads 0
    world.place(0, (cfg.width - 8.0, 400.0), 0.0)
    assert world.sensors[0, 0] == 0.0


def test_ray_against_robot_and_food_exact():
    cfg = WorldConfig(interior_walls=False, food=1)
    world = World(cfg, 2, FORAGING, np.random.default_rng(0))
    world.food[0] = (300.0, 440.0)
    world.place(0, (300.0, 400.0), 0.0)
    world.place(1, (340.0, 400.0), math.pi / 2)
    got = world.sensors
    assert got[0, 0] == (40 - 8 - 8) / 64  # robot ahead: centre distance 40, both radii
    assert got[0, 8 + 2] == (40 - 4 - 8) / 64  # food at +90 degrees (ray k = 2)
    assert got[0, 8 + 0] == 1.0


def test_robots_never_leave_the_arena(rng):
    cfg = WorldConfig(width=300, height=200, food=20)
    n = 40
    world = World(cfg, n, FORAGING, np.random.default_rng(1))
    for _ in range(3000):
        world.step(rng.uniform(-1, 1, (n, 2)))
        p = world.positions
        assert p.min() >= 0.0 and p[:, 0].max() <= cfg.width and p[:, 1].max() <= cfg.height


def test_a_robot_commanding_zero_stays_put():
    world = World(WorldConfig(), 1, FORAGING, np.random.default_rng(2))
    before = (world.positions.copy(), world.angles.copy())
    for _ in range(100):
        world.step(np.zeros((1, 2)))
    assert np.array_equal(world.positions, before[0]) and np.array_equal(world.angles, before[1])
    assert np.all(world.odometry == 0.0)


def test_odometry_is_achieved_normalised_speed():
    cfg = WorldConfig(interior_walls=False)
    world = World(cfg, 1, NAVIGATION, np.random.default_rng(0))
    world.place(0, (700.0, 400.0), 0.0)
    world.step(np.array([[0.5, 0.25]]))
    np.testing.assert_allclose(world.odometry[0], [0.5, 0.25], atol=1e-9)
    # driving into a wall achieves nothing
    world.place(0, (cfg.width - 8.0, 400.0), 0.0)
    for _ in range(5):
        world.step(np.array([[1.0, 0.0]]))
    assert abs(world.odometry[0, 0]) < 0.05


def test_food_is_collected_once_and_respawned():
    cfg = WorldConfig(interior_walls=False)
    world = World(cfg, 2, FORAGING, np.random.default_rng(5))
    assert world.food.shape == (150, 2)
    target = world.food[7].copy()
    world.place(0, target + (1.0, 0.0), 0.0)
    world.place(1, target - (1.0, 0.0), 0.0)
    world.step(np.zeros((2, 2)))
    assert world.collected[0] >= 1
    assert world.collected_total == world.collected.sum()
    assert world.food.shape == (150, 2)
    assert not np.array_equal(world.food[7], target)
    # respawned spot is free of robots and inside the arena
    d = np.linalg.norm(world.food[7] - world.positions, axis=1)
    assert d.min() > cfg.robot_radius + cfg.food_radius
    # the lower id takes the item when both overlap it
    assert world.collected[0] >= world.collected[1]


def test_free_position_refuses_an_impossible_arena():
    cfg = WorldConfig(width=100, height=100)
    with pytest.raises(RuntimeError, match="too crowded"):
        World(cfg, 500, NAVIGATION, np.random.default_rng(0))


def test_walls_are_relative_to_arena_size():
    small = arena.walls(WorldConfig(width=700, height=400))
    big = arena.walls(WorldConfig())
    np.testing.assert_allclose(small * 2, big)


def test_the_respawn_buffer_size_changes_nothing(monkeypatch, rng):
    """Food is put back with uniforms from a look-ahead buffer of the world's generator
    (world/update.py); a buffer of two (refilled before every attempt, as if each attempt drew
    rng.random(2)) and the default one give the same food, through many refills mid-tick."""
    import swarmevo.world.core

    def run():
        cfg = WorldConfig(width=300, height=200, food=60)
        world = World(cfg, 30, FORAGING, np.random.default_rng(7))
        moves = np.random.default_rng(8)
        for _ in range(400):
            world.step(moves.uniform(-1, 1, (30, 2)))
        return world.food.copy(), world.collected_total

    default = run()
    monkeypatch.setattr(swarmevo.world.core, "UNIFORMS", 2)
    food, taken = run()
    assert taken == default[1] > 30
    assert np.array_equal(food, default[0])
