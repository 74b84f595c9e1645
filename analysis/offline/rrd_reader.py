"""Read a recording back by program: which entities exist, and their values over time.

Uses ``rerun.chunk.RrdReader(...).stream()`` (rerun-sdk 0.41), which also reads a file
without footer, such as one left by a killed process (all chunks flushed before the kill).

Arena geometry is stored y-up for the viewer (y' = mirror - y, see ``rrd_writer``): ``points``
and ``column`` return it as stored; ``robot_positions`` and ``food_at`` return the run's own
coordinates.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from analysis.live import rrd_writer as R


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

    @property
    def mirror(self) -> float:
        """The arena's y_min + y_max: a point (x, y) of the run is stored as (x, mirror - y)."""
        return R.mirror_of(np.array(self.static[R.WALLS]["LineStrips2D:strips"], dtype=np.float64))

    def robot_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Recorded ticks and robot positions (T, N, 2), in the run's coordinates."""
        ticks, rows = self.points(R.ROBOTS)
        return ticks, R.y_up(np.stack(rows), self.mirror) if rows else np.zeros((0, 0, 2))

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
        return R.y_up(np.concatenate(parts), self.mirror) if parts else np.zeros((0, 2))

    def config_text(self) -> str:
        """The configuration document as logged."""
        return self.static[R.CONFIG]["TextDocument:text"][0]


def _vec2(row: pa.Scalar) -> np.ndarray:
    values = row.values  # FixedSizeListArray of [x, y]
    return values.flatten().to_numpy(zero_copy_only=False).reshape(-1, 2)


def read(path: Path) -> Rrd:
    """Load the first recording store of an .rrd file."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        chunks = RrdReader(path).stream().to_chunks()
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
