"""The world after pymunk's step, in one compiled call: poses and odometry, food collection and
respawn, sensing (the kernels of world/sensors.py and world/arena.py, in that order).

A food item taken is put back at once where arena.try_spot finds room, trying the items in id
order. The uniforms each attempt takes come from a look-ahead buffer filled from the world's
generator (rng.random(size)); it is the only thing that draws from that generator once the world
is placed, so the attempts see the same doubles, in the same order, as two rng.random() each.
"""

import numpy as np
from swarmevo.shared.jit import kernel
from swarmevo.world import arena, sensors
from swarmevo.world.arena import try_spot
from swarmevo.world.sensors import collect_food, read_poses, sense

DONE, REFILL, CROWDED = 0, 1, 2
"""update's results: finished; the uniforms ran out (refill the buffer, set the cursor to 0 and
call again with resume); an item found no room in arena.ATTEMPTS attempts."""
NEXT, ATTEMPTS, CURSOR, TAKEN, TOTAL = range(5)
"""update's state entries: the next item to put back, the attempts spent on it, the position in
the uniforms buffer, the items taken this tick, the items taken so far."""


@kernel(depends=(arena, sensors))
def update(resume: bool, raw: np.ndarray, positions: np.ndarray, angles: np.ndarray,
           heading: np.ndarray, readings: np.ndarray, max_speed: float, max_turn: float,
           food: np.ndarray, walls: np.ndarray, robot_radius: float, food_radius: float,
           sensor_range: float, ray_cos: np.ndarray, ray_sin: np.ndarray, with_food: bool,
           food_through_walls: bool, width: float, height: float,
           cell: float, nx: int, ny: int, wall_start: np.ndarray, wall_index: np.ndarray,
           robot_start: np.ndarray, robot_order: np.ndarray, food_start: np.ndarray,
           food_order: np.ndarray, collected_by: np.ndarray, collected: np.ndarray,
           uniforms: np.ndarray, state: np.ndarray, dirs: np.ndarray, wall: np.ndarray,
           kernels: np.ndarray, offsets: np.ndarray) -> int:
    """Poses from pymunk's records `raw` (read_poses), food taken (collect_food) and put back,
    then the readings (sense: the sensor groups' kernels at `kernels`, their columns from
    `offsets`); returns DONE, REFILL or CROWDED (state: NEXT .. TAKEN)."""
    if not resume:
        read_poses(raw, positions, angles, heading, readings, max_speed, max_turn)
        state[NEXT] = 0
        state[ATTEMPTS] = 0
        state[TAKEN] = 0
        if with_food:
            state[TAKEN] = collect_food(positions, food, robot_radius, food_radius, cell, nx, ny,
                                        food_start, food_order, collected_by, collected)
            state[TOTAL] += state[TAKEN]
    if state[TAKEN] > 0:
        n = positions.shape[0]
        n_food = food.shape[0]
        for j in range(state[NEXT], n_food):
            if collected_by[j] < 0:
                continue
            food[j, 0] = -1e9
            food[j, 1] = -1e9
            while True:
                c = state[CURSOR]
                if c + 2 > uniforms.shape[0]:
                    state[NEXT] = j
                    return REFILL
                if state[ATTEMPTS] == arena.ATTEMPTS:
                    state[NEXT] = j
                    return CROWDED
                state[CURSOR] = c + 2
                state[ATTEMPTS] += 1
                x, y = try_spot(uniforms[c], uniforms[c + 1], width, height, food_radius, walls,
                                positions, robot_radius, n, food, food_radius, n_food)
                if x == x:
                    food[j, 0] = x
                    food[j, 1] = y
                    state[ATTEMPTS] = 0
                    break
        state[NEXT] = n_food
    sense(positions, heading, food, walls, robot_radius, food_radius, sensor_range, ray_cos,
          ray_sin, with_food, food_through_walls, width, height, cell, nx, ny, wall_start,
          wall_index, robot_start, robot_order, with_food and state[TAKEN] == 0, food_start,
          food_order, dirs, wall, kernels, offsets, readings)
    return DONE
