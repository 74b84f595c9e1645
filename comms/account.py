"""The account every node keeps of the messages it handles: one definition of each counter,
applied the same way by the world, the broker, the robot processes and the recorder
(docs/protocol.md §3.1 is the same table).

A received payload is counted in `received` on arrival, then lands in at most one of
`malformed`, `foreign` and `rejected`; one that lands in none was used, or was for a tick the
node is past (it is then already in `late`, `dropped_ticks` or `missing_broadcasts`).
"""

from typing import Any

COUNTERS: dict[str, str] = {
    "sent": "payloads the node put, by key topic (sense, act, broadcast, inbox, telemetry, state, "
            "lost; a BUNDLE's entries under theirs, and each BUNDLE once more under bundle); END, "
            "STATS, PROGRESS and liveliness tokens are not counted",
    "received": "payloads that arrived on a key the node subscribes to, by key topic: every one, "
                "on arrival, before any check, so malformed, foreign and rejected ones too",
    "malformed": "a received payload that does not decode: it breaks the version rule (§3) or "
                 "a check of its own content (length, count, a non-finite float where one is "
                 "not allowed, a STATE whose N is not run.robots, a robot token whose id is not a "
                 "number); one per payload",
    "foreign": "a received payload that decodes but is not from the node its key names: the id "
               "inside differs from the key's, the key or an id inside names no robot of the "
               "run, or its message tag is missing or wrong (§1.5); one per payload",
    "rejected": "a well-formed payload from its rightful sender that a rule refuses: a second "
                "BROADCAST(t) of one robot in lockstep (the first counts), an ACT for a tick the "
                "world has not reached, a TELEMETRY out of its robot's sequence, and, counted "
                "per delivery, an INBOX row a listening robot refuses (§12.6)",
    "late": "world, lockstep: (robot, tick) pairs whose ACT had not come by the deadline",
    "stale": "world, realtime: (robot, tick) pairs whose held command was not for that tick",
}
"""Each counter and what it counts."""


class Account:
    """One node's counters: `sent` and `received` by key topic, and the three verdicts on what
    it received. Nodes count into the dicts directly on their hot paths."""

    def __init__(self, received: tuple[str, ...], sent: tuple[str, ...] = ()) -> None:
        self.sent: dict[str, int] = dict.fromkeys(sent, 0)
        self.received: dict[str, int] = dict.fromkeys(received, 0)
        self.malformed = self.foreign = self.rejected = 0

    def count(self, verdict: str | None) -> None:
        """Add one to `verdict` ("malformed", "foreign" or "rejected"); None: nothing."""
        if verdict is not None:
            setattr(self, verdict, getattr(self, verdict) + 1)

    def stats(self) -> dict[str, Any]:
        """The counters as a STATS body carries them (§6)."""
        return {"malformed": self.malformed, "foreign": self.foreign, "rejected": self.rejected,
                "sent": dict(self.sent), "received": dict(self.received)}
