"""A real robot process of three robots (robot.node.host on a zenoh client of a router on
loopback, the test playing the world): it declares its bundle token, takes its SENSEs of a tick
in a bundle, one by one, or both mixed, answers each tick with one BUNDLE of ACTs and one of
BROADCASTs, and counts an entry of another process's robot as foreign, not as its own."""

import json
import threading

from swarmevo.comms.session import free_port, open_session, publisher
from swarmevo.robot import node as robot_node
from swarmevo.shared import protocol as P
from swarmevo.shared.tasks import FORAGING

from swarmevo.config import config_from_dict
from tests.helpers import wait_for

FLAGS_0 = P.ALIVE | P.BROKER_UP
FLAGS_1 = P.ACT_RECEIVED | P.BROADCAST_SENT | P.ALIVE | P.BROKER_UP  # no INBOX to wait for


def sense(tick: int, robot: int, flags: int) -> bytes:
    return P.Sense(tick, robot, flags, 0, (0.25,) * (FORAGING.n_sensors + 2)).encode()


def test_a_process_of_several_robots_speaks_in_bundles():
    cfg = config_from_dict({"run": {"robots": 6, "steps": 10, "seed": 2}})
    config = {name: getattr(cfg, name) for name in ("run", "world", "robot", "comms")}
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    world = open_session("router", listen=[endpoint])
    client = open_session("client", [endpoint])
    keys = P.KeyExprs("bundles")
    got: dict[str, list[bytes]] = {"act": [], "broadcast": [], "single": [], "stats": []}
    tokens: set[str] = set()
    subs = [world.declare_subscriber(keys.bundle("*", topic="act"),
                                     lambda s: got["act"].append(s.payload.to_bytes())),
            world.declare_subscriber(keys.bundle("*", topic="broadcast"),
                                     lambda s: got["broadcast"].append(s.payload.to_bytes())),
            world.declare_subscriber(keys.act("*"),
                                     lambda s: got["single"].append(s.payload.to_bytes())),
            world.declare_subscriber(keys.stats("robots"),
                                     lambda s: got["stats"].append(s.payload.to_bytes())),
            world.liveliness().declare_subscriber(keys.alive("**"),
                                                  lambda s: tokens.add(str(s.key_expr)),
                                                  history=True)]
    world_token = world.liveliness().declare_token(keys.alive("world"))
    node = threading.Thread(target=robot_node.host, args=(client, keys, config, [0, 1, 2]),
                            daemon=True)
    try:
        node.start()
        wait_for(lambda: {keys.alive("bundle", "0-2"), keys.alive("robot", 2)} <= tokens, 60,
                 "the process's tokens")
        one, bundled = publisher(world, keys.sense(0)), publisher(world, keys.bundle(0, 2, "sense"))
        one.put(sense(0, 0, FLAGS_0))  # tick 0: robot 0 alone, robots 1 and 2 bundled
        bundled.put(P.encode_bundle(0, [sense(0, 1, FLAGS_0), sense(0, 2, FLAGS_0)]))
        wait_for(lambda: got["act"], 30, "the ACTs of tick 0")
        # tick 1: all three bundled, and an entry of robot 5, another process's
        bundled.put(P.encode_bundle(1, [sense(1, r, FLAGS_1) for r in (0, 5, 1, 2)]))
        wait_for(lambda: len(got["act"]) == 2, 30, "the ACTs of tick 1")
        publisher(world, keys.end).put(P.encode_json(P.Kind.END, 10, {}))
        wait_for(lambda: got["stats"], 30, "the process's STATS")
        node.join(timeout=30)
    finally:
        for s in subs:
            s.undeclare()
        world_token.undeclare()
        client.close()
        world.close()
    assert got["single"] == []  # no ACT on a robot's own key
    for t, payload in enumerate(got["act"]):
        acts = [P.Act.decode(e) for e in P.split_bundle(payload)]
        assert [(a.tick, a.robot) for a in acts] == [(t, 0), (t, 1), (t, 2)]
        assert all(a.flags & P.BROADCAST_SENT for a in acts)  # evaluating from the first tick
    assert [[P.Broadcast.decode(e).sender for e in P.split_bundle(b)]
            for b in got["broadcast"]] == [[0, 1, 2], [0, 1, 2]]
    stats = json.loads(got["stats"][0][P.HEADER.size:])
    assert stats["last_tick"] == 1 and stats["foreign"] == 1 and stats["malformed"] == 0
    assert stats["received"] == {"sense": 7, "inbox": 0, "bundle": 2}
    assert stats["sent"] == {"act": 6, "broadcast": 6, "telemetry": 0, "bundle": 4}
