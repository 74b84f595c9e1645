"""Cost of the rerun recording on an inline 50-robot foraging run: with and without, alternated
in one process run so both see the same machine; prints the wall times, the process CPU times
(every thread, rerun's writer included) and the overheads.

    python bench/recording_overhead.py [--steps 50000] [--repeats 3] [--every 25]

The wall-time overhead is the minimum over the repeats of each; on a loaded machine the CPU-time
overhead (also the minimum of each) is the steadier figure.
"""

import argparse
import tempfile
import time
from pathlib import Path

from swarmevo.analysis.rundir import RunDirectory

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=50_000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--every", type=int, default=25)
    a = p.parse_args()
    wall = {True: float("inf"), False: float("inf")}
    cpu = dict(wall)
    size = 0
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(a.repeats):
            for record in (False, True):
                cfg = config_from_dict({"run": {"mode": "inline", "steps": a.steps, "seed": rep,
                                                "record": record, "record_every": a.every}})
                out = Path(tmp) / f"{rep}-{record}"
                start = time.process_time()
                s = run_inline(cfg, out, progress=False)
                cpu[record] = min(cpu[record], time.process_time() - start)
                wall[record] = min(wall[record], s["wall_s"])
                if record:
                    size = RunDirectory(out).recording_file.stat().st_size
    off, on = wall[False], wall[True]
    print(f"steps {a.steps}, every {a.every}: without {off:.3f} s ({a.steps / off:,.0f} steps/s), "
          f"with {on:.3f} s ({a.steps / on:,.0f} steps/s): overhead {100 * (on / off - 1):.1f} %")
    print(f"process CPU (setup and close included): without {cpu[False]:.3f} s, with {cpu[True]:.3f} s: "
          f"overhead {100 * (cpu[True] / cpu[False] - 1):.1f} %")
    print(f"recording: {size / 1e6:.2f} MB, projected for 500,000 steps: "
          f"{size / a.steps * 5e5 / 1e6:.0f} MB")


if __name__ == "__main__":
    main()
