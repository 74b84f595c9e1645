"""A run on zenoh's TLS link, as docs/protocol.md §1.4 documents it for robots on other hosts:
certificates made here with openssl, a launcher run listening on tls/localhost, every session
starting from the documented --zenoh-config file. Skipped where openssl is missing."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh
from swarmevo.comms.session import free_port, open_session

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline

TLS_CONFIG = """{{
  transport: {{ link: {{ tls: {{
    root_ca_certificate: "{d}/ca.pem",
    listen_private_key: "{d}/router-key.pem",
    listen_certificate: "{d}/router-cert.pem",
  }} }} }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
}}
"""


def openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture
def certificates(tmp_path: Path) -> Path:
    """A CA, and a router certificate it signed for localhost and 127.0.0.1 (EC P-256)."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    d = tmp_path / "tls"
    d.mkdir()
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    openssl("req", "-x509", *ec, "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "2",
            "-subj", "/CN=swarmevo test CA", cwd=d)
    openssl("req", *ec, "-keyout", "router-key.pem", "-out", "router.csr",
            "-subj", "/CN=localhost", cwd=d)
    (d / "san.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n"
                               "basicConstraints=CA:FALSE\n")
    openssl("x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem",
            "-CAcreateserial", "-out", "router-cert.pem", "-days", "2", "-extfile", "san.cnf",
            cwd=d)
    (d / "tls.json5").write_text(TLS_CONFIG.format(d=d))
    return d


def test_a_run_on_tls_reproduces_inline(tmp_path, certificates):
    cfg = config_from_dict({
        "run": {"robots": 4, "steps": 400, "seed": 2, "robots_per_process": 2, "record": False},
        "world": {"width": 400.0, "height": 300.0, "food": 20},
        "robot": {"evaluation_ticks": 80, "evaluation_jitter": 20, "listening_ticks": 20}})
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    out = tmp_path / "run"
    endpoint = f"tls/localhost:{free_port()}"
    done = subprocess.run([sys.executable, "-m", "swarmevo", "run", "--config", str(conf),
                           "--out", str(out), "--quiet", "--listen", endpoint,
                           "--zenoh-config", str(certificates / "tls.json5")],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["late"] == 0
    commands = (out / "logs" / "commands.txt").read_text().splitlines()
    assert all(endpoint in c and "--credentials" in c for c in commands)
    run_inline(cfg.replace("run", mode="inline"), tmp_path / "inline")
    assert (out / "generations.csv").read_bytes() == \
        (tmp_path / "inline" / "generations.csv").read_bytes()


def test_a_client_that_does_not_trust_the_router_is_refused(tmp_path, certificates):
    """Without the CA (zenoh's default: the WebPKI roots) the router's certificate is refused;
    with it, the same endpoint works: the link really is TLS."""
    endpoint = f"tls/localhost:{free_port()}"
    router = open_session("router", listen=[endpoint],
                          config_file=certificates / "tls.json5")
    try:
        open_session("client", [endpoint], config_file=certificates / "tls.json5").close()
        untrusting = tmp_path / "plain.json5"
        untrusting.write_text("{ scouting: { multicast: { enabled: false } } }")
        with pytest.raises(zenoh.ZError):
            open_session("client", [endpoint], config_file=untrusting).close()
        with pytest.raises(zenoh.ZError):
            open_session("client", [endpoint.replace("tls/", "tcp/")]).close()
    finally:
        router.close()
