"""A node that cannot start says why in one line on stderr, and one that fails after it joined
is not reported as a config error.

Every node command shares comms/runfile.py's start-up (node_parser, join); each runs here as
an OS process, the five nodes of a case at once. Bad input (a run file value, a missing flag, a
missing or unreadable credential or secret file, no --connect) exits 2 with one line naming the
flag; a router that is not there, or that refuses the credential, exits 1 with one line naming
the endpoint; an exception after joining exits 1 with its traceback. Every key of the run file
is checked in-process by tests/test_config_fuzz.py."""

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from swarmevo.comms import access
from swarmevo.comms.session import free_port, open_session

from swarmevo.config import Config
from tests.helpers import listening, wait_for

NODES = ("swarmevo.robot", "swarmevo.world", "swarmevo.comms.broker_node", "swarmevo.host_world",
         "swarmevo.analysis.live.recorder")

FAULT = """import runpy, sys
import swarmevo.comms.session
def fault(*args, **kwargs):
    raise ValueError("injected: the node's first step after joining")
swarmevo.comms.session.Mailbox = fault  # every node builds its Mailbox first, once it has joined
sys.argv[0] = {module!r}
runpy.run_module({module!r}, run_name="__main__", alter_sys=True)
"""
"""`python -c` code that runs node `module` as `python -m` does, with the first step after
joining raising ValueError (swarmevo.comms.session.Mailbox is imported by each node at start-up)."""


def command(module: str, where: Path, *argv: str, config: str | None = None,
            fault: bool = False) -> list[str]:
    """The command line of node `module` with the run file `config` (default: a valid one) in
    its own directory under `where`, run id "t" and `argv`; with `fault`, FAULT's."""
    home = where / module
    home.mkdir(exist_ok=True)
    path = home / "config.toml"
    path.write_text(Config().to_toml() if config is None else config)
    run = ["-c", FAULT.format(module=module)] if fault else ["-m", module]
    extra = ["--out", str(home / "out")] if module == "swarmevo.analysis.live.recorder" else []
    return [sys.executable, *run, "--config", str(path), "--run-id", "t", *extra, *argv]


def run_all(commands: list[list[str]]) -> list[tuple[int, str]]:
    """(exit status, stderr) of each command, all started at once."""
    procs = [subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for c in commands]
    try:
        return [(p.returncode, err) for p, err in ((p, p.communicate(timeout=60)[1]) for p in procs)]
    finally:
        for p in procs:
            p.kill()


def each_node(where: Path, *argv: str, config: str | None = None, fault: bool = False
              ) -> dict[str, tuple[int, str]]:
    """(exit status, stderr) of every node, run at once with the same arguments."""
    return dict(zip(NODES, run_all([command(m, where, *argv, config=config, fault=fault)
                                    for m in NODES]), strict=True))


def one_line(module: str, stderr: str, *words: str) -> str:
    """The one line of `stderr`, checked: no traceback, the node's name first, every word in it."""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, (module, stderr)
    assert lines[0].startswith(f"python -m {module}: "), (module, lines)
    for w in words:
        assert w in lines[0], (module, w, lines)
    return lines[0]


@pytest.fixture
def closed() -> str:
    """An endpoint where nothing listens."""
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def router(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """(endpoint, a client credential file whose password the router does not accept) of a
    router with user/password login."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    users = access.write_credentials(tmp_path / "users.txt", [access.new_credential("robots-0-0")])
    wrong = access.write_credentials(tmp_path / "wrong.txt",
                                     [access.Credential("robots-0-0", "not-the-password")])
    session = open_session("router", listen=[endpoint], users=users)
    try:
        wait_for(lambda: listening(endpoint), 10, "the router")
        yield endpoint, wrong
    finally:
        session.close()


@pytest.fixture
def open_router() -> Iterator[str]:
    """The endpoint of a router that admits anyone."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session("router", listen=[endpoint])
    try:
        wait_for(lambda: listening(endpoint), 10, "the router")
        yield endpoint
    finally:
        session.close()


# --- bad input: exit 2, one line naming the flag or key ------------------------------------

def test_a_bad_run_file_value_in_a_section_the_node_does_not_read_exits_2(tmp_path, closed):
    for module, (code, err) in each_node(tmp_path, "--connect", closed,
                                         config='[run]\nselection = "nope"\n').items():
        assert code == 2, (module, err)
        one_line(module, err, "run.selection", "'nope'")


def test_a_missing_credential_file_exits_2_naming_the_flag(tmp_path, closed):
    missing = str(tmp_path / "missing.txt")
    for module, (code, err) in each_node(tmp_path, "--connect", closed,
                                         "--credentials", missing).items():
        assert code == 2, (module, err)
        one_line(module, err, f"--credentials: cannot read {missing}: No such file or directory")


def test_a_missing_secret_file_exits_2_naming_the_flag(tmp_path, closed):
    missing = str(tmp_path / "missing.json")
    for module, (code, err) in each_node(tmp_path, "--connect", closed,
                                         "--secret-file", missing).items():
        assert code == 2, (module, err)
        one_line(module, err, f"--secret-file: cannot read {missing}: No such file or directory")


def test_no_connect_exits_2_naming_the_flag(tmp_path):
    for module, (code, err) in each_node(tmp_path).items():
        assert code == 2, (module, err)
        line = one_line(module, err, "--connect: required", "e.g. tcp/127.0.0.1:7447")
        assert "None" not in line
        assert ("--listen" in line) == (module in ("swarmevo.world", "swarmevo.host_world")), line


def test_a_missing_or_unknown_flag_exits_2_in_one_line(tmp_path, closed):
    robot = command("swarmevo.robot", tmp_path, "--connect", closed)
    no_run_id = robot[:robot.index("--run-id")] + robot[robot.index("--run-id") + 2:]
    results = run_all([no_run_id, robot + ["--bogus"]])
    one_line("swarmevo.robot", results[0][1], "required", "--run-id")
    one_line("swarmevo.robot", results[1][1], "unrecognized arguments: --bogus")
    assert [code for code, _ in results] == [2, 2]


def test_unreadable_files_bad_endpoints_and_ids_exit_2(tmp_path, closed):
    garbage = tmp_path / "garbage"
    garbage.write_bytes(b"\xff not json, not ascii")
    empty = tmp_path / "z.json5"
    empty.write_text("{}")
    missing = str(tmp_path / "missing.json5")
    cases = [(["--connect", closed, "--secret-file", str(garbage)], ("--secret-file", str(garbage))),
             (["--connect", closed, "--credentials", str(garbage)],
              ("--credentials", str(garbage), "not ASCII")),
             (["--zenoh-config", str(empty)], ("--connect: required", str(empty))),
             (["--zenoh-config", missing], ("--zenoh-config", missing)),
             (["--connect", "nowhere"], ("--connect", "nowhere")),
             (["--connect", closed, "--ids", "99"], ("--ids", "run.robots")),
             (["--connect", closed, "--ids", "x"], ("--ids", "'x'"))]
    results = run_all([command("swarmevo.robot", tmp_path, *argv) for argv, _ in cases])
    for (argv, words), (code, err) in zip(cases, results, strict=True):
        assert code == 2, (argv, err)
        one_line("swarmevo.robot", err, *words)


# --- a peer that is not there or refuses: exit 1, one line naming the endpoint ------------

def test_an_unreachable_router_exits_1_naming_it(tmp_path, closed):
    for module, (code, err) in each_node(tmp_path, "--connect", closed).items():
        assert code == 1, (module, err)
        line = one_line(module, err, f"cannot reach the zenoh router at {closed}",
                        "nothing accepts a connection there")
        assert "refused" not in line


def test_a_refused_credential_exits_1_in_other_words(tmp_path, router):
    endpoint, wrong = router
    for module, (code, err) in each_node(tmp_path, "--connect", endpoint,
                                         "--credentials", str(wrong)).items():
        assert code == 1, (module, err)
        line = one_line(module, err, f"the zenoh router at {endpoint} refused the session",
                        f"did not accept the credential in {wrong} (--credentials)")
        assert "cannot reach" not in line


def test_no_credential_for_a_router_that_asks_for_one_and_a_port_in_use(tmp_path, router):
    endpoint, _ = router
    (code, err), (listen_code, listen_err) = run_all([
        command("swarmevo.robot", tmp_path, "--connect", endpoint),
        command("swarmevo.world", tmp_path, "--listen", endpoint)])
    assert code == 1, err
    one_line("swarmevo.robot", err, f"the zenoh router at {endpoint} refused the session",
             "asks for a credential (--credentials)")
    assert listen_code == 1, listen_err
    one_line("swarmevo.world", listen_err, f"cannot listen on {endpoint}")


# --- after joining: a failure, not a config error -------------------------------------------

def test_an_exception_after_joining_exits_1_with_its_traceback(tmp_path, open_router):
    for module, (code, err) in each_node(tmp_path, "--connect", open_router, fault=True).items():
        assert code == 1, (module, err)
        assert "Traceback (most recent call last)" in err, (module, err)
        last = err.strip().splitlines()[-1]
        assert last == "ValueError: injected: the node's first step after joining", (module, err)
        assert f"python -m {module}:" not in err, (module, err)
