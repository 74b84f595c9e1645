"""Config fuzz: randomly broken config files are refused with status 2 and one line naming the
key (or --config for a file that is not TOML); nothing is created and nothing is started."""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from swarmevo.shared.runconfig import choices

from swarmevo import cli
from swarmevo.config import SECTIONS, Config

WRONG_TYPES: dict[type, tuple] = {
    bool: (1, "yes", 0.5, [True]),
    int: (1.5, "3", True, [1], {"a": 1}),
    float: ("0.5", True, [0.5], {"x": 1.0}),
    str: (3, 1.5, False, ["best"]),
}


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else
                                            "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_text(nested: dict[str, Any]) -> str:
    lines = [f"{section} = {toml_value(values)}" for section, values in nested.items()
             if not isinstance(values, dict)]  # top-level keys come before any table
    for section, values in nested.items():
        if not isinstance(values, dict):
            continue
        lines.append(f"[{section}]")
        lines += [f"{k} = {toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def field_type(f: dataclasses.Field) -> type:
    return f.type if isinstance(f.type, type) else type(f.default)


def bad_value(f: dataclasses.Field, rng: np.random.Generator) -> Any:
    """A value the field must refuse: wrong type, out of range, NaN, or not a choice."""
    t, meta = field_type(f), f.metadata
    options: list[Any] = list(WRONG_TYPES[t])
    names = choices(f)
    if names is not None:
        options += ["", "nope", names[0].upper() + "x"]
    if "min" in meta:
        lo, hi = meta["min"], meta["max"]
        if t is int:
            options += [lo - 1, lo - 1000, hi + 1]
        else:
            options += [lo - 0.001, lo - 1e6, hi * 2 + 1.0, math.nan, math.inf, -math.inf]
    return options[int(rng.integers(len(options)))]


def broken_config(rng: np.random.Generator) -> tuple[str, str]:
    """(TOML text, what the error must name)."""
    nested = Config().to_dict()
    for section in list(nested):  # keep only a few keys of the valid base, as users do
        keys = list(nested[section])
        keep = rng.choice(len(keys), size=int(rng.integers(0, len(keys) + 1)), replace=False)
        nested[section] = {keys[i]: nested[section][keys[i]] for i in sorted(keep)}
    section = list(SECTIONS)[int(rng.integers(len(SECTIONS)))]
    fields = dataclasses.fields(SECTIONS[section])
    kind = int(rng.integers(10))
    if kind <= 5:
        f = fields[int(rng.integers(len(fields)))]
        nested[section][f.name] = bad_value(f, rng)
        return toml_text(nested), f"{section}.{f.name}"
    if kind == 6:
        nested[section]["no_such_" + str(int(rng.integers(1000)))] = 1
        key = next(k for k in nested[section] if k.startswith("no_such_"))
        return toml_text(nested), f"{section}.{key}"
    if kind == 7:
        name = ["runs", "comm", "robots", "x"][int(rng.integers(4))]
        nested[name] = {"a": 1}
        return toml_text(nested), f"[{name}]"
    if kind == 8:
        nested[section] = [1, 2] if rng.random() < 0.5 else 3
        return toml_text(nested), f"[{section}]"
    text = toml_text(nested) + "[run]\nrobots = 3\n"  # broken TOML from here on
    cut = ["[world\n", "x = \n", "a = 'unclosed\n", "= 3\n", "robots = 1 2\n",
           "[run]\n", "v = 99999999999999999999999\n"][int(rng.integers(7))]
    pos = int(rng.integers(len(text) + 1))
    nl = text.rfind("\n", 0, pos) + 1
    return text[:nl] + cut + text[nl:], "--config"


@pytest.fixture
def no_processes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail loudly if anything tries to start a process or a run."""
    def refuse(*_: Any, **__: Any) -> None:
        raise AssertionError("a process or run was started")

    monkeypatch.setattr(subprocess, "Popen", refuse)
    import swarmevo.runner

    monkeypatch.setattr(swarmevo.runner, "run", refuse)


def check_refusal(code: int, stderr: str, names: str, out: Path) -> None:
    lines = stderr.strip().splitlines()
    assert code == 2, stderr
    assert len(lines) == 1, stderr
    assert lines[0].startswith("swarmevo run: ") and names in lines[0], (names, stderr)
    assert not out.exists()


def test_broken_configs_exit_2_naming_the_key(tmp_path: Path, capsys: pytest.CaptureFixture,
                                              no_processes: None) -> None:
    rng = np.random.default_rng(2024)
    names = set()
    for i in range(300):
        text, what = broken_config(rng)
        conf = tmp_path / f"c{i}.toml"
        conf.write_text(text)
        out = tmp_path / f"out{i}"
        try:
            code = cli.main(["run", "--config", str(conf), "--out", str(out), "--quiet"])
        except SystemExit as e:
            code = e.code
        captured = capsys.readouterr()
        assert captured.out == ""
        check_refusal(code, captured.err, what, out)
        names.add(what.split(".")[0])
    assert {"--config", "run", "world", "robot", "comms"} <= names
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith(".toml")) == []


def test_broken_configs_through_the_real_command(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    for i in range(6):
        text, what = broken_config(rng)
        if i == 0:
            text, what = "[run\nrobots = 3\n", "--config"
        conf = tmp_path / f"c{i}.toml"
        conf.write_text(text)
        out = tmp_path / f"out{i}"
        r = subprocess.run([sys.executable, "-m", "swarmevo", "run", "--config", str(conf),
                            "--out", str(out), "--quiet"], capture_output=True, text=True,
                           cwd=tmp_path, timeout=120)
        assert r.stdout == ""
        check_refusal(r.returncode, r.stderr, what, out)
    assert not (tmp_path / "runs").exists()


# A node reads the run file through the same dataclasses: [run] and [comms], and its own sections.
NODES = {
    "swarmevo.world": ("swarmevo.world.node", ("run", "comms", "world")),
    "swarmevo.host_world": ("swarmevo.host_world", ("run", "comms", "world")),
    "swarmevo.robot": ("swarmevo.robot.node", ("run", "comms", "robot")),
    "swarmevo.comms.broker_node": ("swarmevo.comms.broker_node", ("run", "comms")),
    "swarmevo.analysis.live.recorder": ("swarmevo.analysis.live.recorder",
                                        ("run", "comms", "world", "robot")),
}


def node_argv(module: str, conf: Path, tmp_path: Path) -> list[str]:
    """A node's command line, connecting to a port nothing listens on."""
    from swarmevo.comms.session import free_port

    argv = ["--config", str(conf), "--run-id", "fuzz", "--connect", f"tcp/127.0.0.1:{free_port()}"]
    return argv + (["--out", str(tmp_path / "out")] if "recorder" in module else [])


def broken_for(sections: tuple[str, ...], rng: np.random.Generator) -> tuple[str, str]:
    """A broken config whose fault is in what the node reads."""
    while True:
        text, what = broken_config(rng)
        if what == "--config" or what.startswith("[") or what.split(".")[0] in sections:
            return text, what


@pytest.mark.parametrize("module", list(NODES))
def test_a_node_refuses_a_hand_edited_run_file_naming_the_key(
        module: str, tmp_path: Path, capsys: pytest.CaptureFixture,
        monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    import swarmevo.comms.runfile

    monkeypatch.setattr(swarmevo.comms.runfile, "exit_on_sigterm", lambda: None)
    main = importlib.import_module(NODES[module][0]).main
    rng = np.random.default_rng(len(module))
    names = set()
    for i in range(40):
        text, what = broken_for(NODES[module][1], rng)
        conf = tmp_path / f"c{i}.toml"
        conf.write_text(text)
        with pytest.raises(SystemExit) as e:
            main(node_argv(module, conf, tmp_path))
        lines = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(lines) == 1, (what, lines)
        assert lines[0].startswith(f"python -m {module}: ") and what in lines[0], (what, lines)
        names.add(what.split(".")[0])
    assert set(NODES[module][1]) <= names
    assert not (tmp_path / "out").exists()


def test_a_node_refuses_a_bad_value_through_the_real_command(tmp_path: Path) -> None:
    nested = Config().to_dict()
    nested["run"]["deadline_s"] = 0.0
    conf = tmp_path / "c.toml"
    conf.write_text(toml_text(nested))
    r = subprocess.run([sys.executable, "-m", "swarmevo.robot", *node_argv("robot", conf, tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr == (
        "python -m swarmevo.robot: run.deadline_s: 0.0 is out of range; allowed: a number from 0.001 "
        "to 3600.0\n")


def test_choices_may_be_named_when_validated() -> None:
    from swarmevo.shared.runconfig import ConfigError, choices, section_from_dict

    registered = ["a"]

    @dataclasses.dataclass(frozen=True)
    class Section:
        pick: str = dataclasses.field(default="a", metadata={"choices": lambda: tuple(registered)})

    assert choices(dataclasses.fields(Section)[0]) == ("a",)
    with pytest.raises(ConfigError, match="x.pick: 'b' is not allowed; allowed: a$"):
        section_from_dict("x", Section, {"pick": "b"})
    registered.append("b")
    assert section_from_dict("x", Section, {"pick": "b"}) == Section("b")
