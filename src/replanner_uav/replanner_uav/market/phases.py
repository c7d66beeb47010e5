"""A session's rounds as a phase machine (docs/market.md, sections 4 and 10): what each
phase waits for, what closes it, and how a stage and the session end. The agent
(:mod:`.agent`) feeds it the messages of the current round and tells it of view changes."""
from __future__ import annotations

from collections import Counter

from replanner_msgs_py.messages import Ack, Announce, Award, Claim, Message, auction_id

from .bidder import Bidder
from .checks import Terms
from .conduct import CAUGHT_SELLER, NOT_THE_SELLERS, REFUSED_UNHELD, SOLD, Judge
from .digests import answers_digest
from .handshake import Handshake
from .holdings import Holdings
from .intake import Intake
from .journal import Journal
from .ledger import Ledger
from .purchases import VOIDED, Purchases
from .roll import adopt_orphans
from .rounds import (UNMATCHED, Phase, Round, Session, awarded, awarding_sellers, implied,
                     match, sales, unanswered)
from .seller import Seller


class Rounds:
    """This UAV's session and the round it is in."""

    def __init__(self, terms: Terms, holdings: Holdings, journal: Journal,
                 handshake: Handshake, ledger: Ledger, events: list, dropped: Counter):
        self.terms = terms
        self.ledger = ledger
        self.uav, self.n_uavs, self.config = terms.uav, terms.n_uavs, terms.config
        self.holdings = holdings
        self.journal = journal
        self.handshake = handshake
        self.events = events
        self.dropped = dropped
        self.seller = Seller(terms, holdings, events)
        self.bidder = Bidder(terms, holdings)
        self.judge = Judge(terms, ledger, journal, events, dropped)
        self.intake = Intake(terms, handshake, self.judge, dropped)
        self.purchases = Purchases(terms, holdings, self.judge, ledger, dropped, lambda: (
            self.session.id, self.session.round.index) if self.session.round else None)
        self.session: Session | None = None
        self.auctions = 0
        self.stale_implied = 0
        """Implied announcements that differed from what this UAV would have announced
        (invariant I5: never)."""
        self.abandoned = 0
        """Rounds this UAV abandoned at a view change."""
        self.played = 0
        """Trading rounds this UAV began, in every session and view."""

    @property
    def active(self) -> bool:
        return self.session is not None and not self.session.done

    # -- a session's first round in a view (section 1) -------------------------------------

    def open(self, now: float) -> None:
        """The session's first round in its view: the roll call, or the first trading round."""
        s = self.session
        base = self.terms.first_round(s.view)
        s.round = None
        if not s.roll:
            self._start_round(base, now)
            return
        caller = min(s.members)
        if caller == self.uav:
            s.claims = {}
            s.round = Round(base, s.view, frozenset(s.members), Phase.ROLL)
            self._set_phase(Phase.ROLL, now)
            self.journal.send(Announce(self.auction(base), s.id, self.turn(base), self.uav,
                                       roll=True, view=s.view))
        else:
            self.journal.send(Claim(self.auction(base, caller), self.uav, caller,
                                    self.holdings.claim(s.id, s.view), s.view))
            self._start_round(base + 1, now)

    def abandon(self, now: float) -> None:
        """A view change before this UAV matched its round: it refuses every award of the
        round it holds (it will never match it), and once its own is answered (its
        holdings change only by matchings) starts again in the new view."""
        r = self.session.round
        self.abandoned += 1
        for award in sorted(r.awards.values(), key=lambda a: a.seller):
            if award.winner == self.uav and award.seller != self.uav:
                self.handshake.refuse(award)
        self._set_phase(Phase.ABANDONED, now)

    def restart(self, now: float) -> None:
        s = self.session
        s.stage, s.converged = 0, False
        s.clear_offers(anew=True)
        self.holdings.valuer.settle()
        self.open(now)

    # -- taking in the round's messages (section 4) ----------------------------------------

    def take(self, message: Message, now: float) -> None:
        """A message of the current round, from one of its members."""
        self.intake.take(self.session, message, now)
        self.advance(now)

    def on_ack(self, m: Ack, session: int, index: int, now: float) -> str:
        """A winner's answer, which every member hears and keeps for the round; the
        seller's handshake takes its own. 'wait' while this UAV has not matched its round
        (a seller settles by its matching: section 7)."""
        s = self.session
        if s is None or session > s.id:
            return 'wait'
        current = session == s.id and not s.done and index >= s.round.index
        if current and (index > s.round.index or s.round.phase in UNMATCHED):
            return 'wait'
        closed = self.intake.settle(m, s.round if current else None)
        if current and s.round.phase is Phase.SETTLE:
            self.intake.ack(s.round, m)
            closed = True
        if closed:
            self.advance(now)
        return 'done'

    # -- the round's phases (section 4) ----------------------------------------------------

    def waiting_for(self) -> set:
        """The members whose part the current phase still needs."""
        s, r = self.session, self.session.round
        others = r.members - {self.uav}
        if r.phase is Phase.ROLL:
            return others - set(s.claims)
        if r.phase is Phase.ANNOUNCE:
            return others - set(r.announces)
        if r.phase is Phase.COLLECT:
            return others - set(r.sheets)
        if r.phase is Phase.AWARDS:
            return r.awarding - {self.uav} - set(r.awards)
        if r.phase is Phase.SETTLE:
            own = self.handshake.waiting_for(self.auction(r.index))
            if r.purchase is not None:
                return own      # then this UAV answers its purchase, and hears the rest
            return own | {a.winner for a in unanswered(s, self.uav)}
        return self.handshake.waiting_for()         # abandoned

    def advance(self, now: float) -> None:
        while self.active and not self.waiting_for():
            self._close_phase(now)

    def _close_phase(self, now: float) -> None:
        """Go on to the next phase with what the current one gathered."""
        close = {Phase.ROLL: self._close_roll, Phase.ANNOUNCE: self._close_announcements,
                 Phase.COLLECT: self._close_collection, Phase.AWARDS: self._close_awards,
                 Phase.SETTLE: self._close_round, Phase.ABANDONED: self.restart}
        close[self.session.round.phase](now)

    def _set_phase(self, phase: Phase, now: float) -> None:
        s = self.session
        s.round.phase, s.started = phase, now
        s.retry_gap = self.config.retry_interval
        s.retry_at = now + s.retry_gap

    def _start_round(self, index: int, now: float) -> None:
        s = self.session
        if s.round is not None and s.round.view != s.view:
            self.restart(now)          # the view changed while the last round settled
            return
        previous = s.round
        s.round = Round(index, s.view, frozenset(s.members))
        self.played += 1
        if index - self.terms.first_round(s.view) >= self.config.max_rounds:
            self._end_session(converged=False, now=now)
            return
        s.round.answered = answers_digest(previous, s.round)
        s.round.implied = implied(previous, s.round, s, self.n_uavs)
        s.round.announces.update(s.round.implied)
        self._set_phase(Phase.ANNOUNCE, now)
        self._announce()

    def _close_roll(self, now: float) -> None:
        adopt_orphans(self.session, self.holdings, self.terms.contract_pois, self.events)
        self._start_round(self.session.round.index + 1, now)

    def _announce(self) -> None:
        """Announce this UAV's lots; an announcement the others can tell (``implied``) is
        not sent, only kept for a peer that asks."""
        s, r = self.session, self.session.round
        told = r.announces.get(self.uav)
        r.lots, r.trust = self.seller.lots(s)
        s.tested.update(r.lots)
        self.auctions += bool(r.lots)
        own = Announce(self.auction(r.index), s.id, self.turn(r.index), self.uav,
                       tuple(r.lots.values()), r.trust, False, s.stage, r.view)
        if told is None:
            r.announces[self.uav] = own
            self.journal.send(own)
            return
        if told != own:
            # Invariant I5 says never but under a liar; then the implied lots are what
            # every member goes by, this UAV too: it offered them.
            self.stale_implied += 1
            r.lots, r.trust = {lot.contract: lot for lot in told.lots}, False
            s.tested.update(r.lots)
        self.journal.keep(told)

    def _close_announcements(self, now: float) -> None:
        """Every member announced: a round with no sale ends the stage; otherwise this UAV
        sends its bid sheet."""
        s, r = self.session, self.session.round
        heard = self.judge.announcements(s, r)
        s.note_full(r.announces)
        selling = sales(r)
        if not selling:
            self._end_stage(now)
            return
        sheet = self.bidder.sheet(s, r, selling, self.auction(r.index),
                                  self.judge.record(s, r), heard, self.judge.caught,
                                  self.purchases.named())
        r.sheets[self.uav] = sheet
        self.journal.send(sheet)
        self.judge.digests.compare_sheets(s, r)
        self._set_phase(Phase.COLLECT, now)

    def _end_stage(self, now: float) -> None:
        """Nothing more to trade in this stage: rebalance next, or end the session."""
        s = self.session
        if s.stage == 0 and self.config.rebalance_price > 0:
            s.stage = 1
            s.clear_offers(anew=True)
            self.holdings.valuer.rebalance()
            self._start_round(s.round.index + 1, now)
        else:
            self._end_session(converged=True, now=now)

    def _close_collection(self, now: float) -> None:
        """Every member's bid sheet is in: check them and the announcements against the
        ledger (section 13), then award a lot, if this UAV is one of the sellers that do."""
        r = self.session.round
        self.purchases.sheets_in(r.sheets)
        self.judge.digests.sheets_in(self.session, r)
        self.judge.offers(self.session, r)
        self.purchases.confirm(r.sheets)
        r.awarding = awarding_sellers(r, self.config.min_gain)
        if self.uav in sales(r):
            offers = self.seller.offers(r, self.session.stage, self.judge.caught, self.dropped)
            award = self.seller.decide(r, offers, self.uav in r.awarding,
                                       self.auction(r.index))
            r.award = r.awards[self.uav] = award
            if self.uav in r.awarding:
                self.handshake.award(award)
            else:
                del r.awards[self.uav]      # it sends nothing: no offer could clear
        self._set_phase(Phase.AWARDS, now)

    def _close_awards(self, now: float) -> None:
        """Every awarding seller's award is in: match them and answer the awards to this
        UAV. Its own award waits for its winner's answer, even one the matching leaves out
        (a member that signs two messages for one slot can make two honest members match
        differently: only the winner's answer is evidence), and a purchase the matching
        gives this UAV while that award is open waits for it too."""
        r = self.session.round
        awards = [a for u, a in sorted(r.awards.items()) if u in r.awarding]
        r.matched = match(awards)
        self.judge.digests.matched(self.session, r)
        own = r.award
        if own is not None and own.winner == self.uav and r.matched.get(self.uav) == own:
            self.holdings.keep_placed(own.contract)
            self.handshake.placements += 1
            self.handshake.placed_value += own.gain
        for award in awards:
            if award.winner == self.uav and award.seller != self.uav:
                matched = r.matched.get(award.seller) == award
                if matched and own is not None and own.auction in self.handshake.open:
                    r.purchase = award
                else:
                    self._answer(award, matched)
        for seller, award in sorted(r.awards.items()):
            if seller not in r.awarding and award.winner == self.uav:
                self.handshake.refuse(award)    # a seller that was not to award
        self._set_phase(Phase.SETTLE, now)

    def _answer(self, award: Award, matched: bool, sold: Ack | None = None) -> None:
        """Answer an award by the round's matching, or refuse naming why (nobody counts
        that a breach): a seller this UAV caught, a swap of a contract it voided, a
        purchase of a round it sold in (``sold``: the acceptance, shown as signed)."""
        r = self.session.round
        excuse = CAUGHT_SELLER if award.seller in self.judge.caught else \
            VOIDED if self.purchases.cannot_honour(award, self.session) else \
            NOT_THE_SELLERS if not self.judge.may_sell(self.session, r, award) else \
            SOLD if sold is not None else ''
        if excuse == NOT_THE_SELLERS:
            self.dropped[REFUSED_UNHELD] += 1
        ack = self.handshake.answer(award, r.offers.get((award.seller, award.contract)),
                                    matched and not excuse, self.holdings.valuer.can_serve,
                                    excuse or r.matching, self.judge.text_of(award),
                                    self.judge.text_of(sold) if excuse == SOLD else '')
        r.acks[award.seller] = ack

    def _close_round(self, now: float) -> None:
        """Every award of the round is answered: a purchase that waited for this UAV's own
        is accepted if that was refused, refused if it sold. Only trades that happened open
        the offers again: a member that refuses what it wins cannot keep a stage going."""
        s, r = self.session, self.session.round
        if r.purchase is not None:
            sold = self.handshake.sold(r.award.auction)
            self._answer(r.purchase, not sold, r.acks.get(self.uav) if sold else None)
            r.purchase = None
            if self.waiting_for():
                return
        self.judge.answers(s, r, awarded(r))
        s.note_trades(r)
        self.ledger.placed(r.traded.values())
        self._start_round(r.index + 1, now)

    def _end_session(self, converged: bool, now: float) -> None:
        """No award of this UAV's is in escrow now: each round's was answered before the
        next began, and an abandoned round's before the new view's first (section 7)."""
        s = self.session
        s.done, s.converged = True, converged
        self.holdings.valuer.settle()

    def auction(self, index: int, owner: int | None = None) -> str:
        return auction_id(self.session.id, self.turn(index, owner))

    def turn(self, index: int, owner: int | None = None) -> int:
        return index * self.n_uavs + (self.uav if owner is None else owner)
