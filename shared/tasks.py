"""Tasks and sensor groups: what a task asks of the world, and how a robot scores one tick of it.

World and robot must agree on this (the world senses what the robot's controller reads and
scores), so it lives beside the protocol. A robot's readings each tick, the row SENSE carries,
are its sensor activations group by group in the task's order (`Task.sensors`; each group's
columns are `Task.groups`: the group and its offset in the row), then its achieved (v_t, v_r):
the row has n_sensors + 2 entries.

A sensor group (`SensorGroup`, registered in SENSOR_GROUPS) is data: its name, its width (the
columns it fills), its kernel (the world's compiled function that fills them, named
"module:function" so that only the world imports it) and what else the world and the recording
do for it (food items placed; its columns drawn as rays). The world calls the kernels of a task's
groups in order (world/sensors.py: `sense`, whose SENSING lists a kernel's arguments), SENSE's
length is n_sensors, and the recording slices its ray groups from the row by `Task.groups`.

A task's reward is one function, written once in plain Python over sequences:
`reward(fitness, credited, readings, collected, n_sensors, forward_only)` adds the tick's reward to
the fitness of every robot whose previous action was an evaluation action (`credited`). Small
robot processes run it as it is on Python lists; everything else runs it compiled by numba on
arrays (robot/jit.py), so it uses only indexing, arithmetic, min/max/abs and math, and calls
nothing outside this file (numba's on-disk cache would not notice a change elsewhere).
`forward_only` is robot.navigation_reward == "forward"; a task that has no use for it ignores it.

To add a task: write its reward here and `register(Task(name, sensors, reward))`; to add a sensor
group: `register_group(SensorGroup(...))` and its kernel (docs/extending.md). The CLI, config
validation and experiment axes take their task names from TASKS.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

N_RAYS = 8
"""Rays per ray group, ray k at heading + RAY_LAYOUTS[world.ray_layout][k] degrees."""
RAY_LAYOUTS: dict[str, tuple[float, ...]] = {
    "even": tuple(k * 360.0 / N_RAYS for k in range(N_RAYS)),
    "front": (17.0, 49.0, 90.0, 150.0, 210.0, 270.0, 311.0, 343.0),
}
"""Ray directions, degrees from the heading, counter-clockwise. "even": the article's, every 45
degrees. "front": the e-puck's eight proximity sensors (+-17, +-49, +-90 and +-150 degrees):
four rays look into the front half, two sideways, two back, so the body is no longer front/back
symmetric (left/right it still is)."""


def ray_angles(layout: str) -> tuple[float, ...]:
    """The layout's ray directions in radians from the heading (the one conversion the world and
    the recording share; "even" is k * 2 pi / N_RAYS exactly)."""
    if layout == "even":
        return tuple(k * (2 * math.pi / N_RAYS) for k in range(N_RAYS))
    return tuple(math.radians(a) for a in RAY_LAYOUTS[layout])


@dataclass(frozen=True)
class SensorGroup:
    """One kind of sensor: `width` columns of a robot's readings, each in [0, 1], filled every
    tick by `kernel`, "module:function" of a world kernel with the arguments of
    world.sensors.SENSING (imported by the world only; a plain Python function is compiled by
    numba there). `food`: the world places world.food items (and collects them) in a task that
    reads this group. `ray_rgba`: its columns are one reading per ray of the world's ray layout
    (width N_RAYS), drawn in that colour as rays by a recording with run.record_rays; None: not
    drawn."""

    name: str
    width: int
    kernel: str
    food: bool = False
    ray_rgba: int | None = None

    def __post_init__(self) -> None:
        module, _, function = self.kernel.partition(":")
        if not self.name or self.width < 1 or not module or not function:
            raise ValueError(f"sensor group {self.name!r}: needs a name, a width >= 1 and a "
                             f"kernel 'module:function', got width {self.width}, kernel "
                             f"{self.kernel!r}")
        if self.ray_rgba is not None and self.width != N_RAYS:
            raise ValueError(f"sensor group {self.name}: drawn as rays (ray_rgba), so its width "
                             f"is N_RAYS = {N_RAYS}, not {self.width}")


class Placed(NamedTuple):
    """A sensor group in a task's readings row: its columns start at `offset`."""

    group: SensorGroup
    offset: int

    @property
    def columns(self) -> slice:
        """The group's columns of the readings row."""
        return slice(self.offset, self.offset + self.group.width)


SENSOR_GROUPS: dict[str, SensorGroup] = {}
"""Every sensor group by name, in registration order (a group's place here is its class in a
recording)."""


def register_group(group: SensorGroup) -> SensorGroup:
    """Add `group` to SENSOR_GROUPS (ValueError if another group has its name)."""
    known = SENSOR_GROUPS.setdefault(group.name, group)
    if known != group:
        raise ValueError(f"sensor group {group.name!r} is already registered as {known}")
    return group


OBSTACLE = register_group(SensorGroup("obstacle", N_RAYS, "swarmevo.world.sensors:obstacle_rays",
                                      ray_rgba=0xA0A0A080))
"""Obstacle rays: walls and other robots. Every task reads it first (the behaviour record's
min_obstacle reads its columns, robot/behaviour.py)."""
FOOD = register_group(SensorGroup("food", N_RAYS, "swarmevo.world.sensors:food_rays", food=True,
                                  ray_rgba=0x2CA02C80))
"""Food rays: food items (through robots, and through walls unless
world.food_rays_through_walls is false)."""
N_OUTPUTS = 2
"""Controller outputs: v_t and v_r."""


def genome_size(n_sensors: int) -> int:
    """Genes of the controller (robot/controller.py documents their order): one weight per input
    (sensors, bias, the previous v_t and v_r) per output. Here because the broker checks it."""
    return (n_sensors + 1 + N_OUTPUTS) * N_OUTPUTS


@dataclass(frozen=True)
class Task:
    """A task: its name, the sensor groups its robots read (in order, by name) and its reward.
    `groups` is derived: each group with its offset in the readings row."""

    name: str
    sensors: tuple[str, ...]
    reward: Callable[..., None]
    groups: tuple[Placed, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.sensors or self.sensors[0] != OBSTACLE.name or \
                not set(self.sensors) <= set(SENSOR_GROUPS) or \
                len(set(self.sensors)) != len(self.sensors):
            raise ValueError(f"task {self.name}: sensors must start with 'obstacle' and be "
                             f"distinct, among {', '.join(SENSOR_GROUPS)}")
        placed, offset = [], 0
        for name in self.sensors:
            placed.append(Placed(SENSOR_GROUPS[name], offset))
            offset += SENSOR_GROUPS[name].width
        object.__setattr__(self, "groups", tuple(placed))

    @property
    def n_sensors(self) -> int:
        last = self.groups[-1]
        return last.offset + last.group.width

    @property
    def food(self) -> bool:
        """Whether the world places food items (a group of the task asks for them)."""
        return any(p.group.food for p in self.groups)

    @property
    def genome_size(self) -> int:
        return genome_size(self.n_sensors)

    def columns(self, group: str) -> slice:
        """The columns of the readings row that `group` fills (KeyError if the task does not
        read it)."""
        for p in self.groups:
            if p.group.name == group:
                return p.columns
        raise KeyError(f"task {self.name} reads no sensor group {group!r}")


TASKS: dict[str, Task] = {}
"""Every task by name, in registration order."""


def register(task: Task) -> Task:
    TASKS[task.name] = task
    return task


def task(name: str) -> Task:
    """The task called `name` (ValueError naming the allowed ones otherwise)."""
    found = TASKS.get(name)
    if found is None:
        raise ValueError(f"unknown task {name!r}; allowed: {', '.join(TASKS)}")
    return found


def navigation_reward(fitness, credited, readings, collected, n_sensors, forward_only) -> None:
    """Fast, straight and away from obstacles: v_t (1 - |v_r|) min_i a_i over the obstacle rays,
    with the velocities the robot achieved (odometry), so pushing into a wall earns nothing.
    forward_only reads v_t as max(v_t, 0): driving backwards then earns nothing either."""
    for i in range(len(fitness)):
        if credited[i]:
            row = readings[i]
            m = 1.0
            for j in range(N_RAYS):
                m = min(m, row[j])
            v_t = row[n_sensors]
            if forward_only:
                v_t = max(v_t, 0.0)
            fitness[i] = fitness[i] + v_t * (1.0 - abs(row[n_sensors + 1])) * m


def foraging_reward(fitness, credited, readings, collected, n_sensors, forward_only) -> None:
    """The number of food items collected."""
    for i in range(len(fitness)):
        if credited[i]:
            fitness[i] = fitness[i] + collected[i]


NAVIGATION = register(Task("navigation", ("obstacle",), navigation_reward))
FORAGING = register(Task("foraging", ("obstacle", "food"), foraging_reward))
