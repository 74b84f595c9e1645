"""Rerun recording of a run: an observer fed with arrays, writing ``recording.rrd``.

The recorder never changes the simulation: it only reads (and copies) the arrays it
is given. It is on the runner's hot path, so the per-tick calls do almost nothing: a
tick that is not recorded (``tick % every != 0``) returns at once, and deliveries are
folded into a sender x receiver matrix. Recorded ticks are copied into numpy buffers
and sent with ``send_columns``, one chunk per entity per flush, never one ``rr.log``
per tick.

What is shown (entity paths are the module constants below):

- ``config``: the run's resolved configuration (TOML in a markdown document), static.
- ``arena/walls``: the walls as line segments, static.
- ``arena/robots``: one point per robot (instance i = robot id) with its body radius
  and its id as label; colour = phase (evaluating / listening), re-logged on change.
- ``arena/trails``: per recorded tick, one segment per robot from its previous
  recorded position; the default blueprint shows the last ``trail_ticks`` ticks of them.
- ``arena/food/gNN``: food items in groups of ``FOOD_GROUP``; a group is re-logged
  only at recorded ticks where one of its items changed.
- ``arena/transfers/delivered`` and ``.../lost``: at recorded tick t, one arrow
  (rim to rim) per distinct sender -> receiver pair among all deliveries reported
  since the previous recorded tick, drawn between the robots' positions at t.
- ``arena/rays/obstacle`` and ``.../food`` (only with ``record_rays``): each ray from
  the robot's rim to the sensed distance (activation x sensor range).
- ``fitness/robot/<id>``: each robot's fitness at the end of each of its generations;
  ``fitness/swarm``: F_s per generation; both on the ``generation`` and ``tick`` timelines.
"""

from __future__ import annotations

import logging
import math
import socket
import time
import urllib.parse
import uuid
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

log = logging.getLogger(__name__)

DEFAULT_LIVE_URL = "rerun+http://127.0.0.1:9876/proxy"
"""Where ``rerun`` (the viewer) listens by default."""

TICK = "tick"
GENERATION = "generation"

CONFIG = "config"
WALLS = "arena/walls"
ROBOTS = "arena/robots"
TRAILS = "arena/trails"
FOOD = "arena/food"
DELIVERED = "arena/transfers/delivered"
LOST = "arena/transfers/lost"
OBSTACLE_RAYS = "arena/rays/obstacle"
FOOD_RAYS = "arena/rays/food"
ROBOT_FITNESS = "fitness/robot"
SWARM_FITNESS = "fitness/swarm"

DEFAULT_EVERY = 25
"""Record one tick in 25: ~2.1-2.8 KB per recorded tick at 50 robots / 150 food / ~50 deliveries
per tick, so a 500,000-tick run gives ~45-55 MB and costs ~2-3 us per tick (bench/recording_cost.py);
8 frames per 200-tick listening phase."""
FOOD_GROUP = 10
"""Food items per entity, so that one eaten item re-logs 10 positions, not all of them."""
N_RAYS = 8

EVALUATING_RGBA = 0x4287F5FF
LISTENING_RGBA = 0xF5A623FF
_TRAIL_RGBA = 0x4287F578
_FOOD_RGBA = 0x3CB44BFF
_WALL_RGBA = 0xB4B4B4FF
_DELIVERED_RGBA = 0xB450FFFF
_LOST_RGBA = 0xFF3C3CFF
_OBSTACLE_RAY_RGBA = 0xC8C8C860
_FOOD_RAY_RGBA = 0x3CB44B60
# Line radii are negative: rerun reads them as UI points, visible whatever the arena's scale.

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
                 robot_radius: float, sensor_range: float) -> np.ndarray:
    """Rays as segments (..., N, 8, 2, 2): rim to rim + activation * range, ray k at angle + k*45deg."""
    a = angles[..., None] + np.arange(N_RAYS) * (2.0 * math.pi / N_RAYS)
    unit = np.stack((np.cos(a), np.sin(a)), axis=-1)
    start = positions[..., None, :] + robot_radius * unit
    end = start + (np.clip(activations, 0.0, 1.0) * sensor_range)[..., None] * unit
    return np.stack((start, end), axis=-2)


def transfer_arrows(origin: np.ndarray, target: np.ndarray,
                    robot_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Arrow origins and vectors from (M, 2) senders to receivers, rim to rim unless the bodies touch."""
    d = target - origin
    dist = np.hypot(d[:, 0], d[:, 1])
    shrink = np.where(dist > 2.0 * robot_radius, robot_radius / np.maximum(dist, 1e-12), 0.0)[:, None]
    return origin + shrink * d, d * (1.0 - 2.0 * shrink)


def default_blueprint(trail_ticks: int) -> rrb.Blueprint:
    """Arena on the left (trails as a sliding window of ``trail_ticks``), fitness and config on the right."""
    trail_range = rrb.VisibleTimeRanges(
        timeline=TICK,
        start=rrb.TimeRangeBoundary.cursor_relative(seq=-trail_ticks),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="/arena", name="arena", overrides={f"/{TRAILS}": trail_range}),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=f"/{SWARM_FITNESS}", name="swarm fitness F_s"),
                rrb.TimeSeriesView(origin=f"/{ROBOT_FITNESS}", name="robot fitness",
                                   plot_legend=rrb.PlotLegend(visible=False)),
                rrb.TextDocumentView(origin=f"/{CONFIG}", name="config"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TICK),
    )


class Recording:
    """Observer writing one run's recording; see the module docstring for what it shows."""

    def __init__(self, path: Path, *, config_toml: str, walls: np.ndarray, robot_radius: float,
                 food_radius: float, n_robots: int, every: int = DEFAULT_EVERY,
                 record_rays: bool = False, sensor_range: float = 64.0, live: bool = False,
                 live_url: str | None = None, application_id: str = "swarmevo",
                 chunk_rows: int = 512, flush_seconds: float = 2.0, trail_ticks: int | None = None) -> None:
        """Open ``path`` for writing and, with ``live``, also stream to a running viewer at ``live_url``.

        ``every``: record one tick in ``every``. ``chunk_rows``: recorded ticks buffered
        before a flush; ``flush_seconds``: also flush when this much wall time has passed
        since the last flush (checked on recorded ticks only), so that a slow
        (distributed) run or a live viewer sees data promptly and a killed process loses
        little. ``trail_ticks``: length of the trails in the default blueprint (10 * every).
        """
        if every < 1 or chunk_rows < 1:
            raise ValueError(f"every and chunk_rows must be >= 1, got {every}, {chunk_rows}")
        self.path = Path(path)
        self.every = int(every)
        self.n_robots = n = int(n_robots)
        self.robot_radius = float(robot_radius)
        self.food_radius = float(food_radius)
        self.sensor_range = float(sensor_range)
        self.record_rays = bool(record_rays)
        self.chunk_rows = int(chunk_rows)
        self.flush_seconds = float(flush_seconds)
        self.trail_ticks = int(trail_ticks if trail_ticks is not None else 10 * self.every)
        self._off = False  # closed, or disabled by an error: record nothing more
        self._closed = False

        # one chunk of recorded ticks
        self._ticks = np.zeros(self.chunk_rows, dtype=np.int64)
        self._pos = np.zeros((self.chunk_rows, n, 2), dtype=np.float32)
        self._rows = 0
        self._prev_pos: np.ndarray | None = None  # last recorded positions of the previous chunk (trails)
        self._last_listening: np.ndarray | None = None
        self._color_ticks: list[int] = []
        self._color_rows: list[np.ndarray] = []
        self._last_food = b""
        self._last_food_array = np.zeros((0, 2), dtype=np.float32)
        self._food_rows: dict[int, tuple[list[int], list[np.ndarray]]] = {}
        # pairs heard since the last recorded tick, flat: sender * n + receiver
        self._delivered = np.zeros(n * n, dtype=bool)
        self._lost = np.zeros(n * n, dtype=bool)
        self._delivered_2d, self._lost_2d = self._delivered.reshape(n, n), self._lost.reshape(n, n)
        self._pending: tuple[list, list, list, list] = ([], [], [], [])
        self._arrows = {DELIVERED: _Arrows(), LOST: _Arrows()}
        self._ray_ticks: list[int] = []
        self._ray_rows: dict[str, list[np.ndarray]] = {OBSTACLE_RAYS: [], FOOD_RAYS: []}
        # fitness: per-robot rows are many small series, flushed every ~8 generations
        self._fitness: list[tuple[int, int, int, float]] = []
        self._swarm: list[tuple[int, int, float]] = []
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
        self._rec.set_sinks(*sinks, default_blueprint=default_blueprint(self.trail_ticks))
        self._rec.send_recording_name(self.path.parent.name)  # the run directory, in the viewer's list
        self._log_static(config_toml, np.asarray(walls, dtype=np.float64).reshape(-1, 4))

    # ----- per-tick calls (hot path) -----

    def world_state(self, tick: int, positions: np.ndarray, angles: np.ndarray, listening: np.ndarray,
                    food: np.ndarray | None, obstacle_rays: np.ndarray | None = None,
                    food_rays: np.ndarray | None = None) -> None:
        """Record the world at ``tick`` if ``tick % every == 0``; otherwise return at once.

        positions (N, 2), angles (N,) rad, listening (N,) bool, food (F, 2) or None;
        rays (N, 8) activations (distance / sensor range), only used with ``record_rays``.
        """
        if tick % self.every or self._off:
            return
        try:
            self._record(int(tick), positions, angles, listening, food, obstacle_rays, food_rays)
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
        """A robot finished ``generation`` at ``end_tick`` with ``fitness``."""
        self._fitness.append((int(robot), int(generation), int(end_tick), float(fitness)))

    def swarm_fitness(self, generation: int, value: float, tick: int) -> None:
        """F_s of ``generation``, known at ``tick``."""
        self._swarm.append((int(generation), int(tick), float(value)))

    def flush(self, timeout_sec: float = 10.0) -> None:
        """Send everything buffered and wait until the sinks have it (e.g. at a checkpoint)."""
        if self._off:
            return
        try:
            self._flush(fitness=True)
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
            self._flush(fitness=True)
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
        rec.log(CONFIG, rr.TextDocument(f"```toml\n{config_toml}\n```", media_type=rr.MediaType.MARKDOWN),
                static=True)
        rec.log(WALLS, rr.LineStrips2D(walls.reshape(-1, 2, 2), colors=_WALL_RGBA, radii=-1.5), static=True)
        rec.log(ROBOTS, rr.Points2D.from_fields(
            radii=[self.robot_radius], labels=[str(i) for i in range(self.n_robots)], show_labels=True,
            draw_order=[30.0]), static=True)
        rec.log(TRAILS, rr.LineStrips2D.from_fields(colors=[_TRAIL_RGBA], radii=[-1.0], draw_order=[10.0]),
                static=True)
        for entity, color in ((DELIVERED, _DELIVERED_RGBA), (LOST, _LOST_RGBA)):
            rec.log(entity, rr.Arrows2D.from_fields(colors=[color], radii=[-1.0], draw_order=[40.0]),
                    static=True)
        if self.record_rays:
            for entity, color in ((OBSTACLE_RAYS, _OBSTACLE_RAY_RGBA), (FOOD_RAYS, _FOOD_RAY_RGBA)):
                rec.log(entity, rr.LineStrips2D.from_fields(colors=[color], radii=[-0.5], draw_order=[15.0]),
                        static=True)
        rec.log(SWARM_FITNESS, rr.SeriesLines(names="F_s"), static=True)
        for i in range(self.n_robots):
            rec.log(robot_fitness_entity(i), rr.SeriesLines(names=f"robot {i}"), static=True)

    def _record(self, tick: int, positions: np.ndarray, angles: np.ndarray, listening: np.ndarray,
                food: np.ndarray | None, obstacle_rays: np.ndarray | None,
                food_rays: np.ndarray | None) -> None:
        k = self._rows
        self._ticks[k] = tick
        self._pos[k] = positions
        self._rows = k + 1
        if self._last_listening is None or (listening != self._last_listening).any():
            self._last_listening = np.array(listening, dtype=bool)
            self._color_ticks.append(tick)
            self._color_rows.append(np.where(self._last_listening, LISTENING_RGBA, EVALUATING_RGBA)
                                    .astype(np.uint32))
        if food is not None:
            self._record_food(tick, np.asarray(food, dtype=np.float32).reshape(-1, 2))
        self._mark_pending(tick)
        for entity, pairs in ((DELIVERED, self._delivered), (LOST, self._lost)):
            codes = np.flatnonzero(pairs)
            pairs[codes] = False
            self._arrows[entity].add(tick, k, codes)
        if self.record_rays and (obstacle_rays is not None or food_rays is not None):
            self._ray_ticks.append(tick)
            for entity, act in ((OBSTACLE_RAYS, obstacle_rays), (FOOD_RAYS, food_rays)):
                self._ray_rows[entity].append(np.zeros((0, 2, 2)) if act is None else ray_segments(
                    np.asarray(positions), np.asarray(angles), np.asarray(act),
                    self.robot_radius, self.sensor_range).reshape(-1, 2, 2))
        if self._rows == self.chunk_rows or time.monotonic() - self._last_flush >= self.flush_seconds:
            self._flush(fitness=len(self._fitness) >= 8 * self.n_robots)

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
        self._last_food, self._last_food_array = raw, food.copy()
        for g in changed:
            if g not in self._food_rows:
                self._food_rows[g] = ([], [])
                self._rec.log(food_entity(g), rr.Points2D.from_fields(
                    radii=[self.food_radius], colors=[_FOOD_RGBA], draw_order=[20.0]), static=True)
            ticks, rows = self._food_rows[g]
            ticks.append(tick)
            rows.append(self._last_food_array[g * FOOD_GROUP:(g + 1) * FOOD_GROUP])

    def _flush(self, *, fitness: bool) -> None:
        """Send everything buffered, one chunk per entity (per-robot fitness only when asked)."""
        rec, n, k = self._rec, self.n_robots, self._rows
        if k:
            ticks, pos = self._ticks[:k].copy(), self._pos[:k]
            points = rr.Points2D.columns(positions=pos.reshape(-1, 2)).partition(np.full(k, n))
            rec.send_columns(ROBOTS, indexes=[rr.TimeColumn(TICK, sequence=ticks)], columns=points)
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
        if self._color_ticks:
            rec.send_columns(ROBOTS, indexes=[rr.TimeColumn(TICK, sequence=self._color_ticks)],
                             columns=rr.Points2D.columns(colors=np.concatenate(self._color_rows))
                             .partition([len(c) for c in self._color_rows]))
            self._color_ticks, self._color_rows = [], []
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
        if fitness and self._fitness:
            rows = np.array(self._fitness)
            for robot in np.unique(rows[:, 0]).astype(int).tolist():
                self._send_scalars(robot_fitness_entity(robot), rows[rows[:, 0] == robot, 1:])
            self._fitness = []
        self._wait(0.0)  # start writing to the sinks now; do not wait
        self._last_flush = time.monotonic()

    def _send_scalars(self, entity: str, rows: np.ndarray) -> None:
        """Rows of (generation, tick, value) as a scalar series on both timelines."""
        indexes = [rr.TimeColumn(GENERATION, sequence=rows[:, 0].astype(np.int64)),
                   rr.TimeColumn(TICK, sequence=rows[:, 1].astype(np.int64))]
        self._rec.send_columns(entity, indexes=indexes,
                               columns=rr.Scalars.columns(scalars=rows[:, 2].astype(np.float64)))


class _Arrows:
    """Transfer arrows of one entity, as flat pair codes per recorded tick, until the next flush."""

    def __init__(self) -> None:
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
                                                     vectors=vectors.astype(np.float32)).partition(lengths))
        self.ticks, self.rows, self.codes = [], [], []

RECORDING_FILE = "recording.rrd"


def open_recording(run, world, config_toml: str, walls, out: Path) -> Recording:
    """A Recording of the run with these run and world config sections (comms.runconfig.RunConfig,
    world.config.WorldConfig) into out/recording.rrd."""
    return Recording(Path(out) / RECORDING_FILE, config_toml=config_toml, walls=walls,
                     robot_radius=world.robot_radius, food_radius=world.food_radius,
                     n_robots=run.robots, every=run.record_every, record_rays=run.record_rays,
                     sensor_range=world.sensor_range, live=run.record_live)
