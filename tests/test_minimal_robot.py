"""The minimal robot of docs/protocol.md §12.9, taken from the page itself and joined to a small
lockstep run through --external-robots: the run completes with it moving and exchanging
genomes, and its generations.csv is the inline runner's, so the page cannot drift from the code."""

import json
import shlex
import subprocess
import sys
from pathlib import Path

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from tests.helpers import wait_for

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
MARK = "<!-- minimal_robot.py -->\n```python\n"
ROBOT = 2


def minimal_robot(where: Path) -> Path:
    text = DOC.read_text()
    start = text.index(MARK) + len(MARK)
    path = where / "minimal_robot.py"
    path.write_text(text[start:text.index("\n```\n", start)] + "\n")
    return path


def test_the_minimal_robot_of_the_doc_joins_a_run_and_reproduces_inline(tmp_path):
    cfg = config_from_dict({
        "run": {"robots": 5, "steps": 800, "seed": 7, "task": "navigation", "selection": "rank",
                "record": False},
        "world": {"width": 300.0, "height": 250.0},
        "robot": {"evaluation_ticks": 100, "evaluation_jitter": 30, "listening_ticks": 25}})
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "swarmevo", "run", "--config", str(conf),
                             "--out", str(out), "--quiet", "--external-robots", str(ROBOT)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    robot = None
    log = tmp_path / "minimal.log"
    try:
        listed = out / "logs" / "external.txt"
        (line,) = wait_for(lambda: listed.exists() and listed.read_text().splitlines(), 60,
                           "logs/external.txt")
        cmd = shlex.split(line)
        at = cmd.index("-m")
        assert cmd[at + 1] == "robot"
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
    rows = [ln.split(",") for ln in (out / "generations.csv").read_text().splitlines()[1:]]
    mine = [r for r in rows if int(r[0]) == ROBOT]
    assert len(mine) >= 4 and any(float(r[4]) != 0.0 for r in mine)  # it moved (navigation)
    assert any(int(r[5]) != ROBOT for r in mine)  # it took a genome it heard
    assert any(int(r[5]) == ROBOT for r in rows if int(r[0]) != ROBOT)  # and gave its own
    inline = run_inline(cfg.replace("run", mode="inline"), tmp_path / "inline")
    assert (out / "generations.csv").read_bytes() == \
        (tmp_path / "inline" / "generations.csv").read_bytes()
    assert summary["deliveries"] == inline["deliveries"] > 0
