"""A session that is not a robot's owner cannot speak for it, nor for the world: forged but
well-formed ACT, BROADCAST, TELEMETRY and STATE messages, timed from the run's own world/state,
are rejected and counted, and the run's records stay exactly those of the inline mode."""

import json
import subprocess
import sys

import numpy as np

from comms import protocol as P
from comms.session import open_session, publisher
from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from tests.helpers import listening, wait_for


def test_forged_robot_messages_are_rejected(tmp_path):
    cfg = config_from_dict({
        "run": {"robots": 6, "steps": 2500, "seed": 11, "robots_per_process": 3, "record": False},
        "world": {"width": 400.0, "height": 300.0, "food": 20},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40}})
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "swarmevo", "run", "--config", str(conf),
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    commands = out / "logs" / "commands.txt"
    forged = {"state": 0}
    session = None
    try:
        wait_for(lambda: commands.exists() and commands.read_text().count("\n"), 60,
                 "the world's command line")
        first = commands.read_text().split()
        run_id, endpoint = first[first.index("--run-id") + 1], first[first.index("--listen") + 1]
        keys = P.KeyExprs(run_id)
        wait_for(lambda: listening(endpoint), 60, "the world's router")
        session = open_session("client", [endpoint])
        acts = [publisher(session, keys.act(i)) for i in range(6)]
        casts = [publisher(session, keys.broadcast(i)) for i in range(6)]
        tele = [publisher(session, keys.telemetry(i)) for i in range(6)]
        state = publisher(session, keys.state)

        def on_state(sample):
            if sample.attachment is None:  # our own forged STATE, delivered to us too
                return
            genuine = P.State.decode(sample.payload.to_bytes())
            t = genuine.tick
            forged["state"] += 1
            # STATE(t + 1) ahead of the world's, announcing that nobody acted, broadcast or
            # finished a generation at t: believed, it would change routing and records.
            state.put(P.State(t + 1, np.zeros_like(genuine.flags), genuine.poses,
                              genuine.food).encode())
            for i in range(6):
                acts[i].put(P.encode_act(t, i, P.BROADCAST_SENT, 1.0, 1.0))
                casts[i].put(P.encode_broadcast(t, i, 0, 1e9, [5.0] * 38))
                if t % 100 == 0:
                    tele[i].put(P.Telemetry(i, 0, 0, t, 1e9, i, 1, 1).encode())

        sub = session.declare_subscriber(keys.state, on_state)
        _, stderr = proc.communicate(timeout=240)
        sub.undeclare()
    finally:
        proc.kill()
        if session is not None:
            session.close()
    assert proc.returncode == 0, stderr
    assert forged["state"] > 1000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["foreign"] > 1000
    inline = run_inline(cfg.replace("run", mode="inline"), tmp_path / "inline")
    assert (out / "generations.csv").read_bytes() == \
        (tmp_path / "inline" / "generations.csv").read_bytes()
    assert summary["deliveries"] == inline["deliveries"]
