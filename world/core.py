"""The world core: pymunk bodies and collisions, food, and sensor readings for all robots."""

import math

import numpy as np
import pymunk
from swarmevo.shared import jit
from swarmevo.shared.tasks import Task, ray_angles
from swarmevo.world import arena, sensors, update
from swarmevo.world.bodies import Bodies
from swarmevo.world.config import WorldConfig

UNIFORMS = 512
"""Uniforms drawn from the world's generator at a time for respawning food (world/update.py)."""


class World:
    """All robots' bodies in one pymunk space, stepped with commanded (v_t, v_r) in [-1, 1].

    After construction and after every `step`, these arrays hold the current tick's state
    (they are updated in place; copy what you keep):
    positions (N, 2), angles (N,), readings (N, S + 2) = each robot's row as SENSE carries it
    (shared/tasks.py), whose views are sensors (N, S: the task's sensor groups, each in its
    columns, `groups`) and odometry (N, 2) = achieved (v_t, v_r) of the last step, normalised
    and clipped to [-1, 1]; collected (N,) food items taken in the last step, food (F, 2).
    Move a robot only with `place` (the world keeps each heading's unit vector, `heading`
    (N, 2), with its angle).

    step(actions) = command(actions) (the velocities pymunk is given) + advance() (pymunk's
    step, then poses, food and readings: world/update.py).
    """

    def __init__(self, config: WorldConfig, n_robots: int, task: Task,
                 rng: np.random.Generator) -> None:
        self.config = config
        self.n = n_robots
        self.foraging = foraging = task.food
        self.rng = rng
        self.tick = 0
        self.walls = arena.walls(config)
        self.max_turn = math.radians(config.max_turn_deg)
        self.v_t_min = 0.0 if config.motors == "forward" else -1.0
        r, rf = config.robot_radius, config.food_radius
        self.cell = r + config.sensor_range + max(r, rf)
        self.nx = int(config.width // self.cell) + 1
        self.ny = int(config.height // self.cell) + 1
        cells = self.nx * self.ny + 1
        self._robot_start = np.zeros(cells, dtype=np.int64)
        self._robot_order = np.zeros(n_robots, dtype=np.int64)
        n_food = config.food if foraging else 0
        self._food_start = np.zeros(cells, dtype=np.int64)
        self._food_order = np.zeros(max(n_food, 1), dtype=np.int64)
        self._collected_by = np.full(n_food, -1, dtype=np.int64)
        self._wall_start = np.zeros(cells, dtype=np.int64)
        self._wall_index = np.zeros((cells - 1) * len(self.walls), dtype=np.int64)
        used = sensors.bin_walls(self.walls, r + config.sensor_range, self.cell, self.nx, self.ny,
                                 self._wall_start, self._wall_index)
        self._wall_index = self._wall_index[:used].copy()
        self._uniforms = np.zeros(UNIFORMS)
        self._state = np.zeros(5, dtype=np.int64)
        self._state[update.CURSOR] = UNIFORMS  # drawn at the first respawn
        angles = np.array(ray_angles(config.ray_layout))
        self._ray_cos = np.cos(angles)
        self._ray_sin = np.sin(angles)
        self.groups = task.groups
        """The task's sensor groups, each with its offset in a readings row (shared/tasks.py)."""
        self._kernels, self._offsets = sensors.group_addresses(task)
        self._dirs = np.zeros((n_robots, len(angles), 2))
        self._wall = np.zeros((n_robots, len(angles)))

        self.positions = np.zeros((n_robots, 2))
        self.angles = np.zeros(n_robots)
        self.heading = np.zeros((n_robots, 2))
        self.food = np.zeros((n_food, 2))
        s = task.n_sensors
        self.readings = np.zeros((n_robots, s + 2))
        self.sensors = self.readings[:, :s]
        self.odometry = self.readings[:, s:]
        self.sensors[:] = 1.0
        self.collected = np.zeros(n_robots, dtype=np.int64)

        self._place(n_food)
        self._build_space()
        self._sense()
        c = config
        self._update_args = (
            self._bodies.poses, self.positions, self.angles, self.heading, self.readings,
            c.max_speed, self.max_turn, self.food, self.walls, c.robot_radius, c.food_radius,
            c.sensor_range, self._ray_cos, self._ray_sin, self.foraging,
            c.food_rays_through_walls, c.width, c.height, self.cell, self.nx, self.ny,
            self._wall_start, self._wall_index, self._robot_start, self._robot_order,
            self._food_start, self._food_order, self._collected_by, self.collected,
            self._uniforms, self._state, self._dirs, self._wall, self._kernels, self._offsets)
        """update.update's arguments after `resume` (the arrays are updated in place)."""
        self._update = jit.bound(update.update, False, *self._update_args)

    def _place(self, n_food: int) -> None:
        c, rng = self.config, self.rng
        empty = np.zeros((0, 2))
        for i in range(self.n):
            self.positions[i] = arena.free_position(
                rng, c, c.robot_radius, self.walls, self.positions, c.robot_radius, i, empty, 0.0, 0)
        self.angles[:] = rng.uniform(-math.pi, math.pi, self.n)
        sensors.set_heading(self.angles, self.heading)
        for j in range(n_food):
            self.food[j] = self._free_food_spot(j)

    def _free_food_spot(self, n_placed: int) -> tuple[float, float]:
        c = self.config
        return arena.free_position(self.rng, c, c.food_radius, self.walls, self.positions,
                                   c.robot_radius, self.n, self.food, c.food_radius, n_placed)

    def _build_space(self) -> None:
        c = self.config
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        for x0, y0, x1, y1 in self.walls:
            seg = pymunk.Segment(space.static_body, (x0, y0), (x1, y1), 0.0)
            seg.friction = 0.0
            seg.elasticity = 0.0
            space.add(seg)
        self._outer_guard(space)
        self.bodies = []
        for i in range(self.n):
            body = pymunk.Body(1.0, math.inf)
            body.position = tuple(self.positions[i])
            body.angle = float(self.angles[i])
            disc = pymunk.Circle(body, c.robot_radius)
            disc.friction = 0.0
            disc.elasticity = 0.0
            space.add(body, disc)
            self.bodies.append(body)
        self.space = space
        self._bodies = Bodies(space, self.bodies)
        self.velocities = self._bodies.velocities
        """(R, 3) the velocity records pymunk is given at the next advance(); command() fills
        the robots' rows."""

    def _outer_guard(self, space: pymunk.Space) -> None:
        """Thick segments just outside the boundary so no pile-up can push a robot out."""
        w, h, t = self.config.width, self.config.height, 4 * self.config.robot_radius
        for a, b in (((-t, -t), (w + t, -t)), ((w + t, -t), (w + t, h + t)),
                     ((w + t, h + t), (-t, h + t)), ((-t, h + t), (-t, -t))):
            guard = pymunk.Segment(space.static_body, a, b, t)
            guard.friction = 0.0
            guard.elasticity = 0.0
            space.add(guard)

    def place(self, robot: int, position: tuple[float, float], angle: float) -> None:
        """Put a robot at `position` facing `angle` (radians): its body and the pose arrays
        together, then the readings taken again, so the state stays that of one tick."""
        body = self.bodies[robot]
        body.position = (float(position[0]), float(position[1]))
        body.angle = float(angle)
        self.positions[robot] = body.position
        self.angles[robot] = body.angle
        sensors.set_heading(self.angles, self.heading)
        self._sense()

    def step(self, actions: np.ndarray) -> None:
        """Apply (N, 2) commands for one tick, collide, collect and respawn food, then sense."""
        self.command(actions)
        self.advance()

    def command(self, actions: np.ndarray) -> None:
        """The (N, 2) commands as the velocities pymunk is given at the next advance()."""
        c = self.config
        sensors.command_velocities(actions, self.heading, c.max_speed, self.max_turn,
                                   self.v_t_min, self.velocities)

    def advance(self) -> None:
        """One tick with the velocities commanded: pymunk's step, then poses and odometry, food
        taken and put back, and the readings (world/update.py)."""
        self._bodies.step(1.0)
        result = self._update(False, *self._update_args)
        while result != update.DONE:
            if result == update.CROWDED:
                raise arena.crowded(self.config)
            self.rng.random(out=self._uniforms)  # the next UNIFORMS doubles of the stream
            self._state[update.CURSOR] = 0
            result = self._update(True, *self._update_args)
        self.tick += 1

    @property
    def collected_total(self) -> int:
        """Food items taken so far."""
        return int(self._state[update.TOTAL])

    def _sense(self) -> None:
        c = self.config
        sensors.sense(self.positions, self.heading, self.food, self.walls, c.robot_radius,
                      c.food_radius, c.sensor_range, self._ray_cos, self._ray_sin, self.foraging,
                      c.food_rays_through_walls, c.width, c.height, self.cell, self.nx, self.ny,
                      self._wall_start, self._wall_index, self._robot_start, self._robot_order,
                      False, self._food_start, self._food_order, self._dirs, self._wall,
                      self._kernels, self._offsets, self.readings)
