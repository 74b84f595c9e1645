"""Soak: a long lockstep run of 50 robots; prints ticks/s over time and every process's RSS at
the start and the end (after a warm-up), then stops the run with Ctrl-C (SIGINT).

    python bench/soak.py [--minutes 30] [--robots 50] [--per-process 1] [--every 60]
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from swarmevo.analysis.rundir import RunDirectory
from swarmevo.comms.session import open_session
from swarmevo.shared import protocol as P


def processes(tag: str) -> dict[int, str]:
    found = {}
    for e in os.listdir("/proc"):
        if not e.isdigit():
            continue
        try:
            cmd = open(f"/proc/{e}/cmdline", "rb").read().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if tag in cmd and "bench/soak.py" not in cmd:
            name = cmd.split(" -m ")[1].split()[0] if " -m " in cmd else "launcher"
            if "--ids" in cmd:
                name += " " + cmd.split("--ids ")[1].split()[0]
            found[int(e)] = name
    return found


def rss_mb(pid: int) -> float:
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--robots", type=int, default=50)
    p.add_argument("--per-process", type=int, default=1)
    p.add_argument("--every", type=float, default=60.0, help="seconds between rate samples")
    p.add_argument("--warmup", type=float, default=20.0, help="seconds before the first sample")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "soak"
        launcher = subprocess.Popen(
            [sys.executable, "-m", "swarmevo", "run", "--out", str(out), "--quiet", "--no-record",
             "--robots", str(a.robots), "--robots-per-process", str(a.per_process),
             "--steps", str(2**32 - 2)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        commands = RunDirectory(out).commands_file
        while not commands.exists() or commands.read_text().count("\n") < 2:
            time.sleep(0.2)
        first = commands.read_text().split()
        run_id = first[first.index("--run-id") + 1]
        endpoint = first[first.index("--listen") + 1] if "--listen" in first else \
            first[first.index("--connect") + 1]
        session = open_session("client", [endpoint])
        latest: dict = {}
        lock = threading.Lock()

        def on_progress(sample) -> None:
            with lock:
                latest.update(P.decode_json(sample.payload.to_bytes(), P.Kind.PROGRESS)[1])

        session.declare_subscriber(P.KeyExprs(run_id).progress, on_progress)
        while not latest:
            time.sleep(0.2)
        time.sleep(a.warmup)
        start_rss = {pid: (name, rss_mb(pid)) for pid, name in processes(str(out)).items()}
        t0 = time.monotonic()
        with lock:
            last_tick, last_t = latest["tick"], time.monotonic()
        print(f"{'minute':>7} {'ticks':>10} {'ticks/s':>9}", flush=True)
        rates = []
        while time.monotonic() - t0 < a.minutes * 60:
            time.sleep(a.every)
            with lock:
                tick, now = latest["tick"], time.monotonic()
            rates.append((tick - last_tick) / (now - last_t))
            print(f"{(now - t0) / 60:>7.1f} {tick:>10} {rates[-1]:>9.1f}", flush=True)
            last_tick, last_t = tick, now
        end_rss = {pid: rss_mb(pid) for pid in start_rss}
        launcher.send_signal(signal.SIGINT)
        launcher.wait(60)
        session.close()
    print(f"\nticks/s first {rates[0]:.1f}, last {rates[-1]:.1f}, change "
          f"{100 * (rates[-1] / rates[0] - 1):+.1f} %")
    print(f"{'process':<28} {'RSS start MB':>12} {'RSS end MB':>11} {'growth':>7}")
    worst = 0.0
    for pid, (name, before) in sorted(start_rss.items(), key=lambda kv: kv[1][0]):
        after = end_rss[pid]
        growth = 100 * (after / before - 1)
        worst = max(worst, growth)
        print(f"{name:<28} {before:>12.1f} {after:>11.1f} {growth:>+6.1f}%")
    print(f"largest RSS growth: {worst:+.1f} %")


if __name__ == "__main__":
    main()
