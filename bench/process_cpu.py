"""Benchmark: where a distributed run's CPU goes, per process and per thread (not a test).

Runs `swarmevo run` (the main job's defaults unless told otherwise; --no-record is yours to
pass) and, every --poll-s seconds while it runs, reads utime + stime of every thread of every
process under it from /proc. Printed per process (its role from its module) and per thread
name (zenoh's runtimes are app-N, tx-N, rx-N...; "python3" is the Python main thread and any
thread Python started): CPU seconds, µs per tick of the run (its summary's ticks), and the
share of the run's wall time. The last poll before a process exits is what is counted, so up
to --poll-s of each process's CPU may be missing; start-up (imports, numba's cache) is included.

    python bench/process_cpu.py [--poll-s 0.1] [-- RUN ARGS...]
    python bench/process_cpu.py -- --steps 4000 --out /tmp/cpu-run
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from swarmevo.analysis.rundir import RunDirectory  # noqa: E402

CLK = os.sysconf("SC_CLK_TCK")


def _stat(path: str) -> tuple[int, int]:
    """(ppid, utime + stime in clock ticks) of /proc/<pid>[/task/<tid>]/stat."""
    with open(path) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[1]), int(fields[11]) + int(fields[12])


def _role(pid: int) -> str:
    try:
        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "?"
    words = [a.decode(errors="replace") for a in args if a]
    if "-m" in words:
        return words[words.index("-m") + 1].removeprefix("swarmevo.")
    return Path(words[1]).name if len(words) > 1 else (words[0] if words else "?")


def descendants(root: int) -> list[int]:
    children: dict[int, list[int]] = defaultdict(list)
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                children[_stat(f"/proc/{entry}/stat")[0]].append(int(entry))
            except OSError:
                pass
    found, todo = [], [root]
    while todo:
        p = todo.pop()
        found.append(p)
        todo.extend(children.get(p, ()))
    return found


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--poll-s", type=float, default=0.1)
    p.add_argument("run_args", nargs=argparse.REMAINDER,
                   help="after --: arguments for swarmevo run (default: the main job)")
    args = p.parse_args()
    run_args = [a for a in args.run_args if a != "--"]
    tmp = None
    if "--out" not in run_args:
        tmp = tempfile.mkdtemp(prefix="process-cpu-")
        run_args += ["--out", str(Path(tmp) / "run")]
    out = Path(run_args[run_args.index("--out") + 1])
    cmd = [sys.executable, "-m", "swarmevo", "run", *run_args]
    load0 = os.getloadavg()
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    cpu: dict[tuple[int, int], int] = {}
    names: dict[tuple[int, int], str] = {}
    roles: dict[int, str] = {}
    while proc.poll() is None:
        for pid in descendants(proc.pid):
            if roles.get(pid, "?") == "?":
                roles[pid] = _role(pid)
            try:
                tids = os.listdir(f"/proc/{pid}/task")
            except OSError:
                continue
            for tid in tids:
                try:
                    cpu[pid, int(tid)] = _stat(f"/proc/{pid}/task/{tid}/stat")[1]
                    names[pid, int(tid)] = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
                except OSError:
                    pass
        time.sleep(args.poll_s)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        print(f"swarmevo run exited {proc.returncode}", file=sys.stderr)
        return 1
    summary = RunDirectory(out).summary()
    ticks = summary["ticks"]
    by_proc: dict[tuple[str, int], dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for key, t in cpu.items():
        by_proc[roles[key[0]], key[0]][names[key]] += t / CLK
    print(f"{' '.join(cmd[2:])}: {ticks} ticks, run loop {summary['wall_s']:.1f} s "
          f"({summary['ticks_per_s']:.0f} ticks/s), whole command {wall:.1f} s; "
          f"cores {os.cpu_count()}, load {load0[0]:.2f} at start, {os.getloadavg()[0]:.2f} at end")
    print("\n| process | thread | CPU s | µs/tick | share of wall |\n|---|---|---|---|---|")
    total = 0.0
    for (role, pid), threads in sorted(by_proc.items(), key=lambda kv: -sum(kv[1].values())):
        s = sum(threads.values())
        total += s
        print(f"| {role} ({pid}) | all | {s:.2f} | {s / ticks * 1e6:.0f} | {s / wall:.2f} |")
        for thread, ts in sorted(threads.items(), key=lambda kv: -kv[1]):
            if ts >= 0.01:
                print(f"| | {thread} | {ts:.2f} | {ts / ticks * 1e6:.0f} | {ts / wall:.2f} |")
    print(f"| all | | {total:.2f} | {total / ticks * 1e6:.0f} | {total / wall:.2f} |")
    if tmp:
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
