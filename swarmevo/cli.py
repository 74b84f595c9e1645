"""The `swarmevo` command: run, experiment, analyze, view, check, images."""

import argparse
import shlex
import sys
import time
from pathlib import Path

from swarmevo.config import BROKER_HOSTS, CLOCKS, MODES, Config, ConfigError, RunConfig, resolve
from swarmevo.shared import selection, tasks

USAGE = """usage: swarmevo {run,experiment,analyze,view,check,images} ...

  run         one run (inline or distributed) writing a run directory
  experiment  a grid of runs (the study's, or your own axes)
  analyze     measures, statistics, figures and report.md over finished runs
  view        open a run's recording.rrd in the rerun viewer
  check       is a run directory complete and intact (records and recording)?
  images      make the images the docs ship (docs/img) from runs it makes, or --check them
"""


def run_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="swarmevo run", description="One run of the swarm.")
    p.add_argument("--mode", choices=MODES)
    p.add_argument("--task", metavar="NAME", help=f"run.task: {', '.join(tasks.TASKS)}, or one a "
                   "plugin registers")
    p.add_argument("--selection", metavar="NAME", help=f"run.selection: {', '.join(selection.names())}"
                   ", or one a plugin registers")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="import MODULE in every process of the run first, e.g. your own selection "
                        "method or task (run.plugins; repeatable)")
    p.add_argument("--robots", type=int, metavar="N")
    p.add_argument("--steps", type=int, metavar="N")
    p.add_argument("--seed", type=int, metavar="N")
    p.add_argument("--loss", type=float, metavar="P", help="packet loss probability (comms.loss)")
    p.add_argument("--config", type=Path, metavar="FILE.toml")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one config value (repeatable; applied after --config)")
    p.add_argument("--out", type=Path, metavar="DIR", help="run directory (default: runs/<time>-...)")
    p.add_argument("--force", action="store_true", help="reuse a non-empty --out directory")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--no-record", action="store_true", help="no rerun recording (run.record)")
    p.add_argument("--record-every", type=int, metavar="N",
                   help=f"record one tick in N (run.record_every, default {RunConfig.record_every})")
    p.add_argument("--record-rays", action="store_true", help="also record sensor rays")
    p.add_argument("--record-live", action="store_true",
                   help="also stream to a rerun viewer that is already running")
    p.add_argument("--clock", choices=CLOCKS)
    p.add_argument("--tick-hz", type=float, metavar="H", help="realtime clock rate")
    p.add_argument("--deadline-s", type=float, metavar="S", help="lockstep deadline per tick")
    p.add_argument("--robots-per-process", type=int, metavar="K")
    p.add_argument("--broker-in", choices=BROKER_HOSTS)
    p.add_argument("--restart-robots", action="store_true",
                   help="start a robot process again when it dies, and admit a robot that comes "
                        "back after a loss, each as a new life (incarnation); without it such a "
                        "robot is refused")
    p.add_argument("--zenoh-config", type=Path, metavar="FILE.json5",
                   help="a zenoh config file every session starts from (TLS, buffers); the "
                        "launcher still sets mode, endpoints, credentials and access control")
    p.add_argument("--listen", metavar="ENDPOINT",
                   help="where the run's router listens (default tcp/127.0.0.1:<a free port>), "
                        "e.g. tls/0.0.0.0:7447 for robots on other hosts")
    p.add_argument("--external-robots", metavar="IDS",
                   help="robot processes you start yourself, e.g. 3,6-7 (each item one process): "
                        "their command lines (endpoint, run id, credential file) are printed and "
                        "written to logs/external.txt; the world waits for them as for any robot")
    return p


SHORTHANDS = {"mode": "run.mode", "task": "run.task", "selection": "run.selection",
              "robots": "run.robots", "steps": "run.steps", "seed": "run.seed",
              "loss": "comms.loss", "record_every": "run.record_every", "clock": "run.clock",
              "tick_hz": "run.tick_hz", "deadline_s": "run.deadline_s",
              "robots_per_process": "run.robots_per_process", "broker_in": "run.broker_in"}
SWITCHES = {"no_record": ("run.record", False), "record_rays": ("run.record_rays", True),
            "record_live": ("run.record_live", True),
            "restart_robots": ("run.restart_robots", True)}


def cmd_run(argv: list[str]) -> int:
    args = run_parser().parse_args(argv)
    overrides = {key: getattr(args, flag) for flag, key in SHORTHANDS.items()
                 if getattr(args, flag) is not None}
    overrides.update({key: value for flag, (key, value) in SWITCHES.items()
                      if getattr(args, flag)})
    if args.plugin:
        overrides["run.plugins"] = ",".join(args.plugin)
    try:
        config = resolve(args.config, args.set, overrides)
    except ConfigError as e:
        print(f"swarmevo run: {e}", file=sys.stderr)
        return 2
    out = args.out or default_out(config)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not args.force)):
        print(f"swarmevo run: --out {out} exists and is not empty; allowed: a new or empty "
              "directory (or pass --force)", file=sys.stderr)
        return 2
    if args.zenoh_config is not None and not args.zenoh_config.is_file():
        print(f"swarmevo run: --zenoh-config: no such file {args.zenoh_config}; allowed: a zenoh "
              "JSON5 config file", file=sys.stderr)
        return 2
    from swarmevo.runner import RunFailed, run

    external = []
    if args.external_robots is not None:
        try:
            if config.run.mode != "distributed":
                raise ValueError("--external-robots: allowed with run.mode = distributed only")
            from swarmevo.launcher import external_groups

            external = external_groups(args.external_robots, config.run.robots)
        except ValueError as e:
            print(f"swarmevo run: {e}", file=sys.stderr)
            return 2
    if args.listen is not None and not _endpoint(args.listen):
        print(f"swarmevo run: --listen {args.listen!r}: allowed: a zenoh endpoint "
              "PROTOCOL/HOST:PORT, e.g. tcp/127.0.0.1:7447", file=sys.stderr)
        return 2
    try:
        summary = run(config, out, progress=None if not args.quiet else False,
                      zenoh_config=args.zenoh_config, external=external, listen=args.listen)
    except RunFailed as e:
        print(f"swarmevo run: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"swarmevo run: interrupted; partial records in {out}", file=sys.stderr)
        return 130
    fs = summary.get("swarm_fitness") or []
    last = f"{fs[-1]:.6g}" if fs else "n/a"
    print(f"{out}: {summary['ticks']} ticks in {summary['wall_s']:.2f} s "
          f"({summary['ticks_per_s']:,.0f} ticks/s), {summary['generations_complete']} "
          f"generations complete, last F_s {last}")
    if len(fs) > 1:
        print(f"F_s per generation: {sparkline(fs)}  ({fs[0]:.6g} -> {fs[-1]:.6g})")
    from swarmevo.analysis.rundir import RunDirectory

    if RunDirectory(out).recording_file.exists():
        print(f"open the recording: swarmevo view {shlex.quote(str(out))}")
    return 0 if summary["ok"] else 1


SPARKS = "▁▂▃▄▅▆▇█"


def sparkline(values: list[float]) -> str:
    """One block character per value, its height the value's place between 0 and the largest
    (F_s is a mean count: 0 is its floor, so the line shows how far it has risen)."""
    top = max(max(values), 0.0)
    if top <= 0:
        return SPARKS[0] * len(values)
    return "".join(SPARKS[min(len(SPARKS) - 1, int(max(v, 0.0) / top * (len(SPARKS) - 1) + 0.5))]
                   for v in values)


def default_out(config: Config) -> Path:
    """The run directory `swarmevo run` writes when --out is not given:
    runs/<time>-<task>-<selection>-seed<seed> (relative to the working directory)."""
    return Path("runs") / (f"{time.strftime('%Y%m%d-%H%M%S')}-{config.run.task}-"
                           f"{config.run.selection}-seed{config.run.seed}")


def cmd_check(argv: list[str]) -> int:
    """`swarmevo check RUN_DIR`: one line per item of the run directory (OK, or what is wrong), then the
    verdict. Exit 0 when complete, 1 when incomplete or damaged, 2 when RUN_DIR is no directory."""
    p = argparse.ArgumentParser(prog="swarmevo check",
                                description="Check that a run directory is complete and intact: "
                                            "its records and its recording.")
    p.add_argument("run_dir", type=Path, help="a run directory")
    args = p.parse_args(argv)
    if not args.run_dir.is_dir():
        print(f"swarmevo check: no run directory {args.run_dir}", file=sys.stderr)
        return 2
    from swarmevo.analysis.offline.check import check_run, complete
    from swarmevo.view import find_rerun

    findings = check_run(args.run_dir, find_rerun())
    for finding in findings:
        print(finding.line())
    problems = sum(f.problem is not None for f in findings)
    print(f"{args.run_dir}: complete" if complete(findings) else
          f"{args.run_dir}: incomplete or damaged ({problems} of {len(findings)} items)")
    return 0 if complete(findings) else 1


def _endpoint(text: str) -> bool:
    proto, sep, address = text.partition("/")
    host, colon, port = address.rpartition(":")
    return bool(proto.isalpha() and sep and host and colon and port.split("#")[0].isdigit())


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE, end="")
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command == "run":
        return cmd_run(rest)
    if command == "experiment":
        from swarmevo.experiment import main as experiment

        return experiment(rest)
    if command == "analyze":
        from swarmevo.analysis.offline.report import main as analyze

        return analyze(rest)
    if command == "view":
        from swarmevo.view import main as view

        return view(rest)
    if command == "check":
        return cmd_check(rest)
    if command == "images":
        from swarmevo.images import main as images

        return images(rest)
    print(f"swarmevo: unknown command {command!r}\n{USAGE}", end="", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
