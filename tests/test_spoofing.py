"""A session that is not a robot's owner cannot speak for it, nor for the world. Forged but
well-formed ACT, BROADCAST, TELEMETRY and STATE messages, timed from the run's own traffic, go
out from (a) a session holding robots 0-2's credential, in a run with zenoh's access control
(the default): the router drops them, no node sees one; (b) a session with no credential at
all, in a run that tags messages instead (run.message_tags, no access control): the nodes
reject and count them. Either way the run's records stay exactly those of the inline mode."""

import json
import subprocess
import sys

import numpy as np
import pytest
import zenoh

from comms import protocol as P
from comms.session import open_session, publisher
from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from tests.helpers import listening, robot_credential, telemetry, wait_for

STEPS = 1500


@pytest.mark.parametrize("security", ["access-control", "message-tags"])
def test_forged_robot_and_world_messages_change_nothing(tmp_path, security):
    acl = security == "access-control"
    cfg = config_from_dict({
        "run": {"robots": 6, "steps": STEPS, "seed": 11, "robots_per_process": 3, "record": False,
                "authenticate": acl, "message_tags": not acl},
        "world": {"width": 400.0, "height": 300.0, "food": 20},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40}})
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "swarmevo", "run", "--config", str(conf),
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    commands = out / "logs" / "commands.txt"
    forged = {"ticks": 0}
    session = None
    try:
        wait_for(lambda: commands.exists() and commands.read_text().count("\n"), 60,
                 "the world's command line")
        first = commands.read_text().split()
        run_id, endpoint = first[first.index("--run-id") + 1], first[first.index("--listen") + 1]
        keys = P.KeyExprs(run_id)
        wait_for(lambda: listening(endpoint), 60, "the world's router")
        if acl:
            with pytest.raises(zenoh.ZError):  # no credential: not even a session
                open_session("client", [endpoint]).close()
            session = open_session("client", [endpoint], credential=robot_credential(out, "0-2"))
            clock = keys.sense(0)  # robot 0's SENSE: what this credential may hear
        else:
            session = open_session("client", [endpoint])
            clock = keys.state
        acts = [publisher(session, keys.act(i)) for i in range(6)]
        casts = [publisher(session, keys.broadcast(i)) for i in range(6)]
        tele = [publisher(session, keys.telemetry(i)) for i in range(6)]
        state = publisher(session, keys.state)
        food = np.zeros((20, 2))

        def on_tick(sample):
            payload = sample.payload.to_bytes()
            if not acl and sample.attachment is None:  # our own forged STATE, back to us
                return
            t = P.peek_tick(payload)
            forged["ticks"] += 1
            # STATE(t + 1) ahead of the world's, announcing that nobody acted, broadcast or
            # finished a generation at t: believed, it would change routing and records.
            state.put(P.State(t + 1, np.zeros(6, dtype=np.uint8), np.zeros((6, 3)),
                              food).encode())
            for i in range(3, 6) if acl else range(6):
                acts[i].put(P.encode_act(t, i, P.BROADCAST_SENT, 1.0, 1.0))
                casts[i].put(P.encode_broadcast(t, i, 0, 1e9, [5.0] * 38))
                if t % 100 == 0:
                    tele[i].put(telemetry(i, 0, 0, t, 1e9, i, 1, 1))

        sub = session.declare_subscriber(clock, on_tick)
        _, stderr = proc.communicate(timeout=240)
        sub.undeclare()
    finally:
        proc.kill()
        if session is not None:
            session.close()
    assert proc.returncode == 0, stderr
    assert forged["ticks"] > 1000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["malformed"] == 0
    if acl:
        assert summary["foreign"] == 0  # dropped by the router: no node saw one
    else:
        assert summary["foreign"] > 1000
    inline = run_inline(cfg.replace("run", mode="inline"), tmp_path / "inline")
    assert (out / "generations.csv").read_bytes() == \
        (tmp_path / "inline" / "generations.csv").read_bytes()
    assert summary["deliveries"] == inline["deliveries"]
