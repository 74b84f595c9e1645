"""The Python API (swarmevo/api.py, docs/api.md): every example of the page, run in order in a
fresh directory as a notebook would; each entry point against the files the CLI writes; Table;
the custom figure example. Tiny runs only (10 robots or fewer, at most 3,000 steps)."""

import json
import os
import re
import shutil
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import swarmevo
from swarmevo.api import Table, swarm_fitness_of
from swarmevo.experiment import main as experiment

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "api.md"
FIGURE = ROOT / "docs" / "examples" / "custom_figure.py"
BLOCK = re.compile(r"^```(python|bash)\n(.*?)^```$", re.S | re.M)
SMALL = {"run.robots": 10, "run.steps": 3000, "run.record": False, "world.width": 300.0,
         "world.height": 300.0, "robot.evaluation_ticks": 300, "robot.evaluation_jitter": 50,
         "robot.listening_ticks": 60}


def doc_blocks() -> list[tuple[str, str]]:
    return [(m.group(1), m.group(2)) for m in BLOCK.finditer(DOC.read_text())]


def test_every_example_of_the_page_runs_in_order(tmp_path, monkeypatch, capsys):
    blocks = doc_blocks()
    assert [kind for kind, _ in blocks].count("python") >= 6
    assert [kind for kind, _ in blocks].count("bash") == 2
    (tmp_path / "docs" / "examples").mkdir(parents=True)
    shutil.copy(FIGURE, tmp_path / "docs" / "examples")  # the page runs it from the project
    monkeypatch.chdir(tmp_path)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    namespace: dict = {"__name__": "__main__"}
    for i, (kind, code) in enumerate(blocks):
        if kind == "python":
            exec(compile(code, f"docs/api.md block {i}", "exec"), namespace)
        else:
            done = subprocess.run(["bash", "-euc", code], cwd=tmp_path, env=env,
                                  capture_output=True, text=True, timeout=300)
            assert done.returncode == 0, f"block {i}: {done.stderr}"
    out = capsys.readouterr().out
    assert "comms.loss: 1.5 is out of range" in out
    assert (tmp_path / "runs" / "t-0" / "summary.json").is_file()
    assert namespace["lossy"].directory.parent == Path("runs")
    assert namespace["sim"].tick == 3000
    assert len(namespace["sweep"].runs) == 4
    figure = tmp_path / "fitness.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- run --------------------------------------------------------------------------------

@pytest.mark.parametrize("config,overrides,key", [
    (None, {"run.robot": 10}, "run.robot"),
    (None, {"run.robots": "ten"}, "run.robots"),
    (None, {"comms.loss": 2.0}, "comms.loss"),
    ({"comms": {"loss": -1.0}}, {}, "comms.loss"),
    ({"radio": {"range": 40}}, {}, "[radio]"),
    (None, {"run.selection": "fittest"}, "run.selection"),
    (None, {"robot.evaluation_jitter": 400, "robot.evaluation_ticks": 300},
     "robot.evaluation_jitter"),
    (None, {"robots": 10}, "robots"),
])
def test_a_bad_value_is_a_config_error_naming_its_key_before_anything_is_written(
        tmp_path, config, overrides, key):
    with pytest.raises(swarmevo.ConfigError, match=re.escape(key)):
        swarmevo.run(config, tmp_path / "out", overrides=overrides)
    assert not (tmp_path / "out").exists()


def test_bad_mode_and_bad_files_are_refused(tmp_path):
    with pytest.raises(swarmevo.ConfigError, match="run.mode"):
        swarmevo.run(None, tmp_path / "a", mode="remote")
    with pytest.raises(swarmevo.ConfigError, match="run.mode"):
        swarmevo.run(None, tmp_path / "a", overrides={"run.mode": "distributed"})
    toml = tmp_path / "bad.toml"
    toml.write_text("[world]\nwidht = 300.0\n")
    with pytest.raises(swarmevo.ConfigError, match="world.widht"):
        swarmevo.run(toml, tmp_path / "a")
    with pytest.raises(swarmevo.ConfigError, match="no such file"):
        swarmevo.run(tmp_path / "missing.toml", tmp_path / "a")
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "x").write_text("")
    with pytest.raises(FileExistsError, match="force=True"):
        swarmevo.run(None, tmp_path / "used", overrides=SMALL)
    assert not (tmp_path / "a").exists()


def test_the_default_out_is_named_as_the_cli_names_it_and_is_fresh(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tiny = {**SMALL, "run.robots": 3, "run.steps": 50, "run.seed": 4}
    first = swarmevo.run(overrides=tiny)
    second = swarmevo.run(overrides=tiny)
    assert first.directory != second.directory
    for result in (first, second):
        assert result.directory.parent == Path("runs")
        assert re.fullmatch(r"\d{8}-\d{6}-foraging-best-seed4(-\d+)?", result.directory.name)
        assert result.summary_file.is_file()


def test_run_returns_the_summary_and_the_paths_and_load_run_reads_them_back(tmp_path):
    result = swarmevo.run({"run": {"task": "navigation"}}, tmp_path / "one",
                          overrides={**SMALL, "run.record": True, "run.record_every": 50})
    summary = json.loads((tmp_path / "one" / "summary.json").read_text())
    assert result.summary == summary
    assert result.config.run.task == "navigation" and result.config.run.mode == "inline"
    assert result.config_file.read_text() == result.config.to_toml()
    assert result.recording_file is not None and result.recording_file.stat().st_size > 0
    assert result.generations_file.is_file() and result.pools_file.is_file()

    data = swarmevo.load_run(tmp_path / "one")
    assert data.finished and data.failure is None
    assert data.config == result.config
    assert data.summary == summary
    assert len(summary["swarm_fitness"]) >= 4
    assert data.swarm_fitness.tolist() == summary["swarm_fitness"]
    assert swarm_fitness_of(data.generations, 10).tolist() == summary["swarm_fitness"]
    g = data.generations
    assert len(g) == summary["generation_rows"]
    assert g.columns[:5] == ("robot", "generation", "start_tick", "end_tick", "fitness")
    assert g["robot"].dtype == np.int64 and g["fitness"].dtype == np.float64
    lines = result.generations_file.read_text().splitlines()
    assert lines[1].split(",")[0] == str(g["robot"][0])
    assert float(lines[-1].split(",")[4]) == g["fitness"][-1]
    assert len(data.pools) == len(result.pools_file.read_text().splitlines()) - 1
    assert data.pools["sender"].dtype == np.int64
    assert g["heard"].sum() == len(data.pools)  # one pool entry per genome heard, own included


def test_load_run_of_an_unfinished_run_sums_f_s_from_its_records(tmp_path):
    result = swarmevo.run(None, tmp_path / "one", overrides=SMALL)
    shutil.copytree(result.directory, tmp_path / "partial")
    (tmp_path / "partial" / "summary.json").unlink()
    with open(tmp_path / "partial" / "generations.csv", "a") as f:
        f.write("3,99,0,1")  # a line being written: left out
    data = swarmevo.load_run(tmp_path / "partial")
    assert not data.finished and data.summary == {}
    assert data.swarm_fitness.tolist() == result.summary["swarm_fitness"]
    with pytest.raises(FileNotFoundError, match="no config.toml"):
        swarmevo.load_run(tmp_path)


def test_a_distributed_run_goes_through_the_launcher_and_matches_inline(tmp_path):
    config = {"run": {"robots": 4, "steps": 600, "record": False, "robots_per_process": 4},
              "world": {"width": 300.0, "height": 300.0},
              "robot": {"evaluation_ticks": 100, "evaluation_jitter": 20, "listening_ticks": 20}}
    distributed = swarmevo.run(config, tmp_path / "d", mode="distributed")
    inline = swarmevo.run(config, tmp_path / "i")
    assert distributed.summary["mode"] == "distributed"
    assert distributed.summary["processes"]["robot"] == 1
    assert distributed.generations_file.read_bytes() == inline.generations_file.read_bytes()
    assert distributed.swarm_fitness.tolist() == inline.swarm_fitness.tolist()


# --- Simulation -------------------------------------------------------------------------

def test_a_simulation_stepped_by_hand_gives_the_inline_records(tmp_path):
    config = swarmevo.make_config(overrides={**SMALL, "run.steps": 2000})
    sim = swarmevo.Simulation(config)
    n, genes = 10, sim.genomes.shape[1]
    assert sim.tick == 0 and sim.positions.shape == (n, 2) and sim.headings.shape == (n,)
    assert sim.food.shape == (config.world.food, 2)
    first = sim.step()
    assert first == [] and sim.tick == 1
    finished = first + sim.advance(1999)
    assert sim.tick == 2000
    assert sim.evaluating.dtype == bool and (sim.evaluating == ~sim.listening).all()
    assert sim.fitness.shape == (n,) and sim.generation.dtype == np.int64
    assert sim.genomes.shape == (n, genes)

    names = ("positions", "headings", "evaluating", "listening", "fitness", "generation",
             "genomes", "food")
    before = {name: getattr(sim, name) for name in names}
    for name in names:
        getattr(sim, name)[...] = 1  # a copy: the simulation is unchanged
    for name in names:
        assert np.array_equal(getattr(sim, name), before[name]), name

    by_hand = Table.from_records(finished)
    inline = swarmevo.run(config, tmp_path / "inline").load().generations
    assert by_hand.columns == inline.columns and len(by_hand) == len(inline) > 10
    for name in by_hand:
        assert np.array_equal(by_hand[name], inline[name]), name
    assert (sim.generation == np.bincount(by_hand["robot"], minlength=n)).all()

    nav = swarmevo.Simulation({"run": {"task": "navigation", "robots": 3}})
    assert nav.food.shape == (0, 2) and nav.config.run.robots == 3


# --- load_sweep -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    """Two methods, two runs each, with the CLI's `swarmevo experiment` (which analyses it)."""
    out = tmp_path_factory.mktemp("api") / "sweep"
    assert experiment(["--out", str(out), "--tasks", "foraging", "--selections", "best,random",
                       "--runs", "2", "--steps", "3000", "--robots", "10", "--vary",
                       "robot.evaluation_ticks=600", "--workers", "1"]) == 0
    return out


def test_load_sweep_gives_every_run_with_its_condition(sweep_dir, tmp_path):
    sweep = swarmevo.load_sweep(sweep_dir)
    assert sweep.keys == ("task", "robots", "steps", "loss")
    assert len(sweep.runs) == 4 and sweep.skipped == ()
    labels = (*sweep.keys, "selection", "seed", "run")
    s = sweep.summary
    assert len(s) == 4 and s.columns[:len(labels)] == labels
    assert s["selection"].tolist() == ["best", "best", "random", "random"]
    assert set(s["task"].tolist()) == {"foraging"} and s["robots"].tolist() == [10] * 4
    assert s["steps"].dtype == np.int64 and s["loss"].dtype == np.float64

    rows = 0
    for path in sweep.runs:
        run = sweep.run(path)
        mine = sweep.generations.where(run=path)
        assert len(mine) == len(run.generations) > 0
        assert np.array_equal(mine["fitness"], run.generations["fitness"])
        assert set(mine["selection"].tolist()) == {run.config.run.selection}
        assert set(mine["seed"].tolist()) == {run.config.run.seed}
        fs = sweep.swarm_fitness.where(run=path)
        assert fs["swarm_fitness"].tolist() == run.summary["swarm_fitness"]
        assert fs["generation"].tolist() == list(range(len(fs)))
        assert s.where(run=path)["generations_complete"].tolist() == [len(fs)]
        rows += len(run.generations)
    assert len(sweep.generations) == rows
    assert sweep.generations.columns[:len(labels)] == labels

    assert sweep.measures is not None and len(sweep.measures) == 4
    assert sorted(sweep.measures["run"].tolist()) == sorted(sweep.runs)
    assert len(sweep.measures.where(selection="best")) == 2
    assert sweep.pressure["selection"].tolist() == ["best", "random"]
    assert {"generation", "z", "S", "T", "S_env", "S_task"} <= set(sweep.selection)
    assert set(sweep.selection["selection"].tolist()) == {"best", "random"}
    assert sweep.tests["significant"].dtype == bool

    elsewhere = tmp_path / "report"
    assert swarmevo.load_sweep(sweep_dir, report_dir=elsewhere).report == {}
    fresh = swarmevo.load_sweep(sweep_dir, analyze=True, report_dir=elsewhere, horizon=2)
    assert (elsewhere / "report.md").is_file()
    assert fresh.measures["horizon"].tolist() == [2] * 4
    with pytest.raises(FileNotFoundError, match="no finished run"):
        swarmevo.load_sweep(tmp_path)


def test_the_custom_figure_example_draws_a_png(sweep_dir, tmp_path):
    out = tmp_path / "figure.png"
    done = subprocess.run([sys.executable, str(FIGURE), str(sweep_dir), str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert out.stat().st_size > 5000 and out.read_bytes()[:4] == b"\x89PNG"
    assert subprocess.run([sys.executable, str(FIGURE)], capture_output=True).returncode == 2


# --- Table ------------------------------------------------------------------------------

def test_table_columns_rows_and_filters():
    t = Table(selection=["best", "random", "best"], fitness=[1.0, 2.0, 3.0], run=[0, 1, 2])
    assert len(t) == 3 and list(t) == ["selection", "fitness", "run"]
    assert t.columns == ("selection", "fitness", "run")
    assert repr(t) == "Table(3 rows; columns: selection, fitness, run)"
    assert t.where(selection="best")["fitness"].tolist() == [1.0, 3.0]
    assert t.where(selection=["best", "random"], run=[1, 2])["run"].tolist() == [1, 2]
    assert t.where(t["fitness"] > 1.5, selection="best")["run"].tolist() == [2]
    assert t.where({"run": 1})["selection"].tolist() == ["random"]
    assert len(t.where(selection="worst")) == 0
    assert t[np.array([2, 0])]["run"].tolist() == [2, 0]
    assert t[["run", "selection"]].columns == ("run", "selection")
    assert Table(t.where(selection="worst")).columns == t.columns  # no rows, the same columns
    assert list(t.rows())[1] == {"selection": "random", "fitness": 2.0, "run": 1}
    copy = t.copy()
    copy["run"][0] = 9
    assert t["run"][0] == 0 and isinstance(copy, Table)
    with pytest.raises(KeyError, match="no column 'seed'; the columns are: selection"):
        t.where(seed=0)
    with pytest.raises(ValueError, match="2 rows, the table has 3"):
        t["extra"] = [1, 2]
    with pytest.raises(ValueError, match="1-D"):
        Table(x=np.zeros((2, 2)))
    with pytest.raises(IndexError, match="mask"):
        t.where(np.array([True, False]))
    assert len(Table()) == 0


def test_to_pandas_without_pandas_raises_a_clear_import_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` raises ImportError
    with pytest.raises(ImportError, match="needs pandas, which swarmevo does not install"):
        Table(a=[1, 2]).to_pandas()


def test_to_pandas_hands_pandas_a_plain_dict_of_the_columns(monkeypatch):
    seen = []
    fake = types.ModuleType("pandas")
    fake.DataFrame = lambda data: seen.append(data) or "frame"
    monkeypatch.setitem(sys.modules, "pandas", fake)
    t = Table(a=[1, 2], b=["x", "y"])
    assert t.to_pandas() == "frame"
    assert type(seen[0]) is dict and list(seen[0]) == ["a", "b"]
    assert seen[0]["a"] is t["a"]


def test_a_table_is_a_dataframe_where_pandas_is_installed():
    pandas = pytest.importorskip("pandas")
    t = Table(selection=np.array(["best", "random"], dtype=object), f_c=[1.5, 2.5], run=[0, 1])
    for frame in (pandas.DataFrame(t), t.to_pandas()):
        assert list(frame.columns) == ["selection", "f_c", "run"] and len(frame) == 2
        assert frame["f_c"].tolist() == [1.5, 2.5]
        assert frame.where(frame["selection"] == "best").dropna()["run"].tolist() == [0]


def test_importing_swarmevo_and_the_api_loads_no_heavy_module():
    code = ("import sys, swarmevo\n"
            "heavy = ('numba', 'pymunk', 'zenoh', 'rerun', 'matplotlib', 'pandas')\n"
            "assert not [m for m in heavy if m in sys.modules], 'import swarmevo'\n"
            "from swarmevo import run, load_run, load_sweep, make_config, Table, RunData\n"
            "make_config({'run': {'robots': 3}})\n"
            "assert not [m for m in heavy if m in sys.modules], 'the API'\n"
            "print(swarmevo.Simulation.__module__, 'pymunk' in sys.modules)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["swarmevo.simulation", "True"]
