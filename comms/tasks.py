"""Tasks: what a task asks of the world, and how a robot scores one tick of it.

World and robot must agree on this (the world senses what the robot's controller reads and
scores), so it lives beside the protocol. A robot's readings each tick, the row SENSE carries,
are its sensor activations in the task's sensor order (N_RAYS rays per sensor group, groups in
`Task.sensors` order), then its achieved (v_t, v_r): the row has n_sensors + 2 entries.

A task's reward is one function, written once in plain Python over sequences:
`reward(fitness, credited, readings, collected, n_sensors, forward_only)` adds the tick's reward to
the fitness of every robot whose previous action was an evaluation action (`credited`). Small
robot processes run it as it is on Python lists; everything else runs it compiled by numba on
arrays (robot/jit.py), so it uses only indexing, arithmetic, min/max/abs and math, and calls
nothing outside this file (numba's on-disk cache would not notice a change elsewhere).
`forward_only` is robot.navigation_reward == "forward"; a task that has no use for it ignores it.

To add a task: write its reward here and `register(Task(name, sensors, reward))`; the CLI,
config validation and experiment axes take their task names from TASKS.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass

N_RAYS = 8
"""Rays per sensor group, ray k at heading + RAY_LAYOUTS[world.ray_layout][k] degrees."""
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
SENSOR_GROUPS = ("obstacle", "food")
"""What the world can sense: obstacle rays (walls and robots), food rays (food items)."""
N_OUTPUTS = 2
"""Controller outputs: v_t and v_r."""


def genome_size(n_sensors: int) -> int:
    """Genes of the controller (robot/controller.py documents their order): one weight per input
    (sensors, bias, the previous v_t and v_r) per output. Here because the broker checks it."""
    return (n_sensors + 1 + N_OUTPUTS) * N_OUTPUTS


@dataclass(frozen=True)
class Task:
    """A task: its name, the sensor groups its robots read (in order) and its reward."""

    name: str
    sensors: tuple[str, ...]
    reward: Callable[..., None]

    def __post_init__(self) -> None:
        if not self.sensors or self.sensors[0] != "obstacle" or \
                not set(self.sensors) <= set(SENSOR_GROUPS):
            raise ValueError(f"task {self.name}: sensors must start with 'obstacle' and be among "
                             f"{', '.join(SENSOR_GROUPS)}")

    @property
    def n_sensors(self) -> int:
        return N_RAYS * len(self.sensors)

    @property
    def food(self) -> bool:
        """Whether the world places food items and gives the robots food rays."""
        return "food" in self.sensors

    @property
    def genome_size(self) -> int:
        return genome_size(self.n_sensors)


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
