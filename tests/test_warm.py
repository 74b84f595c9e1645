"""robot/node.py's warm: a compiled robot node has every kernel of a tick loaded before its
robots say they are up, so no kernel is compiled while a lockstep world waits for it.

Each case runs in a fresh Python process (kernels loaded by other tests would hide a missing
one): warm, then a real batch steps through SENSEs and INBOXes as the node decodes them, past
its first deliveries and its first selection; no kernel may gain a compiled version there."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

SCRIPT = """
import json, sys
import numpy as np
from swarmevo.robot import node
from swarmevo.robot.config import RobotConfig
from swarmevo.robot.medea import RobotBatch
from swarmevo.shared import protocol as P
from swarmevo.shared.runconfig import RunConfig
from swarmevo.world.config import WorldConfig

run = RunConfig(robots=16, task=sys.argv[1], selection="tournament")
robot = RobotConfig(evaluation_ticks=6, evaluation_jitter=2, listening_ticks=3)
world = WorldConfig()
spare = node.warm(run, robot, world, 0)
kernels = (spare._reward, spare._act, spare._advance, spare._hear, spare._observe, spare._masks)
before = [len(k.signatures) for k in kernels]
ids = np.arange(16)
rng = np.random.default_rng(1)
batch = RobotBatch(ids.tolist(), run.task, run.selection, robot,
                   [np.random.default_rng(i) for i in ids], 16, compiled=True, world=world)
decode = P.Sense.decoder(batch.n_sensors)
heard = finished = 0
for t in range(40):
    senses = [decode(p) for p in P.encode_senses(
        t, ids, np.zeros(16, dtype=np.uint8), rng.integers(0, 2, 16),
        rng.random((16, batch.n_sensors)), rng.random((16, 2)))]
    finished += len(batch.step_rows(t, [m.readings for m in senses], [m.collected for m in senses]))
    listeners = ids[np.asarray(batch.receiving, dtype=bool)]
    if listeners.size:
        senders = (listeners + 1) % 16
        node.receive(batch, [P.Inbox.decode(p) for p in P.encode_inboxes(
            t, listeners, listeners, senders, np.zeros(listeners.size, dtype=np.int64),
            rng.random(listeners.size), rng.random((listeners.size, batch.n_genes)))])
        heard += int(np.asarray(batch.heard_n).sum())
after = [len(k.signatures) for k in kernels]
print(json.dumps({"before": before, "after": after, "heard": heard, "finished": finished}))
"""


@pytest.mark.parametrize("task", ["foraging", "navigation"])
def test_warm_loads_every_kernel_a_tick_calls(task):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = json.loads(subprocess.run([sys.executable, "-c", SCRIPT, task], env=env, check=True,
                                    capture_output=True, text=True).stdout)
    assert out["heard"] > 0 and out["finished"] >= 16  # deliveries taken, selections made
    assert all(n >= 1 for n in out["before"]), out  # warm loaded each kernel
    assert out["after"] == out["before"], out  # and the run needed no other version
