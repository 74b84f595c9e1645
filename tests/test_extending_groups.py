"""A sensor group added in one file (docs/extending.md, "A sensor group"): the page's example
module written out as it stands and imported as a plugin; its readings, the compiled kernel's
against the same function run as plain Python; the obstacle readings unchanged by the new group;
an inline and a distributed lockstep run of its task (the same records); the page's command."""

import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from swarmevo.shared import protocol
from swarmevo.shared.tasks import NAVIGATION, SENSOR_GROUPS, SensorGroup, Task, register_group
from swarmevo.world import sensors
from swarmevo.world.config import WorldConfig
from swarmevo.world.core import World

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from swarmevo.launcher import run_distributed

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "extending.md"
BLOCK = re.compile(r"^```(python|bash)\n(.*?)^```$", re.S | re.M)


def section_blocks() -> list[tuple[str, str]]:
    text = DOC.read_text()
    start = text.index("\n## A sensor group\n")
    end = text.find("\n## ", start + 1)
    return [(m.group(1), m.group(2)) for m in BLOCK.finditer(text[start:end if end > 0 else None])]


@pytest.fixture(scope="module")
def plugin(tmp_path_factory: pytest.TempPathFactory):
    """The page's module, written out and importable here and in every process a run starts."""
    blocks = section_blocks()
    assert [kind for kind, _ in blocks] == ["python", "bash"]
    code = blocks[0][1]
    assert code.startswith("# my_light.py\n")
    where = tmp_path_factory.mktemp("plugin")
    (where / "my_light.py").write_text(code)
    sys.path.insert(0, str(where))
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(where), str(ROOT), saved) if p)
    try:
        yield importlib.import_module("my_light"), where, blocks[1][1]
    finally:
        sys.path.remove(str(where))
        if saved is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = saved


def small(**run) -> object:
    return config_from_dict({
        "run": {"task": "phototaxis", "plugins": "my_light", "robots": 6, "steps": 1200,
                "seed": 4, "robots_per_process": 3, "record": False, **run},
        "world": {"width": 500.0, "height": 400.0},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40},
    })


def test_the_group_is_data_from_which_the_task_and_sense_follow(plugin):
    task = plugin[0].PHOTOTAXIS
    assert SENSOR_GROUPS["light"].width == 2
    assert [(p.group.name, p.offset) for p in task.groups] == [("obstacle", 0), ("light", 8)]
    assert task.columns("light") == slice(8, 10) and task.n_sensors == 10
    assert task.genome_size == (10 + 3) * 2 and not task.food
    assert protocol.n_sensors("phototaxis") == 10
    assert protocol.sense_layout(10).size == protocol.sense_layout(8).size + 16


def test_the_compiled_kernel_reads_as_the_plain_function_and_leaves_the_obstacles_alone(plugin):
    my_light = plugin[0]
    cfg = WorldConfig(width=500.0, height=400.0)
    light = World(cfg, 12, my_light.PHOTOTAXIS, np.random.default_rng(6))
    plain = World(cfg, 12, NAVIGATION, np.random.default_rng(6))
    moves = np.random.default_rng(7)
    for _ in range(40):
        actions = moves.uniform(-1, 1, (12, 2))
        light.step(actions)
        plain.step(actions)
    assert np.array_equal(light.sensors[:, :8], plain.sensors)
    out = light.readings.copy()
    out[:, 8:10] = -1.0
    w = light
    my_light.light_sensors(w.positions, w.heading, w._dirs, w._wall, w.walls, w.food,
                           cfg.robot_radius, cfg.food_radius, cfg.sensor_range,
                           cfg.food_rays_through_walls, cfg.width, cfg.height, w.cell, w.nx, w.ny,
                           w._robot_start, w._robot_order, w._food_start, w._food_order, out, 8)
    assert np.array_equal(out, light.readings)
    assert 0.0 <= light.sensors[:, 8:].min() and light.sensors[:, 8:].max() <= 1.0
    assert (light.sensors[:, 8:] > 0.0).any()


def test_its_task_runs_inline_and_distributed_with_the_same_records(plugin, tmp_path):
    inline = run_inline(small(), tmp_path / "inline")
    dist = run_distributed(small(), tmp_path / "dist")
    for name in ("generations.csv", "pools.csv"):
        assert (tmp_path / "inline" / name).read_bytes() == (tmp_path / "dist" / name).read_bytes()
    assert dist["ok"] and inline["generations_complete"] >= 3
    assert max(inline["swarm_fitness"]) > 0.0


def test_the_pages_command_runs(plugin, tmp_path):
    _, where, command = plugin
    done = subprocess.run(["bash", "-euc", command.strip() + " --out run --quiet --steps 4000"],
                          cwd=where, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}"
                                                     f"{os.environ['PATH']}"})
    assert done.returncode == 0, done.stderr
    assert (where / "run" / "generations.csv").read_text().count("\n") > 20


def test_a_kernel_of_other_arguments_or_a_clash_is_refused(tmp_path, monkeypatch):
    (tmp_path / "bad_group.py").write_text("def kernel(positions, out, offset):\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    group = SensorGroup("bad", 1, "bad_group:kernel")
    with pytest.raises(ValueError, match="SENSING"):
        sensors.group_kernel(group)
    with pytest.raises(ValueError, match="cannot import"):
        sensors.group_kernel(SensorGroup("missing", 1, "bad_group:nothing"))
    with pytest.raises(ValueError, match="already registered"):
        register_group(SensorGroup("obstacle", 1, "bad_group:kernel"))
    with pytest.raises(ValueError, match="width"):
        SensorGroup("wide", 3, "bad_group:kernel", ray_rgba=0xFFFFFFFF)
    with pytest.raises(ValueError, match="start with 'obstacle'"):
        Task("unknown", ("obstacle", "nowhere"), NAVIGATION.reward)
