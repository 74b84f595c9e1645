"""python -m swarmevo.host_world: the world node with the broker node as its guest, in one
process and one zenoh session; the broker still speaks only through its keys."""

import sys

from swarmevo.comms.broker_node import BrokerNode
from swarmevo.world.node import serve


def main(argv: list[str] | None = None) -> int:
    return serve(argv, lambda session, keys, config, mailbox, signing: [
        BrokerNode(session, keys, config["run"], config["comms"], mailbox, signing)],
        "python -m swarmevo.host_world", "The world node with the broker node as its guest.")


if __name__ == "__main__":
    sys.exit(main())
