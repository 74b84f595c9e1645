"""The distributed launcher: a loopback zenoh router, then the world (with or without the
broker), the robot processes and the recorder, each in its own process group; supervises them
and stops them all on completion, Ctrl-C, SIGTERM or a failed component."""

import os
import secrets
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarmevo.analysis.rundir import RunDirectory, account_failure, write_text_atomic
from swarmevo.comms import access, auth
from swarmevo.comms.session import free_port, open_session
from swarmevo.config import Config
from swarmevo.progress import Progress
from swarmevo.runner import RunFailed
from swarmevo.shared import faults
from swarmevo.shared import protocol as P
from swarmevo.shared.runconfig import RunConfig

STOP_GRACE_S = 3.0
RECORDER_GRACE_S = 30.0


@dataclass
class Child:
    role: str
    name: str
    proc: subprocess.Popen
    log: Path
    returncode: int | None = None


@dataclass
class Launch:
    """The processes of one distributed run, and the credentials of its nodes."""

    config: Config
    run_dir: RunDirectory
    run_id: str = field(default_factory=lambda: secrets.token_hex(6))
    zenoh_config: Path | None = None
    endpoint: str = ""
    secrets_dir: Path | None = None
    run_secret: bytes = field(default_factory=auth.new_secret)
    children: list[Child] = field(default_factory=list)
    restarts: dict[str, int] = field(default_factory=dict)
    credentials: dict[str, access.Credential] = field(default_factory=dict)
    external: list[tuple[int, int]] = field(default_factory=list)

    @property
    def users_file(self) -> Path:
        """The router's credential file: every node's user:password (comms/access.py)."""
        return self.secrets_dir / "users.txt"

    def admit(self, users: list[str]) -> None:
        """Make a credential for each of `users` (world, broker, recorder, launcher,
        robots-<a>-<b>), each in its own 0600 file, and the router's file of them all."""
        for user in users:
            c = self.credentials[user] = access.new_credential(user)
            access.write_credentials(self.credential_file(user), [c])
        access.write_credentials(self.users_file, self.credentials.values())

    def credential_file(self, user: str) -> Path:
        return self.secrets_dir / f"{user}.txt"

    def command(self, role: str, module: str, endpoint: str, *extra: str,
                listen: bool = False) -> list[str]:
        """The command line of one node; `listen`: it is the run's router, at `endpoint`."""
        cmd = [sys.executable, "-m", module, "--config", str(self.run_dir.config_file),
               "--run-id", self.run_id, "--listen" if listen else "--connect", endpoint, *extra]
        if self.zenoh_config:
            cmd += ["--zenoh-config", str(self.zenoh_config)]
        if self.config.run.authenticate:
            user = role if role != "robot" else access.robots_user(*_ids(extra))
            cmd += ["--credentials", str(self.users_file if listen else self.credential_file(user))]
        if self.config.run.message_tags:
            cmd += ["--secret-file", str(self.secret_file(role, extra))]
        return cmd

    def spawn(self, role: str, name: str, module: str, endpoint: str, *extra: str,
              listen: bool = False) -> Child:
        log = self.run_dir.log_file(name)
        cmd = self.command(role, module, endpoint, *extra, listen=listen)
        with open(self.run_dir.commands_file, "a", encoding="utf-8") as f:
            f.write(shlex.join(cmd) + "\n")
        with open(log, "wb") as f:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=f, stderr=subprocess.STDOUT,
                                    start_new_session=True)
        child = Child(role, name, proc, log)
        self.children.append(child)
        return child

    def secret_file(self, role: str, extra: tuple[str, ...]) -> Path:
        """The run secret for world, broker and recorder; a robot process gets its own keys."""
        if role != "robot":
            path = self.secrets_dir / "run.json"
            if not path.exists():
                auth.write_secret_file(path, run_secret=self.run_secret)
            return path
        first, last = _ids(extra)
        return auth.write_secret_file(
            self.secrets_dir / f"robots-{first}-{last}.json",
            robots={i: auth.robot_key(self.run_secret, i) for i in range(first, last + 1)})

    def poll(self) -> None:
        for c in self.children:
            if c.returncode is None:
                c.returncode = c.proc.poll()

    def running(self, role: str | None = None) -> list[Child]:
        return [c for c in self.children if c.returncode is None and role in (None, c.role)]

    def stop(self) -> None:
        """SIGTERM every process group still there, SIGKILL what is left after a grace period."""
        for sig, wait in ((signal.SIGTERM, STOP_GRACE_S), (signal.SIGKILL, STOP_GRACE_S)):
            alive = [c for c in self.children if c.proc.poll() is None]
            for c in alive:
                try:
                    os.killpg(c.proc.pid, sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + wait
            for c in alive:
                try:
                    c.proc.wait(max(0.0, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for c in self.children:
            try:  # stragglers of a group whose leader already exited
                os.killpg(c.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        self.poll()


def robots_per_process(run: RunConfig, cores: int | None = None) -> int:
    """run.robots_per_process, or for 0, from the cores this process may use: the robots split
    evenly over one robot process per core; 1 under a crash schedule (shared/faults.py)."""
    if run.robots_per_process:
        return run.robots_per_process
    if run.crash_rate > 0:
        return 1
    cores = cores or len(os.sched_getaffinity(0))
    return -(-run.robots // max(1, cores))


def robot_groups(n: int, per_process: int, external: list[tuple[int, int]] = ()
                 ) -> list[tuple[int, int]]:
    """The (first, last) robots of each robot process the launcher starts: `per_process`
    consecutive robots each, split where an external robot (started by someone else) is."""
    outside = {i for a, b in external for i in range(a, b + 1)}
    groups = []
    for a in range(0, n, per_process):
        run: list[int] = []
        for i in range(a, min(a + per_process, n)):
            if i in outside:
                if run:
                    groups.append((run[0], run[-1]))
                run = []
            else:
                run.append(i)
        if run:
            groups.append((run[0], run[-1]))
    return groups


def external_groups(text: str, n: int) -> list[tuple[int, int]]:
    """'3,6-7' -> [(3, 3), (6, 7)]: each item one robot process started from outside.
    ValueError naming what is allowed otherwise."""
    allowed = f"allowed: ids or ranges a-b within 0..{n - 1}, comma-separated, not overlapping"
    groups: list[tuple[int, int]] = []
    for part in text.split(","):
        a, sep, b = part.strip().partition("-")
        if not a.isdigit() or (sep and not b.isdigit()):
            raise ValueError(f"--external-robots {text!r}: {allowed}")
        first, last = int(a), int(b) if sep else int(a)
        if not first <= last < n or any(first <= y and x <= last for x, y in groups):
            raise ValueError(f"--external-robots {text!r}: {allowed}")
        groups.append((first, last))
    return sorted(groups)


def run_distributed(config: Config, out: Path, progress: bool | None = None,
                    zenoh_config: Path | None = None, external: list[tuple[int, int]] = (),
                    listen: str | None = None) -> dict[str, Any]:
    """Run `config` as separate processes and collect the run directory. The run's router
    listens at `listen` (default: a free port on 127.0.0.1). `external`: the (first, last)
    robots of robot processes the launcher does not start; it prints what each needs (and
    writes it to logs/external.txt) and the world waits for them as for any robot."""
    out = Path(out)
    run_dir = RunDirectory(out)
    run_dir.start(config)
    run_dir.logs_dir.mkdir(exist_ok=True)
    run = config.run
    secure = run.authenticate or run.message_tags
    launch = Launch(config, run_dir, zenoh_config=zenoh_config, secrets_dir=Path(
        tempfile.mkdtemp(prefix="swarmevo-keys-")) if secure else None, external=list(external))
    endpoint = launch.endpoint = listen or f"tcp/127.0.0.1:{free_port()}"
    keys = P.KeyExprs(launch.run_id)
    groups = robot_groups(run.robots, robots_per_process(run), external)
    if run.authenticate:
        launch.admit(["recorder", "launcher" if run.router_in == "world" else "world"]
                     + (["broker"] if run.broker_in == "separate" else [])
                     + [access.robots_user(a, b) for a, b in sorted([*groups, *external])])
    latest: dict[str, Any] = {}

    def on_progress(sample) -> None:
        try:
            body = P.decode_progress(sample.payload.to_bytes())[1]
        except P.MalformedMessage:
            return
        latest.update(tick=body["tick"], alive=body["alive"])

    previous_term = None
    if threading.current_thread() is threading.main_thread():
        previous_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    bar = Progress(run.steps, "distributed", progress)
    start = time.perf_counter()
    failure: str | None = None
    session = None
    world_module = "swarmevo.world" if run.broker_in == "separate" else "swarmevo.host_world"
    try:
        if run.router_in == "world":
            world = launch.spawn("world", "world", world_module, endpoint, listen=True)
            _wait_listening(endpoint, world)
            session = open_session("client", [endpoint], config_file=zenoh_config,
                                   **_launcher_security(launch))
        else:
            session = open_session("router", listen=[endpoint], config_file=zenoh_config,
                                   **_launcher_security(launch))
        session.declare_subscriber(keys.progress, on_progress)
        launch.spawn("recorder", "recorder", "swarmevo.analysis.live.recorder", endpoint, "--out", str(out))
        if run.broker_in == "separate":
            launch.spawn("broker", "broker", "swarmevo.comms.broker_node", endpoint)
        for a, b in groups:
            launch.spawn("robot", f"robots-{a}-{b}", "swarmevo.robot", endpoint, "--ids", f"{a}-{b}")
        if run.router_in != "world":
            launch.spawn("world", "world", world_module, endpoint)
        _announce_external(launch, external)
        failure = _supervise(launch, bar, latest)
    except KeyboardInterrupt:
        failure = "interrupted"
        raise
    finally:
        bar.close()
        launch.stop()
        if session is not None:
            session.close()
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)
        if launch.secrets_dir is not None:
            shutil.rmtree(launch.secrets_dir, ignore_errors=True)
        summary = _finish_summary(launch, failure, time.perf_counter() - start)
    if not summary["ok"]:
        raise RunFailed(f"distributed run failed: {summary['failure']} (logs in {run_dir.logs_dir})")
    return summary


def _launcher_security(launch: Launch) -> dict[str, Any]:
    """open_session's security arguments for the launcher's own session: its credential, or,
    as the run's router, every node's and their access control."""
    run = launch.config.run
    if not run.authenticate:
        return {}
    if run.router_in == "world":
        return {"credential": launch.credentials["launcher"]}
    return {"users": launch.users_file, "access_control": access.access_control(
        P.KeyExprs(launch.run_id), launch.credentials.values(), run.robots,
        broker_in_world=run.broker_in == "world", record=run.record)}


def _announce_external(launch: Launch, external: list[tuple[int, int]]) -> None:
    """Print, and write to logs/external.txt, the command line of each external robot process:
    endpoint, run id and credential file included."""
    if not external:
        return
    lines = [shlex.join(launch.command("robot", "swarmevo.robot", launch.endpoint, "--ids", f"{a}-{b}"))
             for a, b in external]
    write_text_atomic(launch.run_dir.external_file, "".join(ln + "\n" for ln in lines))
    print(f"external robots: start each of these (also in {launch.run_dir.external_file}):",
          *lines, sep="\n", flush=True)


def _wait_listening(endpoint: str, world: Child, timeout: float = 60.0) -> None:
    """Until the world's router accepts TCP connections (or the world dies)."""
    host, port = endpoint.split("/", 1)[1].split("#", 1)[0].rsplit(":", 1)
    host = host.strip("[]")
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if world.proc.poll() is not None:
            raise RunFailed(f"the world exited with status {world.proc.returncode} at start-up")
        try:
            with socket.create_connection((host, int(port)), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise RunFailed(f"the world's router did not listen on {endpoint} within {timeout} s")


def _ids(extra: tuple[str, ...]) -> tuple[int, int]:
    """(first, last) of a robot node's --ids a-b."""
    first, last = extra[extra.index("--ids") + 1].split("-")
    return int(first), int(last)


def _has_life(run: RunConfig, group: str, incarnation: int) -> bool:
    """Whether robot group `group` (robots-a-b) has a life `incarnation` to restart into: always
    with run.restart_robots alone; under a crash schedule, if the schedule has one."""
    if run.crash_rate <= 0:
        return True
    first = int(group.removeprefix("robots-").split("-")[0])
    return incarnation < len(faults.lives(run, first))


def _raise_interrupt(*_: Any) -> None:
    raise KeyboardInterrupt


def _supervise(launch: Launch, bar: Progress, latest: dict) -> str | None:
    """Wait for the world and the recorder to finish; the reason the run failed, or None.

    A robot process that dies is reported, not fatal (the world skips it). A separate broker
    that dies is started again (robots evolve alone meanwhile). A recorder that dies does not
    stop the run either, but leaves it incomplete."""
    recorder_deadline: float | None = None
    handled: set[int] = set()
    while True:
        launch.poll()
        world = next(c for c in launch.children if c.role == "world")
        for c in list(launch.children):
            if c.returncode in (None, 0) or id(c) in handled:
                continue
            handled.add(id(c))
            if c.role == "broker" and world.returncode is None:
                n = launch.restarts["broker"] = launch.restarts.get("broker", 0) + 1
                launch.spawn("broker", f"broker-restart-{n}", "swarmevo.comms.broker_node", launch.endpoint)
            elif c.role == "robot" and world.returncode is None and launch.config.run.lives:
                group = c.name.split("#")[0]
                n = launch.restarts.get(group, 0) + 1
                if not _has_life(launch.config.run, group, n):
                    continue
                launch.restarts[group] = n
                launch.spawn("robot", f"{group}#{n}", "swarmevo.robot", launch.endpoint,
                             "--ids", group.removeprefix("robots-"), "--incarnation", str(n))
            elif c.role in ("world", "broker"):
                return f"{c.name} exited with status {c.returncode}"
        recorder = next(c for c in launch.children if c.role == "recorder")
        if world.returncode == 0:
            if recorder.returncode not in (None, 0):
                return f"the recorder exited with status {recorder.returncode}: records incomplete"
            if recorder_deadline is None:
                recorder_deadline = time.monotonic() + RECORDER_GRACE_S
            if recorder.returncode == 0:
                return None
            if time.monotonic() > recorder_deadline:
                return "the recorder did not finish"
        if latest:
            bar.update(int(latest.get("tick", 0)), f"robots alive {latest.get('alive', '?')}")
        time.sleep(0.1)


def _finish_summary(launch: Launch, failure: str | None, wall: float) -> dict[str, Any]:
    """The recorder's account of the run (records.json) with the launcher's view added, written
    last as summary.json, or as failure.json if the run failed (records or account incomplete),
    by RunDirectory.finish, as every run's outcome is written."""
    summary = launch.run_dir.records() or {"mode": "distributed", "records_complete": False}
    roles: dict[str, int] = {}
    for c in launch.children:
        roles[c.role] = roles.get(c.role, 0) + 1
    summary["processes"] = roles
    summary["broker_in"] = launch.config.run.broker_in
    summary["robots_per_process"] = robots_per_process(launch.config.run)
    summary["launcher_wall_s"] = wall
    summary["restarts"] = launch.restarts
    summary["external_robots"] = [f"{a}-{b}" for a, b in launch.external]
    summary["exit_codes"] = {c.name: c.returncode for c in launch.children
                             if c.returncode not in (0, None)}
    if failure is None and not summary.get("records_complete"):
        failure = "the records are incomplete"
    if failure is None:
        failure = account_failure(summary)
    return launch.run_dir.finish(launch.config.run, summary, failure)
