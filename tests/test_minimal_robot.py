"""The minimal robot of docs/protocol.md §12.9, taken from the page itself and joined to a small
lockstep run through --external-robots: the run completes with it moving and exchanging
genomes, and its generations.csv (behaviour descriptors included) and pools.csv are the inline
runner's, so the page cannot drift from the code. Once with the article's options, once with
robot.isolated = "inactive" (the external robot waits, listening, for a genome) and the world's
forward-only motors and front ray layout, which the robot needs to know nothing of."""

import csv
import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from tests.helpers import wait_for

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
MARK = "<!-- minimal_robot.py -->\n```python\n"
ARTICLE = ({"robots": 5, "seed": 7}, {"width": 300.0, "height": 250.0}, {}, 2)
INACTIVE = ({"robots": 6, "seed": 3},
            {"width": 250.0, "height": 200.0, "motors": "forward", "ray_layout": "front"},
            {"isolated": "inactive"}, 4)
"""(run, world, robot overrides, the external robot's id); robot 4 of INACTIVE waits in some of
its listening phases and each time hears a genome in the end."""


def minimal_robot(where: Path) -> Path:
    text = DOC.read_text()
    start = text.index(MARK) + len(MARK)
    path = where / "minimal_robot.py"
    path.write_text(text[start:text.index("\n```\n", start)] + "\n")
    return path


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("run,world,robot_options,rid", [ARTICLE, INACTIVE],
                         ids=["article", "inactive-forward-front"])
def test_the_minimal_robot_of_the_doc_joins_a_run_and_reproduces_inline(
        tmp_path, run, world, robot_options, rid):
    cfg = config_from_dict({
        "run": {"steps": 800, "task": "navigation", "selection": "rank", "record": False, **run},
        "world": world,
        "robot": {"evaluation_ticks": 100, "evaluation_jitter": 30, "listening_ticks": 25,
                  **robot_options}})
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "swarmevo", "run", "--config", str(conf),
                             "--out", str(out), "--quiet", "--external-robots", str(rid)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    robot = None
    log = tmp_path / "minimal.log"
    try:
        listed = out / "logs" / "external.txt"
        (line,) = wait_for(lambda: listed.exists() and listed.read_text().splitlines(), 60,
                           "logs/external.txt")
        cmd = shlex.split(line)
        at = cmd.index("-m")
        assert cmd[at + 1] == "swarmevo.robot"
        with open(log, "wb") as f:
            robot = subprocess.Popen([cmd[0], str(minimal_robot(tmp_path)), *cmd[at + 2:]],
                                     stdout=f, stderr=subprocess.STDOUT)
        _, stderr = proc.communicate(timeout=180)
        assert robot.wait(15) == 0, log.read_text()
    finally:
        proc.kill()
        if robot is not None:
            robot.kill()
    assert proc.returncode == 0, stderr + log.read_text()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["late"] == 0 and summary["malformed"] == 0
    rows = read_csv(out / "generations.csv")
    mine = [r for r in rows if int(r["robot"]) == rid]
    assert len(mine) >= 4 and any(float(r["fitness"]) != 0.0 for r in mine)  # it moved
    assert any(int(r["parent"]) != rid for r in mine)  # it took a genome it heard
    assert any(int(r["parent"]) == rid for r in rows if int(r["robot"]) != rid)  # gave its own
    assert any(float(r["path"]) > 0.0 for r in mine)  # its behaviour descriptors are there
    if robot_options.get("isolated") == "inactive":  # it waited for a genome, never kept alone
        longest = 100 + 25  # evaluation_ticks + listening_ticks: a generation that did not wait
        assert any(int(r["end_tick"]) - int(r["start_tick"]) > longest for r in mine)
        assert all(int(r["heard"]) > 1 for r in mine)
    pools = read_csv(out / "pools.csv")
    assert any(int(p["robot"]) == rid and int(p["sender"]) != rid for p in pools)  # it heard
    inline = run_inline(cfg.replace("run", mode="inline"), tmp_path / "inline")
    for name in ("generations.csv", "pools.csv"):
        assert (out / name).read_bytes() == (tmp_path / "inline" / name).read_bytes(), name
    assert summary["deliveries"] == inline["deliveries"] > 0
