"""A robot process's bundles: one message a tick in each direction in place of one per robot
(docs/protocol.md §5, BUNDLE).

A process hosting robots a..b (more than one) hears its robots' SENSEs on robots/<a>-<b>/sense
and puts their ACTs and BROADCASTs on robots/<a>-<b>/act and robots/<a>-<b>/broadcast, each
entry the per-robot payload unchanged. On 2 cores the main job's CPU went to zenoh's work per
message (docs/tick_profile.md); bundling cuts the messages of a tick from ~150 to ~8. The
per-robot keys stay: a robot of a one-robot process, an external or a minimal robot speaks
them, and every node takes both.
"""

from collections.abc import Callable

from swarmevo.comms import auth
from swarmevo.comms.account import Account
from swarmevo.shared import protocol as P

MAX_KEYS = 4096
"""Bundle keys whose robots an Unbundler remembers (a run has one per robot process)."""


def put(publisher: object, tick: int, entries: list[bytes],
        signing: list[bytes] | None) -> None:
    """Publish `entries` (per-robot payloads of one tick) as one BUNDLE; with `signing` (each
    entry's robot key, in order) its attachment is the entries' tags, in order (§1.5)."""
    payload = P.encode_bundle(tick, entries)
    if signing is None:
        publisher.put(payload)
    else:
        publisher.put(payload, attachment=b"".join(
            auth.sign(k, e) for k, e in zip(signing, entries, strict=True)))


class Unbundler:
    """Splits the bundles of one topic into the entries the node's per-robot handler takes,
    counting into `account` what never reaches it: a bundle that does not split (malformed,
    once), an entry too short to name a robot (malformed), and an entry naming a robot outside
    its key's a..b or the run, or whose tag is missing or wrong (foreign); every one of these is
    also counted received. Each bundle counts once in received["bundle"] too."""

    def __init__(self, keys: P.KeyExprs, topic: str, robots: int, account: Account,
                 signing: Callable[[int], bytes] | None = None) -> None:
        self.keys, self.topic, self.robots = keys, topic, robots
        self.account, self.signing = account, signing
        self._spans: dict[str, range] = {}

    def __call__(self, key: str, payload: bytes, tag: bytes | None = None
                 ) -> list[tuple[int, bytes]]:
        """[(robot, entry)] of a bundle that arrived on `key`, in the bundle's order."""
        account = self.account
        account.received["bundle"] += 1
        try:
            span = self._spans.get(key)
            if span is None:
                span = self.keys.bundle_robots(key)
                if len(self._spans) < MAX_KEYS:  # a flood of made-up keys cannot grow it
                    self._spans[key] = span
            entries = P.split_bundle(payload)
        except P.MalformedMessage:
            account.received[self.topic] += 1
            account.malformed += 1
            return []
        tags: list[bytes | None] = [None] * len(entries)
        if self.signing is not None:
            n = auth.TAG_BYTES
            if tag is not None and len(tag) == n * len(entries):
                tags = [tag[i * n:(i + 1) * n] for i in range(len(entries))]
        good, n_robots, signing = [], self.robots, self.signing
        for entry, t in zip(entries, tags, strict=True):
            rid = P.entry_robot(entry)
            if rid < 0:
                account.received[self.topic] += 1
                account.malformed += 1
            elif rid in span and rid < n_robots and (
                    signing is None or (t is not None and auth.verify(signing(rid), entry, t))):
                good.append((rid, entry))
            else:
                account.received[self.topic] += 1
                account.foreign += 1
        return good
