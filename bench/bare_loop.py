"""A bare zenoh lockstep loop with swarmevo's process layout and message sizes: the floor of
what the transport allows on this machine (used by bench/distributed_throughput.py).

    python bench/bare_loop.py --robots 50 --per-process 1 --ticks 2000

The world process is the router; each robot process hosts --per-process robots and, in the
zenoh callback (run in zenoh's own thread, as the nodes' are), answers every 168-byte sense
message with a 32-byte act message (and a 328-byte broadcast, like an evaluating robot, unless
--no-broadcast).
"""

import argparse
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from swarmevo.comms.session import direct_callback, free_port, open_session, publisher  # noqa: E402
from swarmevo.robot.config import SMALL_PROCESS  # noqa: E402

SENSE_BYTES, ACT_BYTES, BROADCAST_BYTES = 168, 32, 328


def burn(us: float) -> None:
    end = time.thread_time() + us * 1e-6
    while time.thread_time() < end:
        pass


def robot(endpoint: str, first: int, last: int, broadcast: bool, work_us: float = 0.0) -> None:
    session = open_session("client", [endpoint], bounded_output=last - first + 1 <= SMALL_PROCESS)
    done = threading.Event()
    lock = threading.Lock()
    acts = {i: publisher(session, f"bare/robot/{i}/act") for i in range(first, last + 1)}
    casts = {i: publisher(session, f"bare/robot/{i}/broadcast") for i in range(first, last + 1)}
    act_payload, cast_payload = bytes(ACT_BYTES), bytes(BROADCAST_BYTES)

    def on_sense(i):
        def cb(sample):
            with lock:
                sample.payload.to_bytes()
                if work_us:
                    burn(work_us)
                if broadcast:
                    casts[i].put(cast_payload)
                acts[i].put(act_payload)
        return cb

    subs = [session.declare_subscriber(f"bare/robot/{i}/sense", direct_callback(on_sense(i)))
            for i in acts]
    end = session.declare_subscriber("bare/end", lambda s: done.set())
    tokens = [session.liveliness().declare_token(f"bare/alive/{i}") for i in acts]
    done.wait(600)
    del subs, end, tokens
    session.close()


def world(robots: int, per_process: int, ticks: int, broadcast: bool, work_us: float = 0.0) -> float:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session("router", listen=[endpoint])
    cond = threading.Condition()
    state = {"pending": 0, "alive": 0}

    def on_act(sample):
        sample.payload.to_bytes()
        with cond:
            state["pending"] -= 1
            if state["pending"] <= 0:
                cond.notify()

    def on_alive(sample):
        with cond:
            state["alive"] += 1
            cond.notify()

    sub = session.declare_subscriber("bare/robot/*/act", direct_callback(on_act))
    cast_sub = session.declare_subscriber("bare/robot/*/broadcast",
                                        direct_callback(lambda s: s.payload.to_bytes()))
    alive = session.liveliness().declare_subscriber("bare/alive/*", on_alive, history=True)
    senses = [publisher(session, f"bare/robot/{i}/sense") for i in range(robots)]
    end = publisher(session, "bare/end")
    procs = [subprocess.Popen([sys.executable, __file__, "--robot", endpoint, str(a),
                               str(min(a + per_process, robots) - 1),
                               "1" if broadcast else "0", str(work_us)])
             for a in range(0, robots, per_process)]
    with cond:
        cond.wait_for(lambda: state["alive"] >= robots, 120)
    payload = bytes(SENSE_BYTES)
    start = time.perf_counter()
    for _ in range(ticks):
        with cond:
            state["pending"] = robots
        for pub in senses:
            pub.put(payload)
        with cond:
            cond.wait_for(lambda: state["pending"] <= 0, 10)
    rate = ticks / (time.perf_counter() - start)
    end.put(b"end")
    for p in procs:
        p.wait(30)
    del sub, cast_sub, alive
    session.close()
    return rate


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--robot":
        robot(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5] == "1",
              float(sys.argv[6]))
        return
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, default=50)
    p.add_argument("--per-process", type=int, default=1)
    p.add_argument("--ticks", type=int, default=2000)
    p.add_argument("--no-broadcast", action="store_true")
    p.add_argument("--work-us", type=float, default=0.0,
                   help="CPU time each robot burns per tick (a stand-in for its controller)")
    a = p.parse_args()
    rate = world(a.robots, a.per_process, a.ticks, not a.no_broadcast, a.work_us)
    print(f"bare loop: {a.robots} robots, {a.per_process} per process: {rate:.1f} ticks/s")


if __name__ == "__main__":
    main()
