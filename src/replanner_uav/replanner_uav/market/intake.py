"""Taking in a round's messages (docs/market.md, section 4): each message of the current
round from one of its members is kept in the round, or dropped and counted with the
reason. Which messages reach this point (their round, their view) is section 1's
(:mod:`.agent`); what closes a phase, :mod:`.phases`."""
from __future__ import annotations

from collections import Counter
from dataclasses import replace

from replanner_msgs_py.messages import Ack, Announce, Award, Bids, Claim, Message

from . import checks
from .checks import Terms
from .conduct import Judge
from .handshake import Handshake, answers
from .rounds import Phase, Round, Session


class Intake:
    def __init__(self, terms: Terms, handshake: Handshake, judge: Judge, dropped: Counter):
        self.terms = terms
        self.handshake = handshake
        self.judge = judge
        self.dropped = dropped

    @staticmethod
    def early(r: Round, message: Message) -> bool:
        """An award of the current round that comes before its awards phase waits: it is
        checked against the announcement it awards, which is in by then."""
        return isinstance(message, Award) and r.phase in (Phase.ANNOUNCE, Phase.COLLECT)

    def take(self, s: Session, message: Message, now: float) -> None:
        if isinstance(message, Announce):
            self._announce(s, message)
        elif isinstance(message, Bids):
            self._bids(s, message)
        elif isinstance(message, Award):
            self._award(s.round, message, now)
        elif isinstance(message, Claim):
            self._claim(s, message)

    def _announce(self, s: Session, m: Announce) -> None:
        r = s.round
        known = r.announces.get(m.seller)
        if known is not None and known != m:
            self.dropped['announcement other than the one implied or heard'] += 1
            if m.seller in r.implied:
                self.judge.digests.implied_contradicted(s, r)
        if r.phase is not Phase.ANNOUNCE or known is not None:
            return
        self._keep(r.announces, m.seller, m, checks.announce_problem(self.terms, m))

    def _bids(self, s: Session, m: Bids) -> None:
        r = s.round
        if r.phase not in (Phase.ANNOUNCE, Phase.COLLECT) or m.bidder in r.sheets:
            return
        self._keep(r.sheets, m.bidder, m, checks.sheet_problem(m))
        if m.bidder in r.sheets:
            self.judge.digests.compare_sheets(s, r, (m,))

    def _award(self, r: Round, m: Award, now: float) -> None:
        if r.phase in (Phase.SETTLE, Phase.ABANDONED) or m.seller in r.awards:
            if m.winner == self.terms.uav and (self.handshake.answered(m)
                                               or m.seller not in r.awards):
                self.handshake.answer_late(m, now)   # again, or after it matched the round
            return
        self._keep(r.awards, m.seller, m, checks.award_contradicts(m, r.announces.get(m.seller)))

    @staticmethod
    def _claim(s: Session, m: Claim) -> None:
        if s.round.phase is Phase.ROLL and m.uav not in s.claims:
            s.claims[m.uav] = m         # its contracts exist: checked on the way in

    def settle(self, m: Ack, r: Round | None) -> bool:
        """A winner's answer, for the seller's handshake (``r``: the round it answers, if
        this UAV is there; its seller matched it by now); True if it closed a sale. An
        acceptance naming this UAV's own matching of an award that matching does not give
        its winner is a lie (an honest winner accepts only what its matching gives it), so
        it is taken as a refusal (the others' copy may say refused: the liar signed two
        answers)."""
        if r is not None and r.matched is not None and m.accepted \
                and m.auctioneer == self.terms.uav and m.matching == r.matching \
                and getattr(r.matched.get(m.auctioneer), 'auction', None) != m.auction:
            self.dropped['acceptance of an award its own matching does not give'] += 1
            return self.handshake.on_ack(replace(m, accepted=False))
        return self.handshake.on_ack(m, self.judge.text_of(m))

    @staticmethod
    def ack(r: Round, m: Ack) -> None:
        """The winner's answer to an award of the round being settled, as every member
        hears it."""
        award = r.awards.get(m.auctioneer)
        if award is not None and m.auctioneer not in r.acks and answers(m, award):
            r.acks[m.auctioneer] = m

    def _keep(self, gathered: dict, sender: int, message: Message, problem: str) -> None:
        """Keep a message of the round, or drop it and count why."""
        if problem:
            self.dropped[problem] += 1
        else:
            gathered[sender] = message
