"""Benchmark helper: `swarmevo run` in this process, timing its start-up (not a test).

    python bench/first_tick.py run --mode inline --steps 1 --out DIR [other run flags]

Runs the CLI as `swarmevo` would and writes DIR/first_tick.json: the seconds from the launch of
this process to the start of the first tick (Simulation.step's first call) and to its end. The
launch is the Unix time in the environment variable SWARMEVO_LAUNCH (bench/ab.py sets it just
before it starts the process, so interpreter start-up counts), else the time this script began.
Inline runs only (the distributed launcher steps no Simulation). Use it through bench/ab.py to
compare two commits:

    python bench/ab.py 0d8332a speed --pairs 10 -- python bench/first_tick.py run --mode inline \\
        --steps 1 --quiet --no-record --out {out}
"""

import os
import time

LAUNCH = float(os.environ.get("SWARMEVO_LAUNCH", time.time()))

import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import swarmevo.simulation  # noqa: E402
from swarmevo.cli import main  # noqa: E402


def _timed_first_tick(marks: dict[str, float]):
    step = swarmevo.simulation.Simulation.step

    def first(self):
        if "start" in marks:
            return step(self)
        marks["start"] = time.time() - LAUNCH
        try:
            return step(self)
        finally:
            marks["end"] = time.time() - LAUNCH

    return first


if __name__ == "__main__":
    args = sys.argv[1:]
    marks: dict[str, float] = {}
    swarmevo.simulation.Simulation.step = _timed_first_tick(marks)
    code = main(args)
    if "--out" in args and marks:
        out = Path(args[args.index("--out") + 1])
        (out / "first_tick.json").write_text(json.dumps(
            {"first_tick_start_s": marks["start"], "first_tick_end_s": marks["end"]}) + "\n")
    sys.exit(code)
