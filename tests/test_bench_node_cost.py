"""bench/robot_node_cost.py runs on a tiny setting: its tables printed, its JSON complete (what it
measures is not checked: a benchmark is no pass/fail test of speed)."""

import json
import math
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "bench" / "robot_node_cost.py"
KEYS = {"decode", "inbox", "act", "encode", "publish", "glue", "tick"}


def test_robot_node_cost_prints_its_tables_and_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "cost.json"
    done = subprocess.run([sys.executable, str(BENCH), "--ticks", "20", "--warmup", "20",
                           "--robots", "1,2", "--batch", "1,2", "--batch-reps", "20",
                           "--json", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("| robots | form | zenoh I/O | decode | inbox | act | encode | "
                             "publish | glue | tick | process tick |") == 2
    assert "load average" in done.stdout and "| 2 | BROADCAST | 328 |" in done.stdout
    data = json.loads(out.read_text())
    assert data["machine"]["cores"] >= 1 and len(data["machine"]["load_average_end"]) == 3
    assert set(data["phases"]) | {"tick"} == KEYS
    assert [n["robots"] for n in data["node"]] == [1, 2]
    for n in data["node"]:
        for table in ("us_per_robot_tick", "median_us_per_robot_tick"):
            assert set(n[table]) == KEYS
            assert all(math.isfinite(v) for v in n[table].values())
        assert n["form"] == "lists" and n["zenoh_io"] == "one thread" and not n["numba_imported"]
        window = n["window"]
        assert window["robot_ticks"] == 20 * n["robots"] == window["acts_as_inline"]
        assert n["messages_arrived"] == {k: n["messages_sent"][k] for k in n["messages_arrived"]}
    assert [(b["k"], b["message"], b["probes"]) for b in data["batching"]] == [
        (1, "ACT", 20), (1, "BROADCAST", 20), (2, "ACT", 20), (2, "BROADCAST", 20)]
    for b in data["batching"]:
        assert all(b[f"{m}_us_per_message"] > 0 for m in ("separate", "spaced", "joined"))
