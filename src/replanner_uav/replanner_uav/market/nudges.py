"""Answering a nudge (docs/market.md, section 9): a peer waits for what this UAV sent
about an auction, or for what a UAV whose session is over never sent there."""
from __future__ import annotations

import math

from replanner_msgs_py.messages import Announce, Bids, Claim, Nudge, parse_auction

from .checks import Terms
from .holdings import Holdings
from .journal import Journal
from .phases import Rounds


class NudgeAnswers:
    """What this UAV sends a peer that nudges it."""

    def __init__(self, terms: Terms, journal: Journal, rounds: Rounds, holdings: Holdings):
        self.terms = terms
        self.journal = journal
        self.rounds = rounds
        self.holdings = holdings
        self._passed: dict[int, float] = {}
        """When this UAV, its session over, last answered each peer's nudge with new
        messages."""

    def answer(self, m: Nudge, session: int, index: int, now: float) -> None:
        """A peer waits for what this UAV sent about an auction: send it again. About a
        round this UAV has not reached, it sends again what it sent in its own round (the
        peer hears that it is alive and behind). A UAV whose session is over passes the
        round (:meth:`_pass`)."""
        sent = self.journal.about(m.auction)
        for message in sent:
            self.journal.again(message, now)
        s = self.rounds.session
        if m.waiting:
            self.rounds.judge.digests.nudged(m, session, index)
        if session != s.id or index < s.round.index:
            return
        if not s.done:
            if index > s.round.index:
                for message in self.journal.about(self.rounds.auction(s.round.index)):
                    self.journal.again(message, now)
            return
        if index > s.round.index or m.waiting == 'bids':
            self._pass(m, session, index, {type(message) for message in sent}, now)

    def _pass(self, m: Nudge, session: int, index: int, sent: set, now: float) -> None:
        """Pass a round of a session that is over for this UAV: an empty announcement and
        sheet, whichever it never sent there (in its own last round, the sheet a peer
        waits for: it may have ended the session on announcements the peer heard
        otherwise), or its claim to a roll call. New messages, so at most once per retry
        interval for each peer (a member with a key cannot make it send without bound by
        nudging about rounds to come). The sheet names its unconfirmed purchases, like
        any (section 7)."""
        if now - self._passed.get(m.uav, -math.inf) < self.terms.config.retry_interval:
            return
        uav, n = self.terms.uav, self.terms.n_uavs
        slot = parse_auction(m.auction)[1] % n
        view = self.terms.view_of(index)
        if slot == uav and not {Announce, Bids} <= sent:
            self._passed[m.uav] = now
            if Announce not in sent:
                self.journal.send(Announce(m.auction, session, index * n + slot, uav,
                                           view=view))
            # Its unconfirmed trades too: the peer's sheets confirm its own by them.
            self.journal.send(Bids(m.auction, uav, (), view,
                                   bought=self.rounds.purchases.named(),
                                   received=self.holdings.shown_receipts()))
        elif slot == m.uav and self.rounds.session.roll and index == self.terms.first_round(view):
            self._passed[m.uav] = now
            self.journal.send(Claim(m.auction, uav, slot, self.holdings.claim(session, view),
                                    view))
