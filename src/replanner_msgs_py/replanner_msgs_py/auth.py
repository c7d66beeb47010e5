"""Who sent a message, and whether it was heard before: replay windows and Ed25519 keys.

Every transmission carries its sender's sequence number; a :class:`ReplayGuard` accepts
each (sender, sequence) once, within a sliding window, so duplicates and replays are
dropped whatever their content. Signing (:class:`Signer`, :class:`Roster`) makes the
sender id believable: a key pair per UAV, one for the world and one for the operator,
made by ``replanner keys``; a node holds its own private key and everyone's public keys.
"""
from __future__ import annotations

from collections import deque

WINDOW = 4096
"""Sequence numbers older than the newest minus this are refused outright."""


class ReplayGuard:
    """Accepts every (sender, sequence) pair once, within a window per sender."""

    def __init__(self, window: int = WINDOW):
        self.window = window
        self._newest: dict[int, int] = {}
        self._seen: dict[int, set] = {}
        self._order: dict[int, deque] = {}

    def fresh(self, sender: int, seq: int) -> bool:
        newest = self._newest.get(sender)
        seen = self._seen.setdefault(sender, set())
        if newest is not None and (seq <= newest - self.window or seq in seen):
            return False
        order = self._order.setdefault(sender, deque())
        seen.add(seq)
        order.append(seq)
        self._newest[sender] = seq if newest is None else max(newest, seq)
        while order and order[0] <= self._newest[sender] - self.window:
            seen.discard(order.popleft())
        return True
