"""What a member sent, for sending it again (docs/market.md, section 9): every message is
idempotent, and the side that waits asks again."""
from __future__ import annotations

import math

from replanner_msgs_py.messages import (Ack, Announce, Award, Bids, Claim, Evidence, Message,
                                        parse_auction)

JOURNALED = (Announce, Bids, Award, Claim, Ack, Evidence)
"""What a UAV sends again, from its journal, to a peer that nudges it about an auction."""


class Journal:
    """What this UAV last sent about each auction of the latest sessions, by type; and
    when it last sent each again (at most once per retry interval however many peers ask:
    one broadcast answers them all, and a swarm slower than the interval does not drown in
    its own re-sends)."""

    def __init__(self, retry_interval: float, publish):
        self.retry_interval = retry_interval
        self.publish = publish
        self.sent: dict[tuple[str, type], Message] = {}
        self._again: dict[tuple[str, type], float] = {}
        self.resent = 0
        self.since = 0
        """The oldest session it keeps: what it sent in an older one is gone."""

    def __getitem__(self, key: tuple[str, type]) -> Message:
        return self.sent[key]

    def __contains__(self, key: tuple[str, type]) -> bool:
        return key in self.sent

    def get(self, key: tuple[str, type], default=None):
        return self.sent.get(key, default)

    def send(self, message: Message) -> None:
        self.keep(message)
        self.publish(message)

    def keep(self, message: Message) -> None:
        """Keep what this UAV would send without sending it (an implied announcement)."""
        self.sent[(message.auction, type(message))] = message

    def about(self, auction: str) -> list[Message]:
        return [self.sent[key] for key in ((auction, kind) for kind in JOURNALED)
                if key in self.sent]

    def again(self, message: Message, now: float) -> None:
        key = (message.auction, type(message))
        if now - self._again.get(key, -math.inf) < self.retry_interval:
            return
        self._again[key] = now
        self.resent += 1
        self.publish(message)

    def forgot(self, auction: str) -> bool:
        """What it sent about ``auction`` may be gone (its session is forgotten)."""
        return parse_auction(auction)[0] < self.since

    def forget_before(self, session: int) -> None:
        self.since = max(self.since, session)

        def recent(key) -> bool:
            return parse_auction(key[0])[0] >= session
        self.sent = {k: m for k, m in self.sent.items() if recent(k)}
        self._again = {k: t for k, t in self._again.items() if recent(k)}
