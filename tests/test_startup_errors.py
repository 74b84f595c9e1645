"""A node that cannot start says why in one line on stderr: exit 2 for bad input (run file,
flags, credential and secret files), exit 1 for a router it cannot reach or that refuses it.
Each node module runs as a subprocess; validation happens before joining, so most cases need no
router."""

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from comms import access
from comms.session import free_port, open_session
from swarmevo.config import Config

NODES = ("robot", "world", "comms.broker_node", "swarmevo.host_world", "analysis.live.recorder")


def run_node(module: str, tmp_path: Path, *argv: str, config: str | None = None
             ) -> tuple[int, list[str]]:
    """(exit code, stderr lines) of `python -m module` with the run file `config` (default: a
    valid one) and argv."""
    path = tmp_path / "config.toml"
    path.write_text(Config().to_toml() if config is None else config)
    cmd = [sys.executable, "-m", module, "--config", str(path), "--run-id", "t", *argv]
    if module == "analysis.live.recorder":
        cmd += ["--out", str(tmp_path / "out")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    return done.returncode, done.stderr.strip().splitlines()


def one_line(module: str, lines: list[str], *words: str) -> str:
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"python -m {module}: "), lines
    for w in words:
        assert w in lines[0], (w, lines)
    return lines[0]


@pytest.fixture
def closed() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def router(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """(endpoint, a client credential file with a password the router does not accept) of a
    router with user/password login."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    users = access.write_credentials(tmp_path / "users.txt", [access.new_credential("robots-0-0")])
    wrong = access.write_credentials(tmp_path / "wrong.txt",
                                     [access.Credential("robots-0-0", "not-the-password")])
    session = open_session("router", listen=[endpoint], users=users)
    try:
        yield endpoint, wrong
    finally:
        session.close()


@pytest.mark.parametrize("module", NODES)
def test_bad_run_file_values_in_any_section_exit_2_before_joining(module, tmp_path, closed):
    for text, key in (("[robot]\nbogus = 1\n", "robot.bogus"),
                      ("[world]\nbogus = 1\n", "world.bogus"),
                      ('[run]\nselection = "nope"\n', "run.selection"),
                      ("[comms]\nbogus = 1\n", "comms.bogus")):
        code, lines = run_node(module, tmp_path, "--connect", closed, config=text)
        assert code == 2, (key, lines)
        one_line(module, lines, key)


@pytest.mark.parametrize("module", NODES)
def test_missing_files_and_endpoint_exit_2_naming_the_flag(module, tmp_path, closed):
    missing = str(tmp_path / "missing")
    code, lines = run_node(module, tmp_path, "--connect", closed, "--secret-file", missing)
    assert code == 2
    one_line(module, lines, "--secret-file", missing)
    garbage = tmp_path / "garbage"
    garbage.write_text("not json")
    code, lines = run_node(module, tmp_path, "--connect", closed, "--secret-file", str(garbage))
    assert code == 2
    one_line(module, lines, "--secret-file", str(garbage))
    code, lines = run_node(module, tmp_path, "--connect", closed, "--credentials", missing)
    assert code == 2
    one_line(module, lines, "--credentials", missing)
    code, lines = run_node(module, tmp_path)
    assert code == 2
    assert "None" not in one_line(module, lines, "--connect: required")


def test_a_zenoh_config_without_endpoints_or_unreadable_exits_2(tmp_path):
    empty = tmp_path / "z.json5"
    empty.write_text("{}")
    code, lines = run_node("robot", tmp_path, "--zenoh-config", str(empty))
    assert code == 2
    one_line("robot", lines, "--connect: required", str(empty))
    missing = str(tmp_path / "missing.json5")
    code, lines = run_node("robot", tmp_path, "--zenoh-config", missing)
    assert code == 2
    one_line("robot", lines, "--zenoh-config", missing)


def test_bad_endpoints_and_ids_exit_2(tmp_path):
    code, lines = run_node("robot", tmp_path, "--connect", "nowhere")
    assert code == 2
    one_line("robot", lines, "--connect", "nowhere")
    code, lines = run_node("robot", tmp_path, "--connect", "tcp/127.0.0.1:1", "--ids", "99")
    assert code == 2
    one_line("robot", lines, "--ids", "run.robots")
    code, lines = run_node("robot", tmp_path, "--connect", "tcp/127.0.0.1:1", "--ids", "x")
    assert code == 2
    one_line("robot", lines, "--ids")


@pytest.mark.parametrize("module", NODES)
def test_an_unreachable_router_exits_1_naming_it(module, tmp_path, closed):
    code, lines = run_node(module, tmp_path, "--connect", closed)
    assert code == 1
    assert "refused" not in one_line(module, lines, f"cannot reach the zenoh router at {closed}")


@pytest.mark.parametrize("module", NODES)
def test_a_refused_credential_exits_1_in_other_words(module, tmp_path, router):
    endpoint, wrong = router
    code, lines = run_node(module, tmp_path, "--connect", endpoint, "--credentials", str(wrong))
    assert code == 1
    line = one_line(module, lines, f"the zenoh router at {endpoint} refused the session",
                    str(wrong), "--credentials")
    assert "cannot reach" not in line


def test_no_credential_for_a_router_that_asks_for_one(tmp_path, router):
    endpoint, _ = router
    code, lines = run_node("robot", tmp_path, "--connect", endpoint)
    assert code == 1
    one_line("robot", lines, f"the zenoh router at {endpoint} refused the session",
             "asks for a credential (--credentials)")


def test_a_port_in_use_cannot_be_listened_on(tmp_path, router):
    endpoint, _ = router
    code, lines = run_node("world", tmp_path, "--listen", endpoint)
    assert code == 1
    one_line("world", lines, f"cannot listen on {endpoint}")
