"""Benchmark: an interleaved A/B of one command at two git refs (not a test).

Each ref's tree is exported (git archive) into a temporary directory and the command runs with
PYTHONPATH set to that tree, so both sides use this venv and differ only in the project's code.
The runs alternate A B, B A, A B, ... (ABBA: drift of the machine's load hits both sides alike),
each pinned to one core (--cpu), after one untimed warm-up run per side (numba's on-disk cache
filled, the files read once). Per pair: the wall time of each side and the ratio A / B (above 1:
B is faster); then the median, mean and range of the ratios, the same for CPU time (user +
system: on a shared machine less disturbed by other work than wall time), the in-process loop
time when the run directory's summary.json has one (wall_s), and each side's peak RSS (the
largest resident set of the command's process tree, from wait4; for a distributed command, the
largest single process).

The command follows `--`; `swarmevo` as its first word is this venv's console script, and
`{out}` is replaced by a fresh run directory per run. With --same, the named files of the two
sides' first timed runs are compared byte for byte. With --keep DIR the trees stay in DIR and a
later call reuses them, numba caches included.

    python bench/ab.py 0d8332a speed --pairs 4 --same generations.csv,pools.csv -- \\
        swarmevo run --mode inline --task navigation --steps 500000 --quiet --no-record --out {out}
    python bench/ab.py main speed --cpu none -- swarmevo run --robots 50 --steps 2000 --quiet \\
        --no-record --out {out}

Start-up, the time from the launch to the end of the first tick of an inline run, comes from
bench/first_tick.py, which runs the CLI in its own process and writes it into the run directory:

    python bench/ab.py 0d8332a speed --pairs 10 -- python bench/first_tick.py run --mode inline \
        --steps 1 --quiet --no-record --out {out}
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from swarmevo.analysis.rundir import RunDirectory

REPO = Path(__file__).resolve().parent.parent


def export(ref: str, into: Path) -> Path:
    """The tree of `ref` (a commit, branch or tag of this repository) written under `into`; a
    tree exported there before from the same commit is reused (with its numba cache)."""
    commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", f"{ref}^{{commit}}"],
                            check=True, capture_output=True, text=True).stdout.strip()
    tree = into / ref.replace("/", "_")
    stamp = tree / ".ab-commit"
    if stamp.is_file() and stamp.read_text() == commit:
        return tree
    shutil.rmtree(tree, ignore_errors=True)
    tree.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(REPO), "archive", commit], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    stamp.write_text(commit)
    return tree


def command(argv: list[str], out: Path) -> list[str]:
    """argv with `swarmevo` resolved to this venv's script, `python` to this interpreter, a
    bench/ script of this checkout to its path, and {out} filled in."""
    words = [w.replace("{out}", str(out)) for w in argv]
    if words and words[0] == "swarmevo":
        words[0] = str(Path(sys.executable).with_name("swarmevo"))
    elif words and words[0] == "python":
        words[0] = sys.executable
        if len(words) > 1 and words[1].startswith("bench/"):
            words[1] = str(REPO / words[1])
    return words


def run_once(tree: Path, argv: list[str], out: Path, cpu: str | None) -> dict:
    """One run of the command against `tree`: wall seconds, peak RSS (MiB), CPU seconds."""
    words = command(argv, out)
    if cpu is not None:
        words = ["taskset", "-c", cpu, *words]
    env = dict(os.environ, PYTHONPATH=str(tree), SWARMEVO_LAUNCH=repr(time.time()))
    start = time.perf_counter()
    proc = subprocess.Popen(words, env=env, cwd=tree, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(words)} exited {proc.returncode}:\n{err[-2000:]}")
    summary = RunDirectory(out).summary_file
    loop = json.loads(summary.read_text()).get("wall_s") if summary.is_file() else None
    first = out / "first_tick.json"
    first_tick = json.loads(first.read_text())["first_tick_end_s"] if first.is_file() else None
    return {"wall": wall, "rss_mib": usage.ru_maxrss / 1024, "cpu": usage.ru_utime + usage.ru_stime,
            "loop": loop, "first_tick": first_tick}


def same_files(a: Path, b: Path, names: list[str]) -> dict[str, bool]:
    return {n: (a / n).read_bytes() == (b / n).read_bytes() for n in names}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ref_a")
    parser.add_argument("ref_b")
    parser.add_argument("--pairs", type=int, default=4, help="timed A/B pairs (default 4)")
    parser.add_argument("--cpu", default="1", help="core to pin to (taskset -c), or 'none'")
    parser.add_argument("--warmup", type=int, default=1, help="untimed runs per side first")
    parser.add_argument("--warmup-args", default="", help="words added to the command for the "
                        "untimed runs, e.g. '--steps 2000' (a later flag wins in swarmevo run)")
    parser.add_argument("--same", default="", help="files of the run directory to compare, e.g. "
                        "generations.csv,pools.csv")
    parser.add_argument("--keep", type=Path, help="work here and keep it (default: a temp dir); "
                        "trees already exported there are reused")
    words = sys.argv[1:]
    cut = words.index("--") if "--" in words else len(words)
    args, argv = parser.parse_args(words[:cut]), words[cut + 1:]
    if not argv:
        parser.error("no command after --")
    cpu = None if args.cpu == "none" else args.cpu
    work = args.keep or Path(tempfile.mkdtemp(prefix="swarmevo-ab-"))
    work.mkdir(parents=True, exist_ok=True)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so the finally below runs
    try:
        trees = {"A": export(args.ref_a, work / "A"), "B": export(args.ref_b, work / "B")}
        runs = work / "runs"
        shutil.rmtree(runs, ignore_errors=True)
        warm = argv + args.warmup_args.split()
        for side, tree in trees.items():
            for k in range(args.warmup):
                run_once(tree, warm, runs / f"warm-{side}-{k}", cpu)
        results: dict[str, list[dict]] = {"A": [], "B": []}
        print(f"A = {args.ref_a}, B = {args.ref_b}: {' '.join(argv)}")
        print(f"{'pair':>4} {'order':>5} {'A s':>9} {'B s':>9} {'A/B':>7} {'A MiB':>7} {'B MiB':>7}")
        for p in range(args.pairs):
            order = ("A", "B") if p % 2 == 0 else ("B", "A")
            for side in order:
                results[side].append(run_once(trees[side], argv, runs / f"{side}-{p}", cpu))
            a, b = results["A"][-1], results["B"][-1]
            print(f"{p:>4} {''.join(order):>5} {a['wall']:>9.3f} {b['wall']:>9.3f} "
                  f"{a['wall'] / b['wall']:>7.3f} {a['rss_mib']:>7.1f} {b['rss_mib']:>7.1f}",
                  flush=True)
        ratios = [a["wall"] / b["wall"] for a, b in zip(results["A"], results["B"], strict=True)]
        print(f"A/B wall ratio over {len(ratios)} pairs: median {statistics.median(ratios):.3f}, "
              f"mean {statistics.fmean(ratios):.3f}, min {min(ratios):.3f}, max {max(ratios):.3f}")
        cpu = [a["cpu"] / b["cpu"] for a, b in zip(results["A"], results["B"], strict=True)]
        print(f"A/B CPU-time ratio (user + system, the process tree): median "
              f"{statistics.median(cpu):.3f}, mean {statistics.fmean(cpu):.3f}")
        for side in ("A", "B"):
            r = results[side]
            walls = [x["wall"] for x in r]
            loops = [x["loop"] for x in r if x["loop"] is not None]
            loop = f", loop median {statistics.median(loops):.3f} s" if loops else ""
            firsts = [x["first_tick"] for x in r if x["first_tick"] is not None]
            if firsts:
                loop += (f", first tick done at min {min(firsts):.3f} median "
                         f"{statistics.median(firsts):.3f} s")
            cpus = statistics.median(x["cpu"] for x in r)
            print(f"{side}: wall min {min(walls):.3f} median {statistics.median(walls):.3f} s{loop}"
                  f", CPU median {cpus:.3f} s"
                  f", peak RSS max {max(x['rss_mib'] for x in r):.1f} MiB")
        if args.same:
            names = args.same.split(",")
            same = same_files(runs / "A-0", runs / "B-0", names)
            print("byte-identical: " + ", ".join(f"{n} {'yes' if ok else 'NO'}"
                                                  for n, ok in same.items()))
            if not all(same.values()):
                return 1
        return 0
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
