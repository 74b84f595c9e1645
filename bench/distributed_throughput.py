"""Distributed lockstep throughput vs the bare transport floor, same process layouts.

For 50 robots at 1, 5, 10 and 50 robots per process: a real `swarmevo` lockstep run (foraging,
best, recording off) and bench/bare_loop.py's sense/act loop (same router placement, same message
sizes), interleaved, printing both rates and their ratio. --security compares the run's security
settings instead, interleaved within each repeat: none, acl (zenoh's user/password login and
access control, run.authenticate), tags (per-message BLAKE2b tags, run.message_tags), both.

    python bench/distributed_throughput.py [--steps 2000] [--layouts 1,5,10,50] [--repeat 3]
    python bench/distributed_throughput.py --layouts 1,10 --repeat 5 --security none,acl,tags,both
"""

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from swarmevo.config import config_from_dict
from swarmevo.launcher import run_distributed

BARE = Path(__file__).with_name("bare_loop.py")
SECURITY = {"none": {"authenticate": False, "message_tags": False},
            "acl": {"authenticate": True, "message_tags": False},
            "tags": {"authenticate": False, "message_tags": True},
            "both": {"authenticate": True, "message_tags": True}}


def bare(per_process: int, ticks: int) -> float:
    out = subprocess.run([sys.executable, str(BARE), "--robots", "50", "--per-process",
                          str(per_process), "--ticks", str(ticks), "--no-broadcast"],
                         capture_output=True, text=True, check=True).stdout
    return float(re.search(r"([\d.]+) ticks/s", out).group(1))


def real(per_process: int, steps: int, extra: dict) -> dict:
    cfg = config_from_dict({"run": {"mode": "distributed", "robots": 50, "steps": steps,
                                    "robots_per_process": per_process, "record": False, **extra}})
    with tempfile.TemporaryDirectory() as tmp:
        return run_distributed(cfg, Path(tmp) / "run")


def spread(values: list[float]) -> str:
    return f"{statistics.median(values):>8.1f} [{min(values):.1f}-{max(values):.1f}]"


def compare_security(a: argparse.Namespace) -> None:
    variants = a.security.split(",")
    print(f"{'robots/process':>14} " + " ".join(f"{v:>8}" for v in variants) + "  (ticks/s)")
    for k in (int(x) for x in a.layouts.split(",")):
        rates: dict[str, list[float]] = {v: [] for v in variants}
        for r in range(a.repeat):
            order = variants if r % 2 == 0 else variants[::-1]
            for v in order:
                rates[v].append(real(k, a.steps, {"broker_in": a.broker_in, **SECURITY[v]})
                                ["ticks_per_s"])
            print(f"{k:>14} " + " ".join(f"{rates[v][-1]:>8.1f}" for v in variants), flush=True)
        print(f"{'median':>14} " + " ".join(f"{statistics.median(rates[v]):>8.1f}"
                                           for v in variants), flush=True)
        for v in variants:
            print(f"{'':>14} {v}: median [min-max] {spread(rates[v])}", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--layouts", default="1,5,10,50")
    p.add_argument("--broker-in", default="world", choices=("world", "separate"))
    p.add_argument("--repeat", type=int, default=1,
                   help="measure each layout this many times, interleaved (this machine's rate "
                        "moves ±15 %% between runs); the last row of a layout is the median")
    p.add_argument("--security", metavar="V1,V2,...",
                   help=f"compare these security settings ({', '.join(SECURITY)}) instead of "
                        "the bare loop; order alternates between repeats")
    a = p.parse_args()
    if a.security:
        compare_security(a)
        return
    print(f"{'robots/process':>14} {'swarmevo ticks/s':>17} {'bare ticks/s':>13} {'ratio':>6}"
          f" {'start-up s':>10}")
    for k in (int(x) for x in a.layouts.split(",")):
        rates, floors = [], []
        for _ in range(a.repeat):
            s = real(k, a.steps, {"broker_in": a.broker_in})
            b = bare(k, a.steps)
            r = s["ticks_per_s"]
            rates.append(r)
            floors.append(b)
            print(f"{k:>14} {r:>17.1f} {b:>13.1f} {r / b:>6.2f} "
                  f"{s['launcher_wall_s'] - s['wall_s']:>10.1f}", flush=True)
        if a.repeat > 1:
            r, b = statistics.median(rates), statistics.median(floors)
            print(f"{'median':>14} {r:>17.1f} {b:>13.1f} {r / b:>6.2f}", flush=True)


if __name__ == "__main__":
    main()
