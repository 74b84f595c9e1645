"""World settings; defaults are the study's arena (docs/parameters.md says why each value)."""

from dataclasses import dataclass, field

from swarmevo.shared.tasks import RAY_LAYOUTS

MOTORS = ("signed", "forward")
"""How the body actuates the commanded v_t: "signed" (the article's robot: v_t in [-1, 1], it
drives backwards as well as forwards) or "forward" (v_t clipped to [0, 1]: forward-only motors,
which break the body's front/back symmetry, docs/parameters.md)."""


@dataclass(frozen=True)
class WorldConfig:
    """Arena, bodies, sensors and food. Interior walls are placed relative to width and height.

    food_rays_through_walls: food rays see food behind walls (true, the default: the article does
    not say, and food sensors are not obstacle sensors); false stops a food ray at the first wall.
    Robots never hide food from food rays.
    motors: see MOTORS. ray_layout: the directions of each sensor group's rays, "even" (the
    article's: every 45 degrees) or "front" (e-puck-like, more rays forward); see RAY_LAYOUTS."""

    width: float = field(default=1400.0, metadata={"min": 100.0, "max": 1e6})
    height: float = field(default=800.0, metadata={"min": 100.0, "max": 1e6})
    food: int = field(default=150, metadata={"min": 0, "max": 100_000})
    food_radius: float = field(default=4.0, metadata={"min": 0.5, "max": 100.0})
    robot_radius: float = field(default=8.0, metadata={"min": 1.0, "max": 100.0})
    sensor_range: float = field(default=64.0, metadata={"min": 1.0, "max": 1000.0})
    max_speed: float = field(default=2.0, metadata={"min": 0.01, "max": 100.0})
    max_turn_deg: float = field(default=30.0, metadata={"min": 0.1, "max": 180.0})
    interior_walls: bool = True
    food_rays_through_walls: bool = True
    motors: str = field(default="signed", metadata={"choices": MOTORS})
    ray_layout: str = field(default="even", metadata={"choices": tuple(RAY_LAYOUTS)})
