"""The rerun recorder, read back by program."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from swarmevo.analysis.live import rrd_writer as R
from swarmevo.analysis.offline import rrd_reader as rrd
from swarmevo.shared.tasks import NAVIGATION

from tests.helpers import wait_for

ROOT = Path(__file__).resolve().parents[1]
RERUN = Path(sys.executable).parent / "rerun"
CONFIG = 'seed = 7\n[world]\nrobots = 10\nname = "synthetic"\n'
WALLS = np.array([[0, 0, 200, 0], [200, 0, 200, 200], [200, 200, 0, 200], [0, 200, 0, 0], [50, 50, 150, 50]],
                 dtype=float)
N, F, TICKS, EVERY, RADIUS, RANGE = 10, 25, 300, 10, 4.0, 64.0


def synthetic(seed: int = 7) -> list[dict]:
    """Per tick: what a runner would pass (poses, phases, food, rays, deliveries)."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(20, 180, (N, 2))
    ang = rng.uniform(0, 2 * np.pi, N)
    food = rng.uniform(0, 200, (F, 2))
    phase = rng.integers(0, 120, N)
    ticks = []
    for t in range(TICKS):
        ang = ang + rng.normal(0, 0.2, N)
        pos = pos + np.stack((np.cos(ang), np.sin(ang)), axis=1)
        if t % 7 == 0:
            food = food.copy()
            food[rng.integers(F)] = rng.uniform(0, 200, 2)
        quiet = 100 <= t < 150  # no transfers: the arrows of the last interval must be cleared
        s = rng.integers(0, N, 0 if quiet else 3)
        r = (s + 1 + rng.integers(0, N - 1, len(s))) % N
        none = np.zeros(0, dtype=int)
        ls, lr = (np.array([t % N]), np.array([(t + 3) % N])) if t % 4 == 0 and t < 200 else (none, none)
        ticks.append(dict(tick=t, positions=pos.copy(), angles=ang.copy(), listening=(t + phase) % 120 >= 100,
                          food=food, obstacle_rays=rng.random((N, 8)), food_rays=rng.random((N, 8)),
                          senders=s, receivers=r, lost_senders=ls, lost_receivers=lr))
    return ticks


def generations() -> tuple[list[tuple[int, int, int, float]], list[tuple[int, float, int]]]:
    """Per-robot (robot, generation, end_tick, fitness) and swarm (generation, F_s, tick) records."""
    robot = [(i, g, 100 * g + 60 + i, float(10 * g + i) + 0.25) for g in range(3) for i in range(N)]
    swarm = [(g, sum(f for i, gg, _, f in robot if gg == g), 100 * g + 60 + N) for g in range(3)]
    return robot, swarm


def record(path: Path, data: list[dict], **kw) -> None:
    robot, swarm = generations()
    with R.Recording(path, config_toml=CONFIG, walls=WALLS, robot_radius=RADIUS, food_radius=1.5, n_robots=N,
                     every=EVERY, sensor_range=RANGE, chunk_rows=7, **kw) as rec:
        for d in data:
            t = d["tick"]
            rec.world_state(t, d["positions"], d["angles"], d["listening"], d["food"],
                            np.hstack((d["obstacle_rays"], d["food_rays"])))
            rec.deliveries(t, d["senders"], d["receivers"], d["lost_senders"], d["lost_receivers"])
            for i, g, end, f in robot:
                if end == t:
                    rec.generation(i, g, end, f)
            for g, value, tick in swarm:
                if tick == t:
                    rec.swarm_fitness(g, value, tick)


@pytest.fixture(scope="module")
def data() -> list[dict]:
    return synthetic()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory, data: list[dict]) -> tuple[Path, rrd.Rrd]:
    path = tmp_path_factory.mktemp("run") / "recording.rrd"
    record(path, data, record_rays=True)
    return path, rrd.read(path)


def verify(path: Path, *flags: str) -> subprocess.CompletedProcess:
    """`rerun rrd verify`; its stderr is shown if the assertion on its return code fails."""
    out = subprocess.run([str(RERUN), "rrd", "verify", *flags, str(path)], capture_output=True, text=True,
                         timeout=120)
    print(out.stderr)
    return out


def recorded_ticks() -> list[int]:
    return list(range(0, TICKS, EVERY))


def test_entities_are_all_there(recorded: tuple[Path, rrd.Rrd]) -> None:
    _, rec = recorded
    expected = {R.CONFIG, R.ARENA, R.BOUNDARY, R.WALLS, R.ROBOTS, R.TRAILS, R.DELIVERED, R.LOST,
                R.OBSTACLE_RAYS, R.FOOD_RAYS, R.SWARM_FITNESS, R.SWARM_BARS}
    expected |= {R.food_entity(0), R.food_entity(2)}
    expected |= {R.robot_fitness_entity(i) for i in range(N)}
    assert expected <= rec.entities
    assert R.food_entity(3) not in rec.entities  # 25 items make 3 groups of 10


def test_robot_points_at_every_recorded_tick_match_the_poses_fed(recorded, data) -> None:
    _, rec = recorded
    ticks, positions = rec.robot_positions()
    assert ticks.tolist() == recorded_ticks()
    assert positions.shape == (len(ticks), N, 2)
    fed = np.stack([data[t]["positions"] for t in ticks])
    np.testing.assert_allclose(positions, fed, rtol=1e-6, atol=1e-4)  # stored as float32
    assert rec.static[R.ROBOTS]["Points2D:radii"] == [RADIUS]
    assert rec.static[R.ROBOTS]["Points2D:labels"] == [str(i) for i in range(N)]


def test_classes_follow_the_phase(recorded, data) -> None:
    _, rec = recorded
    col = rec.column(R.ROBOTS, "Points2D:class_ids")
    assert 1 < len(col.rows) < len(recorded_ticks())  # re-logged on change only
    for t in recorded_ticks():
        latest = col.rows[np.searchsorted(col.times, t, side="right") - 1].values.to_numpy()
        expected = np.where(data[t]["listening"], R.LISTENING.id, R.EVALUATING.id)
        assert latest.tolist() == expected.tolist(), t


def test_one_annotation_context_names_and_colours_every_class(recorded) -> None:
    _, rec = recorded
    [context] = rec.static[""]["AnnotationContext:context"]  # at the root: for every view
    got = {c["class_id"]: (c["class_description"]["info"]["label"], c["class_description"]["info"]["color"])
           for c in context}
    assert got == {c.id: (c.label, c.rgba) for c in R.classes()}
    assert len({c.rgba for c in R.classes()}) == len(R.classes())
    for entity, style in ((R.ROBOTS, None), (R.WALLS, R.WALL), (R.TRAILS, R.TRAIL), (R.HEADINGS, R.HEADING),
                          (R.DELIVERED, R.DELIVERED_STYLE), (R.LOST, R.LOST_STYLE)):
        static = rec.static[entity]
        assert static[next(k for k in static if k.endswith(":show_labels"))] == [False], entity
        if style is not None:
            assert static[next(k for k in static if k.endswith(":class_ids"))] == [style.id], entity
    lost_order = rec.static[R.LOST]["Arrows2D:draw_order"][0]
    assert lost_order > rec.static[R.DELIVERED]["Arrows2D:draw_order"][0]  # never hidden by a delivered one
    robots = rec.static[R.ROBOTS]["Points2D:draw_order"][0]
    assert lost_order < robots and rec.static[R.FOOD_RAYS]["LineStrips2D:draw_order"][0] < robots
    assert rec.static[R.HEADINGS]["LineStrips2D:draw_order"][0] > robots  # a heading on its robot
    # heads of 7-8 px at any zoom (UI points; was 1 point, heads of 2 px)
    assert rec.static[R.LOST]["Arrows2D:radii"] == rec.static[R.DELIVERED]["Arrows2D:radii"] == [-2.5]
    legend = {e for e in rec.entities if e.startswith(R.LEGEND + "/") and e.endswith("/name")}
    assert {rec.static[e]["Points2D:labels"][0] for e in legend} == {c.label for c in R.classes()}


def test_a_task_without_food_has_no_food_in_its_legend_or_notes(tmp_path: Path, data) -> None:
    path = tmp_path / "recording.rrd"
    record(path, data[:30], task=NAVIGATION)
    rec = rrd.read(path)
    names = {rec.static[e]["Points2D:labels"][0] for e in rec.entities
             if e.startswith(R.LEGEND + "/") and e.endswith("/name")}
    assert names == {c.label for c in R.classes()} - {R.FOOD_STYLE.label, R.FOOD_RAY.label} - \
        {R.OBSTACLE_RAY.label}  # no rays recorded either
    assert "food" not in rec.static[R.NOTES]["TextDocument:text"][0]
    assert R.legend_classes(NAVIGATION, rays=True) == \
        tuple(c for c in R.classes() if c not in (R.FOOD_STYLE, R.FOOD_RAY))


def test_rays_are_drawn_for_the_ray_groups_of_the_task_only(tmp_path: Path, data) -> None:
    path = tmp_path / "recording.rrd"
    with R.Recording(path, config_toml=CONFIG, walls=WALLS, robot_radius=RADIUS, food_radius=1.5, n_robots=N,
                     every=EVERY, sensor_range=RANGE, record_rays=True, task=NAVIGATION) as rec:
        for d in data[:30]:
            rec.world_state(d["tick"], d["positions"], d["angles"], d["listening"], None, d["obstacle_rays"])
    got = rrd.read(path)
    assert R.OBSTACLE_RAYS in got.entities and R.FOOD_RAYS not in got.entities
    assert R.OBSTACLE_RAYS == "arena/rays/obstacle" and R.OBSTACLE_RAY.id == R.FIRST_RAY_CLASS


def test_arena_is_stored_in_the_run_coordinates_under_a_frame_the_viewer_draws_y_up(recorded, data) -> None:
    _, rec = recorded
    _, stored = rec.points(R.ROBOTS)
    np.testing.assert_allclose(stored[3], data[3 * EVERY]["positions"], atol=1e-4)
    [frame] = rec.static[R.ARENA]["Transform3D:mat3x3"]
    np.testing.assert_array_equal(np.array(frame).reshape(3, 3), R.ARENA_FRAME)  # (x, y) -> (x, -y)
    bounds = R.arena_bounds((0.0, 200.0, 0.0, 200.0), 3.0)  # in the view's frame: y -203 - pad .. 3 + pad
    y_range = bounds.as_component_batches()[0].as_arrow_array().to_pylist()[0]["y_range"]
    assert y_range[0] < -203.0 and 3.0 < y_range[1] < 10.0


def test_the_outer_wall_is_a_band_outside_the_arena_and_the_interior_walls_are_lines(recorded) -> None:
    """A robot pressed against the outer wall touches the band's inner edge, as it touches the wall."""
    _, rec = recorded
    band = rec.static[R.BOUNDARY]
    thickness = 2 * band["LineStrips2D:radii"][0]
    assert thickness == R.BOUNDARY_THICKNESS * RADIUS
    bottom, right, top, left = np.array(band["LineStrips2D:strips"])
    assert bottom[:, 1].tolist() == [-thickness / 2] * 2 and top[:, 1].tolist() == [200 + thickness / 2] * 2
    assert left[:, 0].tolist() == [-thickness / 2] * 2 and right[:, 0].tolist() == [200 + thickness / 2] * 2
    assert bottom[:, 0].tolist() == [-thickness / 2, 200 + thickness / 2]  # the bands meet at the corners
    np.testing.assert_array_equal(np.array(rec.static[R.WALLS]["LineStrips2D:strips"]).reshape(-1, 4),
                                  WALLS[4:])


def test_food_is_relogged_only_when_it_changes(recorded, data) -> None:
    _, rec = recorded
    for t in recorded_ticks():
        np.testing.assert_allclose(rec.food_at(t), data[t]["food"], atol=1e-4)
    group_rows = sum(len(rec.column(R.food_entity(g), "Points2D:positions").rows) for g in range(3))
    assert group_rows < 3 * len(recorded_ticks())


def test_swarm_and_robot_fitness_series_equal_what_was_fed(recorded) -> None:
    _, rec = recorded
    robot, swarm = generations()
    gens, values = rec.swarm_fitness()
    assert gens.tolist() == [g for g, _, _ in swarm]
    assert values.tolist() == [v for _, v, _ in swarm]
    ticks, _ = rec.scalars(R.SWARM_FITNESS, timeline=R.TICK)
    assert ticks.tolist() == [t for _, _, t in swarm]
    for i in range(N):
        gens, values = rec.robot_fitness(i)
        assert gens.tolist() == [0, 1, 2]
        assert values.tolist() == [f for r, _, _, f in robot if r == i]


def test_robot_fitness_quartiles_per_generation(recorded) -> None:
    _, rec = recorded
    robot, swarm = generations()
    col = rec.column(R.FITNESS_QUARTILES, "Scalars:scalars", timeline=R.GENERATION)
    assert col.times.tolist() == [g for g, _, _ in swarm]
    for g, row in zip(col.times, col.rows, strict=True):
        fitness = [f for _, gg, _, f in robot if gg == g]
        np.testing.assert_allclose(row.as_py(), np.percentile(fitness, [25, 50, 75]))
    ticks = rec.column(R.FITNESS_QUARTILES, "Scalars:scalars", timeline=R.TICK).times
    assert ticks.tolist() == [t for _, _, t in swarm]


def test_fitness_bars_are_by_generation_from_zero_whatever_the_cursor(recorded) -> None:
    _, rec = recorded
    robot, swarm = generations()
    x, values = rec.bars(R.SWARM_BARS)
    assert x.tolist() == [g for g, _, _ in swarm] and values.tolist() == [v for _, v, _ in swarm]
    np.testing.assert_allclose(rec.static[R.SWARM_BARS]["BarChart:widths"], R.SWARM_BAR_WIDTH)  # gaps
    for i, key in enumerate(R.QUARTILE_KEYS):
        x, values = rec.bars(R.quartile_bars_entity(key))
        np.testing.assert_allclose(x, np.arange(3) + (i - 1) * R.QUARTILE_BAR_WIDTH)
        for g in range(3):
            fitness = [f for _, gg, _, f in robot if gg == g]
            np.testing.assert_allclose(values[g], np.percentile(fitness, 25 * (i + 1)))
    assert R.SWARM_BARS not in rec.temporal  # static: the whole run at any time cursor


def test_the_bar_charts_are_relogged_as_the_generations_grow(tmp_path: Path) -> None:
    path = tmp_path / "recording.rrd"
    with R.Recording(path, config_toml=CONFIG, walls=WALLS, robot_radius=RADIUS, food_radius=1.5, n_robots=2,
                     every=1, chunk_rows=1) as rec:
        for g in range(40):
            rec.world_state(g, np.zeros((2, 2)), np.zeros(2), np.zeros(2, bool), None)
            rec.swarm_fitness(g, float(g), g)
    chunks = [c for c in RrdReader(path).stream() if c.entity_path == f"/{R.SWARM_BARS}"]
    assert 3 <= len(chunks) <= 8  # logged at 8, 10, 13, 17, ... generations and at the end, not 40 times
    assert rrd.read(path).bars(R.SWARM_BARS)[1].tolist() == [float(g) for g in range(40)]


def test_the_default_blueprint_opens_paused(recorded) -> None:
    path, _ = recorded
    panel = rrd.read_blueprint(path).static["time_panel"]
    assert panel["TimePanelBlueprint:play_state"] == [1]  # rerun.blueprint.components.PlayState.Paused


def test_walls_and_config_are_static(recorded) -> None:
    _, rec = recorded
    assert not {R.WALLS, R.BOUNDARY, R.ARENA, R.CONFIG} & set(rec.temporal)
    assert CONFIG in rec.config_text()


def test_trails_join_consecutive_recorded_positions(recorded, data) -> None:
    _, rec = recorded
    col = rec.column(R.TRAILS, "LineStrips2D:strips")
    assert col.times.tolist() == recorded_ticks()[1:]
    for t, row in zip(col.times, col.rows, strict=True):
        segs = np.array(row.as_py())
        assert segs.shape == (N, 2, 2)
        np.testing.assert_allclose(segs[:, 0], data[t - EVERY]["positions"], atol=1e-4)
        np.testing.assert_allclose(segs[:, 1], data[t]["positions"], atol=1e-4)


def test_headings_run_from_the_centre_to_the_rim(recorded, data) -> None:
    _, rec = recorded
    col = rec.column(R.HEADINGS, "LineStrips2D:strips")
    assert col.times.tolist() == recorded_ticks()
    for t, row in zip(col.times, col.rows, strict=True):
        segs = np.array(row.as_py())
        d = data[t]
        np.testing.assert_allclose(segs[:, 0], d["positions"], atol=1e-3)
        unit = np.stack((np.cos(d["angles"]), np.sin(d["angles"])), axis=1)
        np.testing.assert_allclose(segs[:, 1], d["positions"] + RADIUS * unit, atol=1e-3)


@pytest.mark.parametrize(("entity", "senders", "receivers"), [
    (R.DELIVERED, "senders", "receivers"), (R.LOST, "lost_senders", "lost_receivers")])
def test_arrows_are_the_distinct_transfers_since_the_previous_recorded_tick(recorded, data, entity, senders,
                                                                            receivers) -> None:
    """Rim to rim, a lost one half as long."""
    _, rec = recorded
    times, origins = rec.points(entity, "Arrows2D:origins")
    _, vectors = rec.points(entity, "Arrows2D:vectors")
    for t in recorded_ticks()[1:]:
        pairs = {(s, r) for d in data[t - EVERY:t] for s, r in zip(d[senders], d[receivers], strict=True)}
        latest = np.searchsorted(times, t, side="right") - 1  # what the viewer shows at t (latest-at)
        o, v = (origins[latest], vectors[latest]) if latest >= 0 else (np.zeros((0, 2)), np.zeros((0, 2)))
        assert len(o) == len(pairs), t
        pos = data[t]["positions"].astype(np.float32).astype(np.float64)
        share = 0.5 if entity == R.LOST else 1.0
        for s, r in pairs:  # an arrow from the sender's rim (centre if the bodies touch) towards the receiver
            d = pos[r] - pos[s]
            dist = np.linalg.norm(d)
            start = pos[s] + (RADIUS * d / dist if dist > 2 * RADIUS else 0)
            length = share * (dist - 2 * RADIUS if dist > 2 * RADIUS else dist)
            hit = [i for i in np.flatnonzero(np.linalg.norm(o - start, axis=1) < 1e-3)
                   if np.allclose(v[i], length * d / dist, atol=1e-3)]
            assert hit, (t, s, r)


def test_rays_start_at_the_rim_and_reach_activation_times_range(recorded, data) -> None:
    _, rec = recorded
    col = rec.column(R.OBSTACLE_RAYS, "LineStrips2D:strips")
    assert col.times.tolist() == recorded_ticks()
    t = recorded_ticks()[5]
    segs = np.array(col.rows[5].as_py()).reshape(N, 8, 2, 2)
    d = data[t]
    k = 3
    unit = np.array([np.cos(d["angles"][2] + k * np.pi / 4), np.sin(d["angles"][2] + k * np.pi / 4)])
    np.testing.assert_allclose(segs[2, k, 0], d["positions"][2] + RADIUS * unit, atol=1e-3)
    length = np.linalg.norm(segs[2, k, 1] - segs[2, k, 0])
    np.testing.assert_allclose(length, d["obstacle_rays"][2, k] * RANGE, rtol=1e-4)


def test_no_rays_unless_asked(tmp_path: Path, data) -> None:
    path = tmp_path / "recording.rrd"
    record(path, data[:50])
    rec = rrd.read(path)
    assert R.OBSTACLE_RAYS not in rec.entities and R.ROBOTS in rec.entities


def test_file_passes_rerun_rrd_verify(recorded) -> None:
    path, _ = recorded
    assert verify(path).returncode == 0


def test_a_bad_input_disables_the_recorder_without_stopping_the_run(tmp_path: Path, data) -> None:
    path = tmp_path / "recording.rrd"
    rec = R.Recording(path, config_toml=CONFIG, walls=WALLS, robot_radius=RADIUS, food_radius=1.5, n_robots=N,
                      every=1)
    d = data[0]
    rec.world_state(0, d["positions"], d["angles"], d["listening"], d["food"])
    rec.world_state(1, d["positions"][:3], d["angles"], d["listening"], d["food"])  # wrong shape: no raise
    rec.world_state(2, d["positions"], d["angles"], d["listening"], d["food"])  # ignored from now on
    rec.close()
    ticks, _ = rrd.read(path).robot_positions()
    assert ticks.tolist() == [0]  # what came before the failure is kept
    assert verify(path).returncode == 0


def test_bad_delivery_ids_do_not_raise(tmp_path: Path) -> None:
    rec = R.Recording(tmp_path / "recording.rrd", config_toml=CONFIG, walls=WALLS, robot_radius=RADIUS,
                      food_radius=1.5, n_robots=N)
    rec.deliveries(0, np.array([N + 5]), np.array([0]), np.zeros(0, int), np.zeros(0, int))
    rec.close()


def test_the_recorder_never_changes_its_inputs(tmp_path: Path, data) -> None:
    before = [{k: np.copy(v) for k, v in d.items()} for d in data[:60]]
    record(tmp_path / "recording.rrd", data[:60], record_rays=True)
    for d, b in zip(data[:60], before, strict=True):
        for key in b:
            np.testing.assert_array_equal(d[key], b[key])


CHILD = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
    from test_recording import synthetic, N, WALLS, CONFIG, RADIUS
    from swarmevo.analysis.live.rrd_writer import Recording
    data = synthetic()
    rec = Recording(Path({path!r}), config_toml=CONFIG, walls=WALLS, robot_radius=RADIUS, food_radius=1.5,
                    n_robots=N, every=1, chunk_rows=5)
    for t in range(100):
        d = data[t]
        rec.world_state(t, d["positions"], d["angles"], d["listening"], d["food"])
    rec.flush()
    print("flushed", flush=True)
    t = 100
    while True:  # keep writing until killed
        d = data[t % len(data)]
        rec.world_state(t, d["positions"], d["angles"], d["listening"], d["food"])
        t += 1
        time.sleep(0.001)
""")


def test_a_killed_recording_keeps_what_was_flushed(tmp_path: Path, data) -> None:
    path = tmp_path / "recording.rrd"
    code = CHILD.format(root=str(ROOT), tests=str(ROOT / "tests"), path=str(path))
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "flushed"
        flushed = path.stat().st_size
        # let it write some more chunks, then kill it mid-stream
        wait_for(lambda: path.stat().st_size > flushed, 30, "chunks written after the flush")
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    # no footer after SIGKILL: verify the data, not the footer
    assert verify(path, "--check-footers", "false").returncode == 0
    ticks, positions = rrd.read(path).robot_positions()
    assert ticks[:100].tolist() == list(range(100))
    np.testing.assert_allclose(positions[:100], np.stack([d["positions"] for d in data[:100]]), atol=1e-4)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_live_streams_to_a_running_viewer_as_well_as_the_file(tmp_path: Path, data) -> None:
    port = _free_port()
    received = tmp_path / "received.rrd"
    # a headless gRPC server standing in for the viewer, saving what it receives
    server = subprocess.Popen([str(RERUN), "--serve-grpc", "--port", str(port), "--save", str(received)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        wait_for(lambda: R.viewer_reachable(url), 30, "the viewer stand-in")
        path = tmp_path / "recording.rrd"
        record(path, data, live=True, live_url=url)

        def received_ticks() -> list[int] | None:
            try:  # the server may still be writing the file
                ticks = rrd.read(received).robot_positions()[0].tolist()
            except Exception:
                return None
            return ticks if len(ticks) >= len(recorded_ticks()) else None

        ticks = wait_for(received_ticks, 30, "the viewer stand-in to save every recorded tick")
    finally:
        os.killpg(server.pid, signal.SIGKILL)  # the wrapper script and the rerun binary it started
        server.wait(timeout=30)
    assert ticks == recorded_ticks()
    assert rrd.read(path).robot_positions()[0].tolist() == recorded_ticks()


def test_live_without_a_viewer_still_writes_the_file(tmp_path: Path, data) -> None:
    path = tmp_path / "recording.rrd"
    record(path, data[:50], live=True, live_url=f"rerun+http://127.0.0.1:{_free_port()}/proxy")
    assert rrd.read(path).robot_positions()[0].tolist() == list(range(0, 50, EVERY))


def test_several_recordings_in_one_process_stay_apart(tmp_path: Path, data) -> None:
    a, b = tmp_path / "a" / "recording.rrd", tmp_path / "b" / "recording.rrd"
    record(a, data[:100])
    record(b, data[:40])
    assert len(rrd.read(a).robot_positions()[0]) == 10
    assert len(rrd.read(b).robot_positions()[0]) == 4
