"""A session that is not a robot's owner cannot speak for it, nor for the world.

(a) A run with zenoh's access control (the default) and a separate broker: a session with no
credential is refused; a second copy of robots 0-2's process and of the broker, each with the
live node's own credential file, is refused (one session per credential, docs/protocol.md
§1.3); twins that log in with those credentials under other session ids get in, are counted as
intruders, and flood ACT, BROADCAST, TELEMETRY and INBOX, which the router drops (that the
router drops a twin's every put is shown message by message in tests/test_access.py; here:
the run neither stalls nor changes). (b) A run that tags messages instead (run.message_tags, no
access control): a session with no credential sends forged but well-formed ACT, BROADCAST,
TELEMETRY and STATE, timed from the run's own STATE; the nodes reject and count them. Either
way the run's records stay exactly those of the inline mode."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest
import zenoh
from swarmevo.comms.session import open_session, publisher
from swarmevo.shared import protocol as P

from swarmevo.config import config_from_dict
from swarmevo.inline import run_inline
from tests.helpers import (
    connected,
    node_credential,
    node_process,
    run_router,
    telemetry,
    twin,
    wait_for,
)

STEPS = 1500


@pytest.mark.parametrize("security", ["access-control", "message-tags"])
def test_forged_robot_and_world_messages_change_nothing(tmp_path, security):
    acl = security == "access-control"
    cfg = config_from_dict({
        "run": {"robots": 6, "steps": 4 * STEPS if acl else STEPS, "seed": 11,
                "robots_per_process": 3, "record": False,
                "authenticate": acl, "message_tags": not acl,
                "broker_in": "separate" if acl else "world"},
        "world": {"width": 400.0, "height": 300.0, "food": 20},
        "robot": {"evaluation_ticks": 200, "evaluation_jitter": 50, "listening_ticks": 40}})
    conf = tmp_path / "c.toml"
    conf.write_text(cfg.to_toml())
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "swarmevo", "run", "--config", str(conf),
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    forged = {"ticks": 0}
    twins: list[zenoh.Session] = []
    try:
        run_id, endpoint = run_router(out)
        keys = P.KeyExprs(run_id)
        if acl:
            with pytest.raises(zenoh.ZError):  # no credential: not even a session
                open_session("client", [endpoint]).close()
            copies = []
            for module, ids in (("swarmevo.robot", "0-2"), ("swarmevo.comms.broker_node", None)):
                pid, args = node_process(out, module, ids)
                wait_for(lambda pid=pid: connected(pid, endpoint), 60, f"{module} to join")
                copies.append(subprocess.Popen(args, stdout=subprocess.PIPE,
                                               stderr=subprocess.PIPE, text=True))
                twins.append(twin(endpoint, node_credential(out, module, ids),
                                  str(len(twins) + 2) * 32))
            for again in copies:
                _, err = again.communicate(timeout=60)
                assert again.returncode == 1 and err.count("\n") == 1 and \
                    "another live session holds it" in err, err
            flood_blind(twins, keys, proc)
            _, stderr = proc.communicate(timeout=240)
        else:
            stderr = forge_from_state(endpoint, keys, proc, forged)
    finally:
        proc.kill()
        for t in twins:
            t.close()
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["malformed"] == 0
    if acl:
        assert summary["foreign"] == 0  # dropped by the router: no node saw one
        assert summary["intruders"] == 2
    else:
        assert forged["ticks"] > 1000
        assert summary["foreign"] > 1000 and summary["intruders"] == 0
    inline = run_inline(cfg.replace("run", mode="inline"), tmp_path / "inline")
    assert (out / "generations.csv").read_bytes() == \
        (tmp_path / "inline" / "generations.csv").read_bytes()
    assert summary["deliveries"] == inline["deliveries"]


def flood_blind(twins: list[zenoh.Session], keys: P.KeyExprs, proc: subprocess.Popen) -> None:
    """Until the run ends: robots 0-2's ACT, BROADCAST and TELEMETRY from the robot twin, every
    robot's INBOX from the broker twin, for a spread of ticks (a twin hears nothing, so it
    cannot time them)."""
    robot, broker = twins
    acts = [publisher(robot, keys.act(i)) for i in range(3)]
    casts = [publisher(robot, keys.broadcast(i)) for i in range(3)]
    tele = [publisher(robot, keys.telemetry(i)) for i in range(3)]
    inboxes = [publisher(broker, keys.inbox(i)) for i in range(6)]
    rng = np.random.default_rng(3)
    while proc.poll() is None:
        t = int(rng.integers(STEPS))
        for i in range(3):
            acts[i].put(P.encode_act(t, i, P.BROADCAST_SENT, 1.0, 1.0))
            casts[i].put(P.encode_broadcast(t, i, 0, 1e9, [5.0] * 38))
            tele[i].put(telemetry(i, 0, 0, t, 1e9, i, 1, 1))
        for i in range(6):
            inboxes[i].put(P.Inbox(t, i, np.array([5]), np.zeros(1, dtype=np.int64),
                                   np.array([1e9]), np.full((1, 38), 5.0)).encode())
        time.sleep(0.002)


def forge_from_state(endpoint: str, keys: P.KeyExprs, proc: subprocess.Popen,
                     forged: dict) -> str:
    """A session with no credential forges, at each STATE of the run, STATE(t + 1) and every
    robot's ACT and BROADCAST for t (TELEMETRY every 100 ticks); the run's stderr."""
    session = open_session("client", [endpoint])
    try:
        acts = [publisher(session, keys.act(i)) for i in range(6)]
        casts = [publisher(session, keys.broadcast(i)) for i in range(6)]
        tele = [publisher(session, keys.telemetry(i)) for i in range(6)]
        state = publisher(session, keys.state)
        food = np.zeros((20, 2))

        def on_tick(sample):
            payload = sample.payload.to_bytes()
            if sample.attachment is None:  # our own forged STATE, back to us
                return
            t = P.peek_tick(payload)
            forged["ticks"] += 1
            # STATE(t + 1) ahead of the world's, announcing that nobody acted, broadcast or
            # finished a generation at t: believed, it would change routing and records.
            state.put(P.State(t + 1, np.zeros(6, dtype=np.uint8), np.zeros((6, 3)),
                              food).encode())
            for i in range(6):
                acts[i].put(P.encode_act(t, i, P.BROADCAST_SENT, 1.0, 1.0))
                casts[i].put(P.encode_broadcast(t, i, 0, 1e9, [5.0] * 38))
                if t % 100 == 0:
                    tele[i].put(telemetry(i, 0, 0, t, 1e9, i, 1, 1))

        sub = session.declare_subscriber(keys.state, on_tick)
        _, stderr = proc.communicate(timeout=240)
        sub.undeclare()
        return stderr
    finally:
        session.close()
