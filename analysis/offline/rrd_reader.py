"""Read a recording back by program: which entities exist, and their values over time.

Uses ``rerun.chunk.RrdReader(...).stream()`` (rerun-sdk 0.41), which also reads a file
without footer, such as one left by a killed process (all chunks flushed before the kill).

Arena geometry is stored in the run's own coordinates (the viewer turns the ``arena`` entity over,
see ``rrd_writer``). ``busiest_tick`` is the tick ``swarmevo view`` opens at; ``read_blueprint`` reads
the default blueprint written with the recording (e.g. its time panel).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from rerun.chunk import RrdReader
from swarmevo.analysis.live import rrd_writer as R


@dataclass
class Column:
    """One component of one entity: rows sorted by time on ``timeline`` (empty for static data)."""

    times: np.ndarray
    rows: list[pa.Scalar] = field(default_factory=list)


@dataclass
class Rrd:
    """Everything in a recording, as static components and temporal component rows per entity."""

    static: dict[str, dict[str, list]]  # entity -> component -> value (last one logged)
    temporal: dict[str, dict[str, dict[str, Column]]]  # entity -> timeline -> component -> Column

    @property
    def entities(self) -> set[str]:
        """All entity paths (without the leading slash), static or temporal."""
        return set(self.static) | set(self.temporal)

    def column(self, entity: str, component: str, timeline: str = R.TICK) -> Column:
        """Rows of ``component`` of ``entity`` on ``timeline``; an empty Column if never logged."""
        return self.temporal.get(entity, {}).get(timeline, {}).get(component, Column(np.zeros(0, np.int64)))

    def points(self, entity: str, component: str = "Points2D:positions",
               timeline: str = R.TICK) -> tuple[np.ndarray, list[np.ndarray]]:
        """Times and, per row, a (k, 2) float array (positions, arrow origins/vectors, ...)."""
        col = self.column(entity, component, timeline)
        return col.times, [_vec2(row) for row in col.rows]

    def robot_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Recorded ticks and robot positions (T, N, 2)."""
        ticks, rows = self.points(R.ROBOTS)
        return ticks, np.stack(rows) if rows else np.zeros((0, 0, 2))

    def scalars(self, entity: str, timeline: str = R.GENERATION) -> tuple[np.ndarray, np.ndarray]:
        """A scalar series: times and values."""
        col = self.column(entity, "Scalars:scalars", timeline)
        return col.times, np.array([row.values.to_numpy()[0] for row in col.rows], dtype=np.float64)

    def swarm_fitness(self) -> tuple[np.ndarray, np.ndarray]:
        """Generations and F_s."""
        return self.scalars(R.SWARM_FITNESS)

    def robot_fitness(self, robot: int) -> tuple[np.ndarray, np.ndarray]:
        """One robot's generations and fitness at the end of each."""
        return self.scalars(R.robot_fitness_entity(robot))

    def food_at(self, tick: int) -> np.ndarray:
        """All food positions (F, 2) at ``tick`` (latest-at over the food groups), in run coordinates."""
        groups = sorted(e for e in self.temporal if e.startswith(R.FOOD + "/"))
        parts = []
        for entity in groups:
            times, rows = self.points(entity)
            i = np.searchsorted(times, tick, side="right") - 1
            if i >= 0:
                parts.append(rows[i])
        return np.concatenate(parts) if parts else np.zeros((0, 2))

    def config_text(self) -> str:
        """The configuration document as logged."""
        return self.static[R.CONFIG]["TextDocument:text"][0]

    def bars(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        """A static bar chart: its abscissa (bar centres) and values."""
        chart = self.static[entity]
        return _tensor(chart["BarChart:abscissa"][0]), _tensor(chart["BarChart:values"][0])


def _tensor(data: dict) -> np.ndarray:
    """A 1-D tensor as ``as_py`` gives it (a shape and a buffer) as a float array."""
    return np.array(data["buffer"], dtype=np.float64)


def _vec2(row: pa.Scalar) -> np.ndarray:
    values = row.values  # FixedSizeListArray of [x, y]
    return values.flatten().to_numpy(zero_copy_only=False).reshape(-1, 2)


def read(path: Path) -> Rrd:
    """Load the first recording store of an .rrd file."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        return _gather(RrdReader(path).stream().to_chunks())


def read_blueprint(path: Path) -> Rrd:
    """Load the first blueprint store of an .rrd file (the default blueprint a Recording writes with it):
    e.g. ``static["time_panel"]["TimePanelBlueprint:play_state"]``."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        reader = RrdReader(path)
        return _gather(reader.stream(store=reader.blueprints()[0]).to_chunks())


def busiest_tick(path: Path) -> int | None:
    """The recorded tick that shows the most genome transfers, among those that show a lost one if any
    does (earliest of equals); None if no transfer is drawn at all. Read with rerun's reader, keeping
    the transfer entities only."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        entities = [f"/{R.DELIVERED}", f"/{R.LOST}"]
        stream = RrdReader(path).stream().filter(content=entities, has_timeline=R.TICK)
        counts: dict[str, dict[int, int]] = {R.DELIVERED: {}, R.LOST: {}}
        for chunk in stream:
            batch = chunk.to_record_batch()
            if "Arrows2D:vectors" not in batch.schema.names:
                continue
            ticks = batch.column(R.TICK).to_numpy(zero_copy_only=False).tolist()
            sizes = pc.list_value_length(batch.column("Arrows2D:vectors")).fill_null(0).to_pylist()
            counts[chunk.entity_path.lstrip("/")].update(zip(ticks, sizes, strict=True))
    return opening_tick(counts[R.DELIVERED], counts[R.LOST])


def opening_tick(delivered: dict[int, int], lost: dict[int, int]) -> int | None:
    """The tick with the most arrows among those with a lost one if any, else among all; earliest first.
    ``delivered`` and ``lost``: arrows per tick (the latest row of each tick)."""
    ticks = set(delivered) | set(lost)
    total = {t: delivered.get(t, 0) + lost.get(t, 0) for t in ticks}
    if not any(total.values()):
        return None
    return min(ticks, key=lambda t: (-min(lost.get(t, 0), 1), -total[t], t))


def _gather(chunks: list) -> Rrd:
    """Static components and temporal component rows per entity, from a store's chunks."""
    static: dict[str, dict[str, list]] = {}
    parts: dict[tuple[str, str, str], list[tuple[np.ndarray, pa.Array]]] = {}
    for chunk in chunks:
        entity = chunk.entity_path.lstrip("/")
        batch = chunk.to_record_batch()
        components = [n for n in batch.schema.names if ":" in n]
        if chunk.is_static:
            for name in components:
                static.setdefault(entity, {})[name] = batch.column(name)[-1].as_py()
            continue
        for timeline in chunk.timeline_names:
            times = batch.column(timeline).to_numpy(zero_copy_only=False)
            for name in components:
                parts.setdefault((entity, timeline, name), []).append((times, batch.column(name)))
    temporal: dict[str, dict[str, dict[str, Column]]] = {}
    for (entity, timeline, name), pieces in parts.items():
        times = np.concatenate([t for t, _ in pieces])
        rows = [row for _, col in pieces for row in col]
        keep = [i for i, row in enumerate(rows) if row.is_valid]  # a chunk may lack a component in some rows
        order = sorted(keep, key=lambda i: times[i])
        temporal.setdefault(entity, {}).setdefault(timeline, {})[name] = Column(
            times[order].astype(np.int64), [rows[i] for i in order])
    return Rrd(static=static, temporal=temporal)
