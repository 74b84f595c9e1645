"""CPU used by ``swarmevo view RUN --web`` with no browser connected, beside rerun's own
``rerun RUN/recording.rrd --web-viewer`` (which ``swarmevo view`` used to run).

    python bench/viewer_idle.py [RUN_DIR] [--seconds 10]

Without RUN_DIR a small inline run is recorded first. CPU is the user + system time of the process
and all its descendants (from /proc, Linux only) over the measuring window, after a settling second.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swarmevo.comms.session import free_port  # noqa: E402

import swarmevo  # noqa: E402
from swarmevo import view  # noqa: E402

SMALL_RUN = {"run.robots": 20, "run.steps": 3000, "run.seed": 3}
"""The run recorded when no RUN_DIR is given (inline, the rest the defaults): small, so quick."""

TICK_S = os.sysconf("SC_CLK_TCK")


def tree(pid: int) -> list[int]:
    """``pid`` and its descendants."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, []))
    return out


def cpu_seconds(pids: list[int]) -> float:
    total = 0.0
    for p in pids:
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / TICK_S
    return total


def idle_share(cmd: list[str], seconds: float, ready: str | None) -> float:
    """Share of one core used by ``cmd``'s process tree over ``seconds``, once it printed ``ready``
    (or after 3 s)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env={**os.environ, "BROWSER": "true"})
    try:
        if ready:
            while ready not in (proc.stdout.readline() or ready):
                pass
        time.sleep(3.0 if not ready else 1.0)
        pids = tree(proc.pid)
        before = cpu_seconds(pids)
        time.sleep(seconds)
        return (cpu_seconds(pids) - before) / seconds
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path, nargs="?")
    p.add_argument("--seconds", type=float, default=10.0)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run = a.run_dir or swarmevo.run(out=Path(tmp) / "run", overrides=SMALL_RUN).directory
        ours = idle_share([sys.executable, "-m", "swarmevo", "view", str(run), "--web", "--no-browser",
                           "--port", str(free_port()), "--data-port", str(free_port())], a.seconds,
                          ready="swarmevo view:")
        theirs = idle_share([str(view.find_rerun()), str(run / view.RECORDING), "--web-viewer", "--bind",
                             "127.0.0.1", "--web-viewer-port", str(free_port()), "--port", str(free_port())],
                            a.seconds, ready=None)
    print(f"idle, no browser, over {a.seconds:.0f} s: swarmevo view --web {100 * ours:.1f} % of a core; "
          f"rerun FILE --web-viewer {100 * theirs:.1f} %")


if __name__ == "__main__":
    main()
