"""Rerun recording of a run: an observer fed with arrays, writing ``recording.rrd``.

The recorder never changes the simulation: it only reads (and copies) the arrays it
is given. It is on the runner's hot path, so the per-tick calls do almost nothing: a
tick that is not recorded (``tick % every != 0``) returns at once, and deliveries are
folded into a sender x receiver matrix. Recorded ticks are copied into numpy buffers
and sent with ``send_columns``, one chunk per entity per flush, never one ``rr.log``
per tick.

Every arena entity holds the run's own coordinates (x, y), y up. rerun's 2-D views put y = 0 at the
top, so the ``arena`` entity is turned over about the x axis (``ARENA_FRAME``: y -> -y); the arena view
looks at it from the root, where it is drawn y up. The tooltip of a hovered item lists its positions in
the run's coordinates; its first line, "Hover position", is the view's own frame and reads (x, -y, z).

What is shown (entity paths are the module constants below); colours, names, draw order and line
widths come from one ``Style`` per class (``classes()``, also the annotation context and the legend):

- ``config``: the run's resolved configuration (TOML in a markdown document), static;
  ``notes``: how to read the views, static; ``legend/*``: a swatch and a name per class the task draws.
- ``arena/boundary``: the outer wall as a band just outside the arena, its inner edge on the physical
  wall, so a robot pressed against it touches the band; ``arena/walls``: the interior walls (segments
  without thickness, as the physics has them) as thin lines; both static.
- ``arena/robots``: one disc per robot (instance i = robot id) of its body radius, class =
  phase (evaluating / listening), re-logged on change; the id is its label, shown on hover.
- ``arena/headings``: per recorded tick, a line from each robot's centre to its rim.
- ``arena/trails``: per recorded tick, one segment per robot from its previous
  recorded position; the default blueprint shows the last ``trail_ticks`` ticks of them.
- ``arena/food/gNN``: food items in groups of ``FOOD_GROUP``; a group is re-logged
  only at recorded ticks where one of its items changed.
- ``arena/transfers/delivered`` and ``.../lost``: at recorded tick t, one arrow
  (rim to rim) per distinct sender -> receiver pair among all deliveries reported
  since the previous recorded tick, drawn between the robots' positions at t; a lost
  arrow stops halfway and is drawn above the delivered ones, so a pair with both
  outcomes in one window shows both. Arrows lie under the robots, so one never hides a robot it passes.
- ``arena/rays/<group>`` (only with ``record_rays``), e.g. ``arena/rays/obstacle`` and ``.../food``:
  for each sensor group of the task drawn as rays (shared.tasks.SensorGroup.ray_rgba), its columns of
  the readings (``Task.groups``) as rays from the robot's rim to the sensed distance (activation x
  sensor range), in the group's colour.
- ``fitness/swarm``: F_s per generation; ``fitness/robots``: lower quartile, median and
  upper quartile of the robots' fitness per generation (once every robot finished it);
  ``fitness/robot/<id>``: each robot's fitness at the end of each of its generations
  (in a view that is hidden by default); all scalar series on the ``generation`` and ``tick`` timelines.
- ``fitness/bars/swarm`` and ``fitness/bars/robots/{q1,median,q3}``: the same F_s and quartiles as
  static bar charts over the generation (x = generation, bars from 0): what the fitness views show,
  whatever the time cursor; re-logged as generations complete (``BARS_GROWTH``) and at the end.
"""

from __future__ import annotations

import logging
import socket
import time
import urllib.parse
import uuid
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from swarmevo.analysis.rundir import RECORDING
from swarmevo.shared import tasks
from swarmevo.shared.runconfig import RunConfig
from swarmevo.shared.tasks import SensorGroup, Task, ray_angles
from swarmevo.world.config import WorldConfig

log = logging.getLogger(__name__)

DEFAULT_LIVE_URL = "rerun+http://127.0.0.1:9876/proxy"
"""Where ``rerun`` (the viewer) listens by default."""

TICK = "tick"
GENERATION = "generation"

CONFIG = "config"
NOTES = "notes"
LEGEND = "legend"
ARENA = "arena"
BOUNDARY = "arena/boundary"
WALLS = "arena/walls"
ROBOTS = "arena/robots"
HEADINGS = "arena/headings"
TRAILS = "arena/trails"
FOOD = "arena/food"
DELIVERED = "arena/transfers/delivered"
LOST = "arena/transfers/lost"
RAYS = "arena/rays"
ROBOT_FITNESS = "fitness/robot"
FITNESS_QUARTILES = "fitness/robots"
SWARM_FITNESS = "fitness/swarm"
SWARM_BARS = "fitness/bars/swarm"
QUARTILE_BARS = "fitness/bars/robots"

ARENA_FRAME = np.diag([1.0, -1.0, -1.0])
"""The arena entity's rotation in the viewer's root frame: half a turn about x, (x, y, z) -> (x, -y, -z)."""

DEFAULT_EVERY = RunConfig.record_every
"""run.record_every's default, 25: ~2-3 KB per recorded tick at 50 robots / 150 food / ~50
deliveries per tick, so a 500,000-tick run gives a few tens of MB (bench/recording_cost.py);
8 frames per 200-tick listening phase."""
FOOD_GROUP = 10
"""Food items per entity, so that one eaten item re-logs 10 positions, not all of them."""
TRAIL_RECORDED = 6
"""Recorded ticks a trail spans by default."""
PLAYBACK_FPS = 30.0
"""Frames per second of the viewer's playback; one recorded tick per frame."""
BOUNDARY_THICKNESS = 0.75
"""Thickness of the outer wall's band, in robot radii (scene units: it scales with the zoom)."""
BARS_GROWTH = 1.25
"""The bar charts are re-logged (static, whole) once the generations grew by this factor (and at the
end), so that re-logging costs O(generations) in all."""


class Style(NamedTuple):
    """One class of the annotation context: what it is called and how it is drawn (``order``: rerun's draw
    order, higher on top; ``width``: a line's radius in UI points, negative as rerun reads them, the same
    at any zoom; None for discs)."""

    id: int
    label: str
    rgba: int
    order: float
    width: float | None = None


TRAIL = Style(3, "trail", 0x17B5B5A0, 10.0, -1.0)
FOOD_STYLE = Style(4, "food", 0x2CA02CFF, 20.0)
DELIVERED_STYLE = Style(6, "genome delivered", 0xA24BFFFF, 24.0, -2.5)
LOST_STYLE = Style(7, "genome lost", 0xFF2020FF, 25.0, -2.5)
WALL = Style(5, "wall", 0x808080FF, 28.0, -1.0)
EVALUATING = Style(0, "evaluating robot", 0x2F6FE4FF, 30.0)
LISTENING = Style(1, "listening robot", 0xF39C12FF, 30.0)
HEADING = Style(2, "heading", 0xFFFFFFFF, 31.0, -0.75)
BASE_CLASSES = (EVALUATING, LISTENING, HEADING, TRAIL, FOOD_STYLE, WALL, DELIVERED_STYLE, LOST_STYLE)
"""The arena's classes but the rays (ray_style), by class id (robots' class id = listening); arrows lie
under the robots (and above food and trails), so an arrow never hides a robot it passes. An arrow's width
sets its head (rerun draws it twice as wide as the shaft): 2.5 UI points give heads 7-8 px across and
shafts 4-5 px at any zoom, a direction one reads in a default-sized arena (robots 10 px across) as in a
small one."""
FIRST_RAY_CLASS = 8
"""The class id of the first sensor group's rays; group k of SENSOR_GROUPS has FIRST_RAY_CLASS + k."""


def ray_style(group: SensorGroup) -> Style:
    """How the rays of a sensor group drawn as rays are drawn: its colour (SensorGroup.ray_rgba), its
    class id from its place in SENSOR_GROUPS, under the robots."""
    return Style(FIRST_RAY_CLASS + list(tasks.SENSOR_GROUPS).index(group.name), f"{group.name} ray",
                 group.ray_rgba, 15.0, -0.5)


def ray_entity(group: SensorGroup) -> str:
    """Entity path of a sensor group's rays."""
    return f"{RAYS}/{group.name}"


OBSTACLE_RAYS, FOOD_RAYS = ray_entity(tasks.OBSTACLE), ray_entity(tasks.FOOD)
OBSTACLE_RAY, FOOD_RAY = ray_style(tasks.OBSTACLE), ray_style(tasks.FOOD)


def classes() -> tuple[Style, ...]:
    """Every colour the arena uses, by class id: BASE_CLASSES and the rays of every sensor group drawn
    as rays."""
    rays = (ray_style(g) for g in tasks.SENSOR_GROUPS.values() if g.ray_rgba is not None)
    return tuple(sorted((*BASE_CLASSES, *rays), key=lambda c: c.id))


def ray_groups(task: Task) -> tuple[tasks.Placed, ...]:
    """The task's sensor groups drawn as rays, with their columns."""
    return tuple(p for p in task.groups if p.group.ray_rgba is not None)

LEGEND_CELL = (8.0, 2.4)
"""Width and height of a legend cell, in the legend view's units."""
LEGEND_ROBOT = 0.6
"""A robot's radius in the legend, in its units."""
LEGEND_TEXT_RGBA = 0x808080FF
SWARM_RGBA = 0xD4A017FF
QUARTILES = ("lower quartile", "median", "upper quartile")
QUARTILE_KEYS = ("q1", "median", "q3")
QUARTILE_RGBA = np.array([0x7FA7E8FF, 0x1F4FB4FF, 0x7FA7E8FF], dtype=np.uint32)
SWARM_BAR_WIDTH = 0.7
"""Width of an F_s bar, in generations: gaps between the bars keep each one distinct."""
QUARTILE_BAR_WIDTH = 0.27
"""Width of each of a generation's three quartile bars (lower quartile, median, upper quartile, side
by side), in generations."""

_STRIPS_TYPE = rr.components.LineStrip2DBatch([[[0.0, 0.0], [1.0, 1.0]]]).as_arrow_array().type


def viewer_reachable(url: str, timeout: float = 0.5) -> bool:
    """Whether something listens at the host:port of a ``rerun+http://host:port/proxy`` URL."""
    parts = urllib.parse.urlsplit(url)
    try:
        with socket.create_connection((parts.hostname or "127.0.0.1", parts.port or 9876), timeout=timeout):
            return True
    except OSError:
        return False


def food_entity(group: int) -> str:
    """Entity path of food group ``group`` (items FOOD_GROUP*group onwards)."""
    return f"{FOOD}/g{group:02d}"


def robot_fitness_entity(robot: int) -> str:
    """Entity path of one robot's fitness series."""
    return f"{ROBOT_FITNESS}/{robot}"


def quartile_bars_entity(key: str) -> str:
    """Entity path of one quartile's bar chart (``key`` in QUARTILE_KEYS)."""
    return f"{QUARTILE_BARS}/{key}"


def legend_classes(task: Task, rays: bool) -> tuple[Style, ...]:
    """The classes a run of `task` draws, in legend order: food only in a task with food, the rays of the
    task's ray groups only when recorded."""
    drawn = [c for c in BASE_CLASSES if task.food or c != FOOD_STYLE]
    drawn += [ray_style(p.group) for p in ray_groups(task)] if rays else []
    return tuple(sorted(drawn, key=lambda c: c.id))


def bounding_box(walls: np.ndarray) -> tuple[float, float, float, float]:
    """x0, x1, y0, y1 of the wall segments (W, 4)."""
    w = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    return float(w[:, 0::2].min()), float(w[:, 0::2].max()), float(w[:, 1::2].min()), float(w[:, 1::2].max())


def boundary_normals(walls: np.ndarray) -> np.ndarray:
    """(W, 2) outward normals of the wall segments (W, 4) that lie on the walls' bounding box (the
    arena's outer wall); (0, 0) for the others (interior walls)."""
    w = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    x0, x1, y0, y1 = bounding_box(w)
    normals = np.zeros((len(w), 2))
    for col, value, normal in ((0, x0, (-1.0, 0.0)), (0, x1, (1.0, 0.0)), (1, y0, (0.0, -1.0)),
                               (1, y1, (0.0, 1.0))):
        on = (w[:, col] == value) & (w[:, col + 2] == value) & ~normals.any(axis=1)
        normals[on] = normal
    return normals


def boundary_bands(walls: np.ndarray, thickness: float) -> np.ndarray:
    """(B, 2, 2) centre lines of the outer wall drawn as bands of ``thickness`` (radius thickness / 2):
    each boundary segment moved outwards by half the thickness, so that the band's inner edge is the
    physical wall, and lengthened by as much at both ends, so that the bands (with rerun's round caps)
    close the corners, rounded outside."""
    w = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    normals = boundary_normals(w)
    on = normals.any(axis=1)
    a, b, outward = w[on, :2], w[on, 2:], normals[on]
    d = (b - a) / np.maximum(np.hypot(*(b - a).T), 1e-12)[:, None]
    shift = 0.5 * thickness * outward
    return np.stack((a - 0.5 * thickness * d + shift, b + 0.5 * thickness * d + shift), axis=1)


def strips_array(strips: np.ndarray) -> pa.Array:
    """(M, P, 2) points as M line strips of P points, built directly in arrow.

    rerun's own numpy path loops over the strips in Python (~17 ms per 25,000 strips).
    """
    m, p = strips.shape[:2]
    flat = pa.array(np.ascontiguousarray(strips, dtype=np.float32).reshape(-1))
    inner = pa.FixedSizeListArray.from_arrays(flat, type=_STRIPS_TYPE.value_type)
    offsets = pa.array(np.arange(0, m * p + 1, p, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, inner, type=_STRIPS_TYPE)


def ray_segments(positions: np.ndarray, angles: np.ndarray, activations: np.ndarray,
                 robot_radius: float, sensor_range: float, layout: str = "even") -> np.ndarray:
    """Rays as segments (..., N, 8, 2, 2): rim to rim + activation * range, ray k at angle + the
    k-th direction of the world's ray layout."""
    a = angles[..., None] + np.array(ray_angles(layout))
    unit = np.stack((np.cos(a), np.sin(a)), axis=-1)
    start = positions[..., None, :] + robot_radius * unit
    end = start + (np.clip(activations, 0.0, 1.0) * sensor_range)[..., None] * unit
    return np.stack((start, end), axis=-2)


def heading_segments(positions: np.ndarray, angles: np.ndarray, robot_radius: float) -> np.ndarray:
    """(..., N, 2, 2) segments from each centre to the rim along the heading, in the same frame."""
    tip = positions + robot_radius * np.stack((np.cos(angles), np.sin(angles)), axis=-1)
    return np.stack((positions, tip), axis=-2)


def transfer_arrows(origin: np.ndarray, target: np.ndarray,
                    robot_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Arrow origins and vectors from (M, 2) senders to receivers, rim to rim unless the bodies touch."""
    d = target - origin
    dist = np.hypot(d[:, 0], d[:, 1])
    shrink = np.where(dist > 2.0 * robot_radius, robot_radius / np.maximum(dist, 1e-12), 0.0)[:, None]
    return origin + shrink * d, d * (1.0 - 2.0 * shrink)


def bar_charts(generations: np.ndarray, values: np.ndarray) -> list[tuple[str, rr.BarChart]]:
    """The fitness bar charts of (G,) generations and (G, 4) values (F_s, lower quartile, median, upper
    quartile; NaN where a generation has none): F_s as one bar per generation, the quartiles side by
    side around it."""
    g = np.asarray(generations, dtype=np.float64)
    out = []
    for entity, column, offset, width, rgba in (
            (SWARM_BARS, 0, 0.0, SWARM_BAR_WIDTH, SWARM_RGBA),
            *((quartile_bars_entity(k), 1 + i, (i - 1) * QUARTILE_BAR_WIDTH, QUARTILE_BAR_WIDTH,
               int(QUARTILE_RGBA[i])) for i, k in enumerate(QUARTILE_KEYS))):
        keep = ~np.isnan(values[:, column])
        out.append((entity, rr.BarChart(values[keep, column], abscissa=g[keep] + offset,
                                        widths=np.full(int(keep.sum()), width), color=rgba)))
    return out


def _whole_run() -> rrb.TimeAxis:
    """A plot's time axis over the whole recording, whatever the time cursor."""
    return rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                 end=rrb.TimeRangeBoundary.infinite()),
                        link=rrb.components.LinkAxis.Independent)


def arena_bounds(bounds: tuple[float, float, float, float], margin: float) -> rrb.VisualBounds2D:
    """The arena view's bounds, in its frame (y -> -y, ``ARENA_FRAME``): the arena (x0, x1, y0, y1)
    and ``margin`` around it."""
    pad = 0.015 * max(bounds[1] - bounds[0], bounds[3] - bounds[2]) + margin
    return rrb.VisualBounds2D(x_range=(bounds[0] - pad, bounds[1] + pad),
                              y_range=(-bounds[3] - pad, -bounds[2] + pad))


def default_blueprint(trail_ticks: int, bounds: tuple[float, float, float, float] | None = None,
                      every: int = DEFAULT_EVERY, legend: tuple[Style, ...] | None = None,
                      margin: float = 0.0) -> rrb.Blueprint:
    """Arena on the left (bounds = x0, x1, y0, y1 of the arena, ``margin`` the outer wall's thickness;
    trails as a sliding window of ``trail_ticks``), fitness by generation, the ``legend`` classes (all),
    notes and config on the right; the time panel on ``tick``, paused (so that scrubbing does not play
    either), playing one recorded tick (``every`` ticks) per frame when asked."""
    legend = classes() if legend is None else legend
    trail_range = rrb.VisibleTimeRanges(
        timeline=TICK,
        start=rrb.TimeRangeBoundary.cursor_relative(seq=-trail_ticks),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    w, h = LEGEND_CELL
    rows = -(-len(legend) // 2)
    legend_bounds = rrb.VisualBounds2D(x_range=(-0.5 * w, 1.5 * w), y_range=(-0.5 * h, h * (rows - 0.5)))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="/", contents=[f"+ /{ARENA}/**"], name="arena (y up)",
                              visual_bounds=None if bounds is None else arena_bounds(bounds, margin),
                              overrides={f"/{TRAILS}": trail_range}),
            rrb.Vertical(
                rrb.BarChartView(origin=f"/{SWARM_BARS}", name="swarm fitness F_s by generation",
                                 plot_legend=rrb.PlotLegend(visible=False)),
                rrb.BarChartView(origin=f"/{QUARTILE_BARS}",
                                 name="robot fitness by generation: quartiles, median (dark) in the middle",
                                 plot_legend=rrb.PlotLegend(visible=False)),
                rrb.TimeSeriesView(origin=f"/{ROBOT_FITNESS}", name="each robot's fitness, by tick",
                                   visible=False, axis_x=_whole_run(),
                                   plot_legend=rrb.PlotLegend(visible=False)),
                rrb.Horizontal(
                    rrb.Spatial2DView(origin=f"/{LEGEND}", name="legend", visual_bounds=legend_bounds),
                    rrb.Tabs(rrb.TextDocumentView(origin=f"/{NOTES}", name="how to read"),
                             rrb.TextDocumentView(origin=f"/{CONFIG}", name="config")),
                ),
                row_shares=[3, 3, 3, 4],
            ),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TICK, fps=PLAYBACK_FPS, playback_speed=float(every), play_state="paused",
                      state="collapsed"),
    )


NAVIGATION_HELP = (
    "**Zoom and pan** (the arena): scroll or drag pans, **Ctrl + scroll** (pinch on a trackpad) zooms."
    " Lost the arena? **Ctrl+K**, type *reset*, choose **Reset to default blueprint**: the views are as"
    " they opened (rerun 0.41's double-click does not bring the arena back). Space plays and pauses.")


def notes(every: int, trail_ticks: int, food: bool = True) -> str:
    """The 'how to read' document: what the views show, how to move about, and what hovering shows."""
    things = "green dots: food; grey: walls" if food else "grey: walls"
    return "\n".join((
        f"**Arena** (`tick` timeline; one tick in {every} recorded). Opens paused; `swarmevo view` opens"
        " it at the busiest tick (the most genome transfers, a lost one among them if any were lost).",
        "",
        "- drawn y up, in the run's coordinates: the outer wall is the band just outside the arena, its"
        " inner edge the wall a robot touches",
        "- discs: robots at their radius, blue evaluating, orange listening; white line: heading;"
        " the id on hover",
        "- arrows: genomes heard since the previous recorded tick, sender to receiver (the head at the"
        " receiver), under the robots; a lost one is red, stops halfway and lies above a delivered one of"
        " the same pair",
        f"- trails: the last {trail_ticks} ticks; {things}",
        "- hover: the item's *positions* are the run's (x, y); rerun's first line, *Hover position*, is"
        " the view's own frame, (x, -y, z)",
        "",
        NAVIGATION_HELP,
        "",
        "**Fitness**, by generation (x: generation, bars from 0), over the whole run: F_s (the sum over"
        " the robots); the robots' lower quartile, median (dark) and upper quartile, side by side. Each"
        " robot's own series, by tick: the hidden view \"each robot's fitness, by tick\" (blueprint panel,"
        " eye icon).",
    ))


class Recording:
    """Observer writing one run's recording; see the module docstring for what it shows."""

    def __init__(self, path: Path, *, config_toml: str, walls: np.ndarray, robot_radius: float,
                 food_radius: float, n_robots: int, every: int = DEFAULT_EVERY,
                 record_rays: bool = False, sensor_range: float = WorldConfig.sensor_range,
                 ray_layout: str = WorldConfig.ray_layout, live: bool = False,
                 live_url: str | None = None, application_id: str = "swarmevo",
                 chunk_rows: int = 512, flush_seconds: float = 2.0, trail_ticks: int | None = None,
                 task: Task = tasks.FORAGING) -> None:
        """Open ``path`` for writing and, with ``live``, also stream to a running viewer at ``live_url``.

        ``every``: record one tick in ``every``. ``chunk_rows``: recorded ticks buffered
        before a flush; ``flush_seconds``: also flush when this much wall time has passed
        since the last flush (checked on recorded ticks only), so that a slow
        (distributed) run or a live viewer sees data promptly and a killed process loses
        little. ``trail_ticks``: length of the trails in the default blueprint (6 * every).
        ``task``: the run's task: its sensor groups drawn as rays, and whether it has food (its legend and
        notes name food only then).
        """
        if every < 1 or chunk_rows < 1:
            raise ValueError(f"every and chunk_rows must be >= 1, got {every}, {chunk_rows}")
        self.path = Path(path)
        self.every = int(every)
        self.n_robots = n = int(n_robots)
        self.robot_radius = float(robot_radius)
        self.food_radius = float(food_radius)
        self.sensor_range = float(sensor_range)
        self.ray_layout = ray_layout
        self.record_rays = bool(record_rays)
        self.food = task.food
        self.ray_groups = ray_groups(task) if self.record_rays else ()
        self.legend = legend_classes(task, self.record_rays)
        self.chunk_rows = int(chunk_rows)
        self.flush_seconds = float(flush_seconds)
        self.trail_ticks = int(trail_ticks if trail_ticks is not None else TRAIL_RECORDED * self.every)
        walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
        self.boundary_thickness = BOUNDARY_THICKNESS * self.robot_radius
        self._off = False  # closed, or disabled by an error: record nothing more
        self._closed = False

        # one chunk of recorded ticks, positions and angles
        self._ticks = np.zeros(self.chunk_rows, dtype=np.int64)
        self._pos = np.zeros((self.chunk_rows, n, 2), dtype=np.float32)
        self._ang = np.zeros((self.chunk_rows, n), dtype=np.float32)
        self._rows = 0
        self._prev_pos: np.ndarray | None = None  # last recorded positions of the previous chunk (trails)
        self._last_listening: np.ndarray | None = None
        self._class_ticks: list[int] = []
        self._class_rows: list[np.ndarray] = []
        self._last_food = b""
        self._last_food_array = np.zeros((0, 2), dtype=np.float32)
        self._food_rows: dict[int, tuple[list[int], list[np.ndarray]]] = {}
        # pairs heard since the last recorded tick, flat: sender * n + receiver
        self._delivered = np.zeros(n * n, dtype=bool)
        self._lost = np.zeros(n * n, dtype=bool)
        self._delivered_2d, self._lost_2d = self._delivered.reshape(n, n), self._lost.reshape(n, n)
        self._pending: tuple[list, list, list, list] = ([], [], [], [])
        self._arrows = {DELIVERED: _Arrows(1.0), LOST: _Arrows(0.5)}
        self._ray_ticks: list[int] = []
        self._ray_rows: dict[str, list[np.ndarray]] = {ray_entity(p.group): [] for p in self.ray_groups}
        # fitness: per-robot rows are many small series, flushed every ~8 generations
        self._fitness: list[tuple[int, int, int, float]] = []
        self._series: list[list[float]] = [[] for _ in range(n)]  # each robot's fitness, in order
        self._swarm: list[tuple[int, int, float]] = []
        self._generations = 0  # F_s values reported so far
        self._quartiles: list[tuple[int, int, float, float, float]] = []
        self._bars: dict[int, list[float]] = {}  # generation -> F_s, q1, median, q3 (NaN: not known)
        self._bars_logged = 0  # generations in the bar charts last logged
        self._last_flush = time.monotonic()

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
        sinks: list[rr.FileSink | rr.GrpcSink] = [rr.FileSink(self.path)]
        if live:
            url = live_url or DEFAULT_LIVE_URL
            if viewer_reachable(url):
                sinks.append(rr.GrpcSink(url))
            else:  # a dead gRPC sink would slow every flush and hold close() for ~15 s
                log.warning("no rerun viewer at %s: recording to %s only", url, self.path)
        blueprint = default_blueprint(self.trail_ticks, bounding_box(walls), self.every, self.legend,
                                      self.boundary_thickness)
        self._rec.set_sinks(*sinks, default_blueprint=blueprint)
        self._rec.send_recording_name(self.path.parent.name)  # the run directory, in the viewer's list
        self._log_static(config_toml, walls)

    # ----- per-tick calls (hot path) -----

    def world_state(self, tick: int, positions: np.ndarray, angles: np.ndarray, listening: np.ndarray,
                    food: np.ndarray | None, sensors: np.ndarray | None = None) -> None:
        """Record the world at ``tick`` if ``tick % every == 0``; otherwise return at once.

        positions (N, 2), angles (N,) rad, listening (N,) bool, food (F, 2) or None; sensors (N, S) the
        readings' sensor columns (the task's groups, activations = distance / sensor range), only used
        with ``record_rays``: each ray group's columns drawn as its rays.
        """
        if tick % self.every or self._off:
            return
        try:
            self._record(int(tick), positions, angles, listening, food, sensors)
        except Exception:  # an observer must never stop the run
            self._fail("recording tick %d failed", tick)

    def deliveries(self, tick: int, senders: np.ndarray, receivers: np.ndarray,
                   lost_senders: np.ndarray, lost_receivers: np.ndarray) -> None:
        """Note this tick's genome transfers (integer robot id arrays); drawn at the next recorded tick.

        The arrays are kept (not copied) until then: callers must not modify them afterwards.
        """
        if senders.size:
            self._pending[0].append(senders)
            self._pending[1].append(receivers)
        if lost_senders.size:
            self._pending[2].append(lost_senders)
            self._pending[3].append(lost_receivers)

    def _mark_pending(self, tick: int) -> None:
        s, r, ls, lr = self._pending
        try:
            if s:
                self._delivered_2d[np.concatenate(s), np.concatenate(r)] = True
            if ls:
                self._lost_2d[np.concatenate(ls), np.concatenate(lr)] = True
        except Exception:  # e.g. an id out of range: an observer must never stop the run
            self._fail("deliveries before tick %d failed", tick)
        self._pending = ([], [], [], [])

    # ----- rare calls -----

    def generation(self, robot: int, generation: int, end_tick: int, fitness: float) -> None:
        """A robot finished ``generation`` at ``end_tick`` with ``fitness`` (each robot's calls in order)."""
        self._fitness.append((int(robot), int(generation), int(end_tick), float(fitness)))
        if 0 <= robot < self.n_robots:
            self._series[robot].append(float(fitness))

    def swarm_fitness(self, generation: int, value: float, tick: int) -> None:
        """F_s of ``generation``, known at ``tick`` (when every robot finished it): also the quartiles."""
        self._swarm.append((int(generation), int(tick), float(value)))
        k, self._generations = self._generations, self._generations + 1
        # the k-th value of every robot's series (a robot's new incarnation restarts its numbers)
        column = [s[k] for s in self._series if len(s) > k]
        quartiles = [float("nan")] * 3
        if column:
            quartiles = np.percentile(column, [25.0, 50.0, 75.0]).tolist()
            self._quartiles.append((int(generation), int(tick), *quartiles))
        self._bars[int(generation)] = [float(value), *quartiles]

    def flush(self, timeout_sec: float = 10.0) -> None:
        """Send everything buffered and wait until the sinks have it (e.g. at a checkpoint)."""
        if self._off:
            return
        try:
            self._flush(fitness=True, bars=True)
        except Exception:
            self._fail("flush failed")
            return
        self._wait(timeout_sec)

    def close(self) -> None:
        """Flush everything and finalise the file (footer); later calls are ignored.

        After an error disabled the recorder, what was buffered before it is still flushed if possible.
        """
        if self._closed:
            return
        self._closed = self._off = True
        try:
            self._flush(fitness=True, bars=True)
        except Exception:
            log.exception("rerun recorder: final flush failed")
        self._wait(10.0)
        self._rec.disconnect()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----- internals -----

    def _wait(self, timeout_sec: float) -> None:
        """Flush the rerun stream; a sink error (live viewer gone) only warns: the file is still written."""
        try:
            self._rec.flush(timeout_sec=timeout_sec)
        except Exception as exc:
            log.warning("rerun flush: %s", exc)

    def _fail(self, msg: str, *args: object) -> None:
        log.exception("rerun recorder disabled: " + msg, *args)
        self._off = True

    def _log_static(self, config_toml: str, walls: np.ndarray) -> None:
        rec = self._rec
        rec.log("/", rr.AnnotationContext([(c.id, c.label, c.rgba) for c in classes()]), static=True)
        rec.log(CONFIG, rr.TextDocument(f"```toml\n{config_toml}\n```", media_type=rr.MediaType.MARKDOWN),
                static=True)
        rec.log(NOTES, rr.TextDocument(notes(self.every, self.trail_ticks, self.food),
                                       media_type=rr.MediaType.MARKDOWN), static=True)
        self._log_legend()
        rec.log(ARENA, rr.Transform3D(mat3x3=ARENA_FRAME), static=True)
        self._log_walls(walls)
        rec.log(ROBOTS, rr.Points2D.from_fields(
            radii=[self.robot_radius], labels=[str(i) for i in range(self.n_robots)], show_labels=False,
            draw_order=[EVALUATING.order]), static=True)
        lines = ((HEADINGS, HEADING), (TRAILS, TRAIL))
        lines += tuple((ray_entity(p.group), ray_style(p.group)) for p in self.ray_groups)
        for entity, style in lines:
            rec.log(entity, rr.LineStrips2D.from_fields(**_drawn_as(style)), static=True)
        for entity, style in ((DELIVERED, DELIVERED_STYLE), (LOST, LOST_STYLE)):
            rec.log(entity, rr.Arrows2D.from_fields(**_drawn_as(style)), static=True)
        rec.log(SWARM_FITNESS, rr.SeriesLines(names="F_s", colors=SWARM_RGBA, widths=2.0), static=True)
        rec.log(FITNESS_QUARTILES, rr.SeriesLines(names=QUARTILES, colors=QUARTILE_RGBA,
                                                  widths=[1.0, 2.0, 1.0]), static=True)
        for i in range(self.n_robots):
            rec.log(robot_fitness_entity(i), rr.SeriesLines(names=f"robot {i}"), static=True)

    def _log_walls(self, walls: np.ndarray) -> None:
        """The outer wall as bands outside the arena (scene-unit radius: the band's inner edge stays on the
        physical wall at any zoom), the interior walls as thin lines on their segments."""
        interior = walls[~boundary_normals(walls).any(axis=1)].reshape(-1, 2, 2)
        bands = boundary_bands(walls, self.boundary_thickness)
        if len(bands):
            self._rec.log(BOUNDARY, rr.LineStrips2D(bands.astype(np.float32), class_ids=WALL.id,
                                                    radii=0.5 * self.boundary_thickness, show_labels=False,
                                                    draw_order=WALL.order), static=True)
        if len(interior):
            self._rec.log(WALLS, rr.LineStrips2D(interior.astype(np.float32), class_ids=WALL.id,
                                                 radii=WALL.width, show_labels=False, draw_order=WALL.order),
                          static=True)

    def _log_legend(self) -> None:
        """One cell per class the run draws, in a grid of two columns: a swatch drawn as the arena draws
        it, the name under it (rerun draws a point's label under the point)."""
        for i, c in enumerate(self.legend):
            x, y = LEGEND_CELL[0] * (i % 2), LEGEND_CELL[1] * (i // 2)
            entity = f"{LEGEND}/{c.id}"
            for path, swatch in _swatch(c, x, y):
                self._rec.log(f"{entity}{path}", swatch, static=True)
            name = rr.Points2D([[x, y + 0.4]], radii=0.0, labels=c.label, show_labels=True,
                               colors=LEGEND_TEXT_RGBA)
            self._rec.log(f"{entity}/name", name, static=True)

    def _record(self, tick: int, positions: np.ndarray, angles: np.ndarray, listening: np.ndarray,
                food: np.ndarray | None, sensors: np.ndarray | None) -> None:
        k = self._rows
        self._ticks[k] = tick
        self._pos[k] = positions
        self._ang[k] = angles
        self._rows = k + 1
        if self._last_listening is None or (listening != self._last_listening).any():
            self._last_listening = np.array(listening, dtype=bool)
            self._class_ticks.append(tick)
            self._class_rows.append(np.where(self._last_listening, LISTENING.id, EVALUATING.id)
                                    .astype(np.uint16))
        if food is not None:
            self._record_food(tick, np.array(food, dtype=np.float32).reshape(-1, 2))
        self._mark_pending(tick)
        for entity, pairs in ((DELIVERED, self._delivered), (LOST, self._lost)):
            codes = np.flatnonzero(pairs)
            pairs[codes] = False
            self._arrows[entity].add(tick, k, codes)
        if self.ray_groups and sensors is not None:
            self._ray_ticks.append(tick)
            for p in self.ray_groups:
                rows = self._ray_rows[ray_entity(p.group)]
                rows.append(self._rays(positions, angles, sensors[:, p.columns]))
        if self._rows == self.chunk_rows or time.monotonic() - self._last_flush >= self.flush_seconds:
            self._flush(fitness=len(self._fitness) >= 8 * self.n_robots)

    def _rays(self, positions: np.ndarray, angles: np.ndarray, activations: np.ndarray) -> np.ndarray:
        """(N * 8, 2, 2) float32 ray segments of one recorded tick."""
        segments = ray_segments(np.asarray(positions), np.asarray(angles), np.asarray(activations),
                                self.robot_radius, self.sensor_range, self.ray_layout)
        return segments.reshape(-1, 2, 2).astype(np.float32)

    def _record_food(self, tick: int, food: np.ndarray) -> None:
        raw = food.tobytes()
        if raw == self._last_food:
            return
        last = self._last_food_array
        groups = -(-max(len(food), len(last)) // FOOD_GROUP)
        if len(last) != len(food):
            changed = range(groups)  # groups past the new end get an empty row, which clears them
        else:
            diff = (food != last).any(axis=1)
            per_group = np.logical_or.reduceat(diff, np.arange(0, len(food), FOOD_GROUP))
            changed = np.flatnonzero(per_group).tolist()
        self._last_food, self._last_food_array = raw, food
        for g in changed:
            if g not in self._food_rows:
                self._food_rows[g] = ([], [])
                self._rec.log(food_entity(g), rr.Points2D.from_fields(
                    radii=[self.food_radius], class_ids=[FOOD_STYLE.id], show_labels=False,
                    draw_order=[FOOD_STYLE.order]), static=True)
            ticks, rows = self._food_rows[g]
            ticks.append(tick)
            rows.append(food[g * FOOD_GROUP:(g + 1) * FOOD_GROUP])

    def _flush(self, *, fitness: bool, bars: bool = False) -> None:
        """Send everything buffered, one chunk per entity (per-robot fitness only when asked; the bar
        charts when asked or when the generations grew by BARS_GROWTH)."""
        rec, n, k = self._rec, self.n_robots, self._rows
        if k:
            ticks, pos = self._ticks[:k].copy(), self._pos[:k]
            index = [rr.TimeColumn(TICK, sequence=ticks)]
            points = rr.Points2D.columns(positions=pos.reshape(-1, 2)).partition(np.full(k, n))
            rec.send_columns(ROBOTS, indexes=index, columns=points)
            headings = heading_segments(pos, self._ang[:k], self.robot_radius).reshape(-1, 2, 2)
            rec.send_columns(HEADINGS, indexes=index, columns=rr.LineStrips2D.columns(
                strips=strips_array(headings)).partition(np.full(k, n)))
            if self._prev_pos is None:  # the very first recorded tick has no trail segment
                seg_ticks, start, end = ticks[1:], pos[:-1], pos[1:]
            else:
                seg_ticks, start, end = ticks, np.concatenate((self._prev_pos[None], pos[:-1])), pos
            if len(seg_ticks):
                segments = strips_array(np.stack((start, end), axis=2).reshape(-1, 2, 2))
                strips = rr.LineStrips2D.columns(strips=segments).partition(np.full(len(seg_ticks), n))
                rec.send_columns(TRAILS, indexes=[rr.TimeColumn(TICK, sequence=seg_ticks)], columns=strips)
            for entity, arrows in self._arrows.items():
                arrows.send(rec, entity, pos, self.robot_radius)
            self._prev_pos = pos[k - 1].copy()
            self._rows = 0
            # rerun keeps zero-copy views of `pos` and serialises them later: never refill it
            self._pos = np.empty_like(self._pos)
        if self._class_ticks:
            rec.send_columns(ROBOTS, indexes=[rr.TimeColumn(TICK, sequence=self._class_ticks)],
                             columns=rr.Points2D.columns(class_ids=np.concatenate(self._class_rows))
                             .partition([len(c) for c in self._class_rows]))
            self._class_ticks, self._class_rows = [], []
        for g, (fticks, rows) in self._food_rows.items():
            if fticks:
                rec.send_columns(food_entity(g), indexes=[rr.TimeColumn(TICK, sequence=fticks)],
                                 columns=rr.Points2D.columns(positions=np.concatenate(rows))
                                 .partition([len(r) for r in rows]))
                fticks.clear()
                rows.clear()
        if self._ray_ticks:
            for entity, rows in self._ray_rows.items():
                rec.send_columns(entity, indexes=[rr.TimeColumn(TICK, sequence=self._ray_ticks)],
                                 columns=rr.LineStrips2D.columns(strips=strips_array(np.concatenate(rows)))
                                 .partition([len(r) for r in rows]))
                rows.clear()
            self._ray_ticks = []
        if self._swarm:
            self._send_scalars(SWARM_FITNESS, np.array(self._swarm))
            self._swarm = []
        if self._quartiles:
            self._send_scalars(FITNESS_QUARTILES, np.array(self._quartiles))
            self._quartiles = []
        if fitness and self._fitness:
            rows = np.array(self._fitness)
            for robot in np.unique(rows[:, 0]).astype(int).tolist():
                self._send_scalars(robot_fitness_entity(robot), rows[rows[:, 0] == robot, 1:])
            self._fitness = []
        if bars or len(self._bars) >= max(8, BARS_GROWTH * self._bars_logged):
            self._send_bars()
        self._wait(0.0)  # start writing to the sinks now; do not wait
        self._last_flush = time.monotonic()

    def _send_bars(self) -> None:
        """The fitness bar charts of every generation so far, static (the newest replaces the others)."""
        if len(self._bars) == self._bars_logged:
            return
        generations = np.array(sorted(self._bars))
        values = np.array([self._bars[g] for g in generations.tolist()], dtype=np.float64)
        for entity, chart in bar_charts(generations, values):
            self._rec.log(entity, chart, static=True)
        self._bars_logged = len(generations)

    def _send_scalars(self, entity: str, rows: np.ndarray) -> None:
        """Rows of (generation, tick, value, ...) as a scalar series (one or more values a row) on both
        timelines."""
        indexes = [rr.TimeColumn(GENERATION, sequence=rows[:, 0].astype(np.int64)),
                   rr.TimeColumn(TICK, sequence=rows[:, 1].astype(np.int64))]
        values = rows[:, 2:].astype(np.float64)
        columns = rr.Scalars.columns(scalars=values.reshape(-1))
        if values.shape[1] > 1:
            columns = columns.partition(np.full(len(values), values.shape[1]))
        self._rec.send_columns(entity, indexes=indexes, columns=columns)


def _swatch(c: Style, x: float, y: float) -> list[tuple[str, rr.AsComponents]]:
    """What the legend draws for class ``c`` at (x, y), as the arena draws it (a robot of LEGEND_ROBOT):
    (entity path under the class's legend entity, archetype) pairs."""
    fields = {"class_ids": c.id, "show_labels": False, "draw_order": c.order}
    if c in (EVALUATING, LISTENING, FOOD_STYLE):
        return [("", rr.Points2D([[x, y]], radii=LEGEND_ROBOT if c != FOOD_STYLE else 0.3, **fields))]
    if c == HEADING:  # on a robot, as in the arena
        robot = rr.Points2D([[x, y]], radii=LEGEND_ROBOT, class_ids=EVALUATING.id, show_labels=False,
                            draw_order=EVALUATING.order)
        return [("/robot", robot), ("", rr.LineStrips2D([[[x, y], [x + LEGEND_ROBOT, y]]], radii=c.width,
                                                          **fields))]
    if c in (DELIVERED_STYLE, LOST_STYLE):
        length = 2.4 if c == DELIVERED_STYLE else 1.2
        return [("", rr.Arrows2D(origins=[[x - 1.2, y]], vectors=[[length, 0.0]], radii=c.width, **fields))]
    return [("", rr.LineStrips2D([[[x - 1.2, y], [x + 1.2, y]]], radii=min(c.width, -1.5), **fields))]


def _drawn_as(style: Style) -> dict:
    """The static fields of an entity drawn as ``style``: its class, line radius and draw order, no labels."""
    return {"class_ids": [style.id], "radii": [style.width], "show_labels": False,
            "draw_order": [style.order]}


class _Arrows:
    """Transfer arrows of one entity, as flat pair codes per recorded tick, until the next flush.

    ``length``: the share of the rim-to-rim distance an arrow covers (lost ones stop halfway)."""

    def __init__(self, length: float) -> None:
        self.length = length
        self.ticks: list[int] = []
        self.rows: list[int] = []  # row of the tick in the chunk buffer (positions)
        self.codes: list[np.ndarray] = []
        self.shown = False  # the last row had arrows, so an empty row must be logged to clear them

    def add(self, tick: int, row: int, codes: np.ndarray) -> None:
        if codes.size or self.shown:
            self.ticks.append(tick)
            self.rows.append(row)
            self.codes.append(codes)
            self.shown = codes.size > 0

    def send(self, rec: rr.RecordingStream, entity: str, pos: np.ndarray, robot_radius: float) -> None:
        if not self.ticks:
            return
        lengths = [len(c) for c in self.codes]
        codes = np.concatenate(self.codes)
        rows = np.repeat(np.array(self.rows, dtype=np.int64), lengths)
        senders, receivers = np.divmod(codes, pos.shape[1])
        origins, vectors = transfer_arrows(pos[rows, senders], pos[rows, receivers], robot_radius)
        rec.send_columns(entity, indexes=[rr.TimeColumn(TICK, sequence=self.ticks)],
                         columns=rr.Arrows2D.columns(origins=origins.astype(np.float32),
                                                     vectors=(self.length * vectors).astype(np.float32))
                         .partition(lengths))
        self.ticks, self.rows, self.codes = [], [], []


def open_recording(run, world, config_toml: str, walls, out: Path) -> Recording:
    """A Recording of the run with these run and world config sections (shared.runconfig.RunConfig,
    world.config.WorldConfig) into out/recording.rrd."""
    return Recording(Path(out) / RECORDING, config_toml=config_toml, walls=walls,
                     robot_radius=world.robot_radius, food_radius=world.food_radius,
                     n_robots=run.robots, every=run.record_every, record_rays=run.record_rays,
                     sensor_range=world.sensor_range, ray_layout=world.ray_layout,
                     live=run.record_live, task=tasks.task(run.task))


def write_notice(path: Path, application_id: str, recording_id: str, text: str) -> None:
    """An .rrd that, loaded after the recording with these ids, replaces its ``notes`` document (the
    "how to read" view, shown by default) with ``text`` (markdown): how ``swarmevo view`` says in the
    viewer itself that a recording is damaged. Its static row is newer, so it wins over the original."""
    rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
    rec.save(path)
    rec.log(NOTES, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.flush()
    rec.disconnect()
