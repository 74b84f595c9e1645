"""The sensor model and the other per-tick spatial kernels, compiled with numba.

A robot's readings are its task's sensor groups (shared.tasks.Task.groups), each filled by its
kernel, a function of the SENSING arguments that `sense` calls by address once it has found every
robot's rays and their first walls: obstacle_rays (walls and other robots) and food_rays (food
items) here. Rays start at the robot's centre; a ray's reading is the distance from the robot's
rim to the first hit, divided by the sensor range (1.0 = nothing in range, 0.0 = touching). Ray
k points at heading + the k-th angle of the world's ray layout (shared.tasks.RAY_LAYOUTS). Walls
are zero-thickness segments, robots and food items discs. Candidate discs come from a uniform
grid whose cell is at least the sensing reach, so a robot looks at its 3 x 3 neighbourhood only;
candidate walls from the same grid (bin_walls: the walls that can be within reach of some point
of the cell), so a robot tests those only.

Headings enter as their unit vectors, heading (N, 2) = (cos, sin) of each robot's angle,
computed once per change of angle (read_poses, and World.place) for the kernels that need them.

All parameters are arguments (a cached kernel bakes imported globals in as constants).
"""

import importlib
import inspect
from collections.abc import Callable

import numpy as np
from numba import types
from numba.core.dispatcher import Dispatcher
from swarmevo.shared import jit
from swarmevo.shared.jit import kernel
from swarmevo.shared.tasks import SensorGroup, Task
from swarmevo.world import arena
from swarmevo.world.arena import point_segment_distance


@kernel
def bin_points(points: np.ndarray, n: int, cell: float, nx: int, ny: int,
               start: np.ndarray, order: np.ndarray) -> None:
    """Counting sort of the first n points into an nx x ny grid: order[start[c]:start[c+1]]."""
    start[:] = 0
    for i in range(n):
        cx = min(nx - 1, max(0, int(points[i, 0] / cell)))
        cy = min(ny - 1, max(0, int(points[i, 1] / cell)))
        start[cy * nx + cx + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    for i in range(n):
        cx = min(nx - 1, max(0, int(points[i, 0] / cell)))
        cy = min(ny - 1, max(0, int(points[i, 1] / cell)))
        c = cy * nx + cx
        order[fill[c]] = i
        fill[c] += 1


@kernel
def ray_disc(px: float, py: float, ux: float, uy: float, cx: float, cy: float, radius: float) -> float:
    """Distance from p along unit u to the disc (0 if p is inside); -1 on a miss."""
    wx = px - cx
    wy = py - cy
    b = wx * ux + wy * uy
    cc = wx * wx + wy * wy - radius * radius
    if cc <= 0.0:
        return 0.0
    disc = b * b - cc
    if disc < 0.0:
        return -1.0
    s = -b - np.sqrt(disc)
    if s < 0.0:
        return -1.0
    return s


@kernel
def ray_segment(px: float, py: float, ux: float, uy: float,
                x0: float, y0: float, x1: float, y1: float) -> float:
    """Distance from p along unit u to the segment; -1 on a miss (parallel rays miss)."""
    dx = x1 - x0
    dy = y1 - y0
    denom = ux * dy - uy * dx
    if denom == 0.0:
        return -1.0
    ax = x0 - px
    ay = y0 - py
    s = (ax * dy - ay * dx) / denom
    t = (ax * uy - ay * ux) / denom
    if t < 0.0 or t > 1.0 or s < 0.0:
        return -1.0
    return s


@kernel
def activation(s: float, robot_radius: float, sensor_range: float) -> float:
    """Reading for a hit at centre distance s (s < 0: miss)."""
    if s < 0.0:
        return 1.0
    d = s - robot_radius
    if d <= 0.0:
        return 0.0
    if d >= sensor_range:
        return 1.0
    return d / sensor_range


@kernel
def bin_walls(walls: np.ndarray, reach: float, cell: float, nx: int, ny: int,
              start: np.ndarray, index: np.ndarray) -> int:
    """The walls of each cell of the nx x ny grid, index[start[c]:start[c+1]] in wall order: every
    wall whose distance from some point of the cell may be at most `reach` (its distance from the
    cell's centre is at most reach + half the cell's diagonal, with a margin for rounding), so a
    wall left out is farther than `reach` from every point of the cell. start has nx * ny + 1
    entries, index room for nx * ny * len(walls); returns the entries of index used."""
    lim = reach + 0.5 * np.sqrt(2.0) * cell
    lim += 1e-9 * (1.0 + lim)
    count = 0
    for cy in range(ny):
        for cx in range(nx):
            start[cy * nx + cx] = count
            mx = (cx + 0.5) * cell
            my = (cy + 0.5) * cell
            for w in range(walls.shape[0]):
                if point_segment_distance(mx, my, walls[w, 0], walls[w, 1], walls[w, 2],
                                          walls[w, 3]) <= lim:
                    index[count] = w
                    count += 1
    start[nx * ny] = count
    return count


SENSING = (
    ("positions", types.float64[:, ::1]),
    ("heading", types.float64[:, ::1]),
    ("dirs", types.float64[:, :, ::1]),
    ("wall", types.float64[:, ::1]),
    ("walls", types.float64[:, ::1]),
    ("food", types.float64[:, ::1]),
    ("robot_radius", types.float64),
    ("food_radius", types.float64),
    ("sensor_range", types.float64),
    ("food_through_walls", types.boolean),
    ("width", types.float64),
    ("height", types.float64),
    ("cell", types.float64),
    ("nx", types.int64),
    ("ny", types.int64),
    ("robot_start", types.int64[::1]),
    ("robot_order", types.int64[::1]),
    ("food_start", types.int64[::1]),
    ("food_order", types.int64[::1]),
    ("out", types.float64[:, ::1]),
    ("offset", types.int64),
)
"""A sensor group's kernel (shared.tasks.SensorGroup) is a function of these arguments, in this
order and named so, that fills columns offset.. of out (N, S + 2), one row per robot: positions
(N, 2), heading (N, 2) = (cos, sin) of each angle, dirs (N, R, 2) the unit vector of each robot's
ray k (the world's ray layout), wall (N, R) the distance from the centre along each ray to its
first wall (-1: none of the walls within reach), walls (W, 4), food (F, 2) (F = 0 without food),
the world's radii, sensor range, food_rays_through_walls and arena size, and the grid of
bin_points: cell, nx x ny cells, robots and food binned (robot_order[robot_start[c]:robot_start[c
+ 1]] are the robots of cell c = cy * nx + cx; food likewise, binned only in a task with food)."""
SENSING_TYPES = tuple(t for _, t in SENSING)
call_group = jit.caller(SENSING_TYPES)
"""call_group(address, (the SENSING arguments)): a group's kernel from compiled code."""


@kernel
def cell_of(x: float, cell: float, n: int) -> int:
    """The grid column (or row) of coordinate x, clamped to the grid's n cells."""
    return min(n - 1, max(0, int(x / cell)))


@kernel(depends=(arena, jit))
def sense(positions: np.ndarray, heading: np.ndarray, food: np.ndarray, walls: np.ndarray,
          robot_radius: float, food_radius: float, sensor_range: float,
          ray_cos: np.ndarray, ray_sin: np.ndarray, with_food: bool, food_through_walls: bool,
          width: float, height: float, cell: float, nx: int, ny: int, wall_start: np.ndarray,
          wall_index: np.ndarray, robot_start: np.ndarray, robot_order: np.ndarray,
          food_binned: bool, food_start: np.ndarray, food_order: np.ndarray, dirs: np.ndarray,
          wall: np.ndarray, kernels: np.ndarray, offsets: np.ndarray, out: np.ndarray) -> None:
    """The readings of every robot: robots (and, with food, food items) binned, each robot's rays
    (dirs) and their first walls (wall), then each sensor group's kernel, at `kernels` (addresses,
    group_addresses), filling the columns from its offset on (the rows may go on: the world's
    readings rows end with the odometry). wall_start, wall_index: bin_walls of `walls` for the
    reach robot_radius + sensor_range (a robot outside the grid tests every wall). food_binned:
    food_start and food_order already hold bin_points of `food` (collect_food's, when no item
    moved since)."""
    n = positions.shape[0]
    n_walls = walls.shape[0]
    n_rays = ray_cos.shape[0]
    reach = robot_radius + sensor_range
    bin_points(positions, n, cell, nx, ny, robot_start, robot_order)
    if with_food and not food_binned:
        bin_points(food, food.shape[0], cell, nx, ny, food_start, food_order)
    for i in range(n):
        px = positions[i, 0]
        py = positions[i, 1]
        ca = heading[i, 0]
        sa = heading[i, 1]
        for k in range(n_rays):
            dirs[i, k, 0] = ca * ray_cos[k] - sa * ray_sin[k]
            dirs[i, k, 1] = sa * ray_cos[k] + ca * ray_sin[k]
            wall[i, k] = -1.0
        cxi = cell_of(px, cell, nx)
        cyi = cell_of(py, cell, ny)
        inside = 0.0 <= px < nx * cell and 0.0 <= py < ny * cell
        first = wall_start[cyi * nx + cxi] if inside else 0
        last = wall_start[cyi * nx + cxi + 1] if inside else n_walls
        for q in range(first, last):
            w = wall_index[q] if inside else q
            x0, y0, x1, y1 = walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3]
            if point_segment_distance(px, py, x0, y0, x1, y1) > reach:
                continue
            for k in range(n_rays):
                s = ray_segment(px, py, dirs[i, k, 0], dirs[i, k, 1], x0, y0, x1, y1)
                if s >= 0.0 and (wall[i, k] < 0.0 or s < wall[i, k]):
                    wall[i, k] = s
    for g in range(kernels.shape[0]):
        call_group(kernels[g], (positions, heading, dirs, wall, walls, food, float(robot_radius),
                                float(food_radius), float(sensor_range), food_through_walls,
                                float(width), float(height), float(cell), nx, ny, robot_start,
                                robot_order, food_start, food_order, out, offsets[g]))


@kernel
def obstacle_rays(positions, heading, dirs, wall, walls, food, robot_radius, food_radius,
                  sensor_range, food_through_walls, width, height, cell, nx, ny, robot_start,
                  robot_order, food_start, food_order, out, offset) -> None:
    """The obstacle group (SENSING): each ray's first hit among the walls and the other robots'
    discs."""
    n_rays = dirs.shape[1]
    best = np.empty(n_rays)
    reach = robot_radius + sensor_range
    lim = (reach + robot_radius) ** 2
    for i in range(positions.shape[0]):
        px = positions[i, 0]
        py = positions[i, 1]
        for k in range(n_rays):
            best[k] = wall[i, k]
        cxi = cell_of(px, cell, nx)
        cyi = cell_of(py, cell, ny)
        for gy in range(max(0, cyi - 1), min(ny, cyi + 2)):
            for gx in range(max(0, cxi - 1), min(nx, cxi + 2)):
                c = gy * nx + gx
                for q in range(robot_start[c], robot_start[c + 1]):
                    j = robot_order[q]
                    if j == i:
                        continue
                    dx = positions[j, 0] - px
                    dy = positions[j, 1] - py
                    if dx * dx + dy * dy > lim:
                        continue
                    for k in range(n_rays):
                        s = ray_disc(px, py, dirs[i, k, 0], dirs[i, k, 1],
                                     positions[j, 0], positions[j, 1], robot_radius)
                        if s >= 0.0 and (best[k] < 0.0 or s < best[k]):
                            best[k] = s
        for k in range(n_rays):
            out[i, offset + k] = activation(best[k], robot_radius, sensor_range)


@kernel
def food_rays(positions, heading, dirs, wall, walls, food, robot_radius, food_radius,
              sensor_range, food_through_walls, width, height, cell, nx, ny, robot_start,
              robot_order, food_start, food_order, out, offset) -> None:
    """The food group (SENSING): each ray's first hit among the food items' discs, through
    robots; through walls too unless `food_through_walls` is false, when an item behind the
    ray's first wall is not seen."""
    n_rays = dirs.shape[1]
    best = np.empty(n_rays)
    reach = robot_radius + sensor_range
    lim = (reach + food_radius) ** 2
    for i in range(positions.shape[0]):
        px = positions[i, 0]
        py = positions[i, 1]
        for k in range(n_rays):
            best[k] = -1.0
        cxi = cell_of(px, cell, nx)
        cyi = cell_of(py, cell, ny)
        for gy in range(max(0, cyi - 1), min(ny, cyi + 2)):
            for gx in range(max(0, cxi - 1), min(nx, cxi + 2)):
                c = gy * nx + gx
                for q in range(food_start[c], food_start[c + 1]):
                    j = food_order[q]
                    dx = food[j, 0] - px
                    dy = food[j, 1] - py
                    if dx * dx + dy * dy > lim:
                        continue
                    for k in range(n_rays):
                        s = ray_disc(px, py, dirs[i, k, 0], dirs[i, k, 1], food[j, 0], food[j, 1],
                                     food_radius)
                        if s >= 0.0 and (best[k] < 0.0 or s < best[k]) and \
                                (food_through_walls or wall[i, k] < 0.0 or s < wall[i, k]):
                            best[k] = s
        for k in range(n_rays):
            out[i, offset + k] = activation(best[k], robot_radius, sensor_range)


_KERNELS: dict[str, Callable] = {}
"""Each group kernel resolved so far, by its "module:function" (kept alive: the world calls
its compiled code by address)."""


def group_kernel(group: SensorGroup) -> Callable:
    """The compiled kernel of `group`: its "module:function" imported (a plain Python function
    compiled with shared.jit.kernel), checked to take the SENSING arguments by name."""
    found = _KERNELS.get(group.kernel)
    if found is not None:
        return found
    module, _, name = group.kernel.partition(":")
    try:
        function = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as e:
        raise ValueError(f"sensor group {group.name}: cannot import its kernel {group.kernel!r} "
                         f"({type(e).__name__}: {e})") from None
    if not isinstance(function, Dispatcher):
        function = jit.kernel(function)
    names = tuple(inspect.signature(function.py_func).parameters)
    if names != tuple(n for n, _ in SENSING):
        raise ValueError(f"sensor group {group.name}: its kernel {group.kernel} takes "
                         f"({', '.join(names)}), not world.sensors.SENSING's arguments")
    _KERNELS[group.kernel] = function
    return function


def group_addresses(task: Task) -> tuple[np.ndarray, np.ndarray]:
    """(addresses, offsets) of the task's sensor groups, in order, as `sense` takes them."""
    addresses = [jit.address(group_kernel(p.group), SENSING_TYPES) for p in task.groups]
    return (np.array(addresses, dtype=np.int64),
            np.array([p.offset for p in task.groups], dtype=np.int64))


@kernel
def collect_food(positions: np.ndarray, food: np.ndarray, robot_radius: float, food_radius: float,
                 cell: float, nx: int, ny: int, food_start: np.ndarray, food_order: np.ndarray,
                 collected_by: np.ndarray, collected: np.ndarray) -> int:
    """Assign each food item overlapped by a robot disc to the lowest-id robot overlapping it.

    collected_by (F,) gets the robot id or -1; collected (N,) the count per robot. Returns the total.
    A robot looks in the cells its disc's bounding box touches (widened by one unit, far beyond
    any rounding), leaving food_start and food_order binning `food`.
    """
    n_food = food.shape[0]
    bin_points(food, n_food, cell, nx, ny, food_start, food_order)
    collected_by[:] = -1
    collected[:] = 0
    lim = (robot_radius + food_radius) ** 2
    box = robot_radius + food_radius + 1.0
    total = 0
    for i in range(positions.shape[0]):
        px = positions[i, 0]
        py = positions[i, 1]
        x0 = min(nx - 1, max(0, int((px - box) / cell)))
        x1 = min(nx - 1, max(0, int((px + box) / cell)))
        y0 = min(ny - 1, max(0, int((py - box) / cell)))
        y1 = min(ny - 1, max(0, int((py + box) / cell)))
        for gy in range(y0, y1 + 1):
            for gx in range(x0, x1 + 1):
                c = gy * nx + gx
                for q in range(food_start[c], food_start[c + 1]):
                    j = food_order[q]
                    if collected_by[j] >= 0:
                        continue
                    dx = food[j, 0] - px
                    dy = food[j, 1] - py
                    if dx * dx + dy * dy < lim:
                        collected_by[j] = i
                        collected[i] += 1
                        total += 1
    return total


@kernel
def command_velocities(actions: np.ndarray, heading: np.ndarray, max_speed: float,
                       max_turn: float, v_t_min: float, records: np.ndarray) -> None:
    """Write (vx, vy, w) per robot into pymunk batch records (rows beyond N are left zero); the
    commanded v_t is clipped to [v_t_min, 1] (-1: signed motors, 0: forward-only), v_r to [-1, 1]."""
    for i in range(actions.shape[0]):
        vt = min(1.0, max(v_t_min, actions[i, 0])) * max_speed
        vr = min(1.0, max(-1.0, actions[i, 1])) * max_turn
        records[i, 0] = heading[i, 0] * vt
        records[i, 1] = heading[i, 1] * vt
        records[i, 2] = vr


@kernel
def set_heading(angles: np.ndarray, heading: np.ndarray) -> None:
    """heading[i] = (cos, sin) of angles[i], for every robot."""
    for i in range(angles.shape[0]):
        heading[i, 0] = np.cos(angles[i])
        heading[i, 1] = np.sin(angles[i])


@kernel
def read_poses(raw: np.ndarray, positions: np.ndarray, angles: np.ndarray, heading: np.ndarray,
               readings: np.ndarray, max_speed: float, max_turn: float) -> None:
    """Copy poses from pymunk records (angle, x, y) and set each robot's odometry, the last two
    entries of its readings row, to its achieved normalised speeds (along the heading it had);
    then its heading to the new angle's."""
    v = readings.shape[1] - 2
    for i in range(positions.shape[0]):
        a = raw[3 * i]
        x = raw[3 * i + 1]
        y = raw[3 * i + 2]
        ca = heading[i, 0]
        sa = heading[i, 1]
        vt = ((x - positions[i, 0]) * ca + (y - positions[i, 1]) * sa) / max_speed
        vr = (a - angles[i]) / max_turn
        readings[i, v] = min(1.0, max(-1.0, vt))
        readings[i, v + 1] = min(1.0, max(-1.0, vr))
        positions[i, 0] = x
        positions[i, 1] = y
        angles[i] = a
        heading[i, 0] = np.cos(a)
        heading[i, 1] = np.sin(a)
