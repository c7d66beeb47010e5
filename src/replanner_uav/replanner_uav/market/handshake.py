"""The handshake of a trade (docs/market.md, section 7): award, then acknowledgement.

The seller's award moves the contract into its escrow; the winner answers every award to
it exactly once, accepting only what its own matching of that round gives it; the seller
is paid on an accepting ack, and takes the contract back on a refusal or on the world's
notice that the winner is lost. Nothing else, no timeout, moves a contract.
"""
from __future__ import annotations

from collections import Counter

from replanner_msgs_py.messages import Ack, Award

from .checks import Terms
from .holdings import Holdings
from .journal import Journal


def answers(ack: Ack, award: Award) -> bool:
    """The ack answers this award, with its terms."""
    return (ack.auction, ack.winner, ack.contract, ack.price, ack.swap) == \
        (award.auction, award.winner, award.contract, award.price, award.swap)


class Handshake:
    """This UAV's open sales (awards in escrow, by auction) and its answers to awards."""

    def __init__(self, terms: Terms, holdings: Holdings, journal: Journal,
                 dropped: Counter):
        self.terms = terms
        self.holdings = holdings
        self.journal = journal
        self.dropped = dropped
        self.open: dict[str, Award] = {}
        """This UAV's awards to another UAV still in escrow, by auction."""
        self.outcome: dict[str, bool] = {}
        """How this UAV's awards of the session closed (accepted or not), by auction."""
        self.trades = 0
        """Sales this UAV made (each raised the pair's estimated utility by ``min_gain``)."""
        self.placements = 0
        """Contracts in trust this UAV placed (with another member, or kept itself)."""
        self.placed_value = 0.0
        """What the contracts placed with this UAV changed its estimated utility by."""

    # -- the seller's side -----------------------------------------------------------------

    def award(self, award: Award) -> None:
        """Send an award; one to another UAV puts the contract into escrow."""
        if award.winner is not None and award.winner != self.terms.uav:
            self.holdings.to_escrow(award.contract, award.trust)
            self.open[award.auction] = award
        self.journal.send(award)

    def sold(self, auction: str) -> bool:
        """The winner accepted this UAV's award of ``auction`` (of the current session)."""
        return self.outcome.get(auction, False)

    def on_ack(self, m: Ack, wire: str = '') -> bool:
        """The winner's answer (``wire``: as its winner signed it); True if it closed a
        sale. An ack that contradicts the award changes nothing."""
        award = self.open.get(m.auction)
        if award is None:
            return False
        if not answers(m, award):
            self.dropped['ack that contradicts the award'] += 1
            return False
        self._close(award, m.accepted, wire)
        return True

    def winners_lost(self, uavs) -> bool:
        """The world counts these UAVs lost: awards to them come back. True if any did."""
        lost = [a for a in self.open.values() if a.winner in set(uavs)]
        for award in lost:
            self._close(award, accepted=False)
        return bool(lost)

    def waiting_for(self, auction: str | None = None) -> set:
        """The winners whose answer is still due (to the award of ``auction``, or any)."""
        return {a.winner for key, a in self.open.items() if auction in (None, key)}

    def resend(self, now: float) -> None:
        """Send every open award again (at most once per retry interval)."""
        for award in list(self.open.values()):
            self.journal.again(award, now)

    def _close(self, award: Award, accepted: bool, wire: str = '') -> None:
        del self.open[award.auction]
        self.outcome[award.auction] = accepted
        if not accepted:
            self.holdings.take_back(award.contract, award.trust, wire)
            return
        swap_poi = None if award.swap is None else self.terms.contract_pois[award.swap]
        self.holdings.settle_sale(award, swap_poi, wire)
        if award.trust:
            self.placements += 1
        else:
            self.trades += 1

    # -- the winner's side -----------------------------------------------------------------

    def answer(self, m: Award, offer_and_quote, matched: bool, can_serve,
               matching: str = '', wire: str = '', sold: str = '') -> Ack:
        """Accept the award the matching gave this UAV, if it carries the terms of its own
        offer and it can still honour it; refuse it otherwise. An award is answered once;
        the answer names the digest of the ``matching`` it was decided by (or why it
        refuses; ``sold``: the acceptance of its own sale, as signed). A purchase is
        unconfirmed until the next round's bid sheets (``wire``: the award as signed)."""
        if self.answered(m):
            return self.journal[(m.auction, Ack)]
        offer, quote = offer_and_quote or (None, None)
        expected = 0.0 if m.trust else getattr(offer, 'price', None)
        if matched and (offer is None or m.price != expected or m.swap != offer.swap):
            self.dropped['award not matching this UAV\'s offer'] += 1
            matched = False
        poi = self.terms.contract_pois[m.contract]
        accepted = matched and self.holdings.can_take(m, poi) and can_serve(poi)
        if accepted:
            self.holdings.buy(m, poi, quote, bid=m.swap is None, wire=wire)
            if m.trust:
                self.placed_value += offer.price
        ack = Ack(m.auction, self.terms.uav, m.seller, m.contract, m.price, accepted, m.swap,
                  m.view, matching, sold)
        self.journal.send(ack)
        return ack

    def answered(self, m: Award) -> bool:
        return (m.auction, Ack) in self.journal

    def refuse(self, m: Award) -> None:
        self.answer(m, None, False, None)

    def answer_late(self, m: Award, now: float) -> None:
        """An award to this UAV for a round it will never match (over, or abandoned): its
        answer again, or a refusal; none to an award of a session its journal forgot (a
        late copy, or a replay): it may have accepted it then, and a refusal now would be
        a second answer for one slot, which a member a session behind still compares."""
        ack = self.journal.get((m.auction, Ack))
        if ack is not None:
            self.journal.again(ack, now)
        elif self.journal.forgot(m.auction):
            self.dropped['award of a session this UAV no longer keeps'] += 1
        else:
            self.refuse(m)
