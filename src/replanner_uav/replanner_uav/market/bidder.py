"""The bidder's side of a round (docs/market.md, section 6): one bid sheet, every offer
priced on the tour at the start of the round."""
from __future__ import annotations

from replanner_msgs_py.messages import Announce, Bids, Lot, Offer

from .checks import Terms
from .holdings import Holdings
from .rounds import Round, Session


class Bidder:
    def __init__(self, terms: Terms, holdings: Holdings):
        self.terms = terms
        self.holdings = holdings

    @property
    def valuer(self):
        return self.holdings.valuer

    def sheet(self, s: Session, r: Round, selling: dict[int, Announce], auction: str,
              ledger: str, heard: str, caught=(), bought=()) -> Bids:
        """This UAV's offers for the lots of every other seller of the round but those it
        ``caught`` breaking the rules (kept in ``r.offers`` for checking the awards), naming
        the digest of its ``ledger``, its unconfirmed purchases (``bought``) and how it came
        by what it offers (its lots and its swaps' contracts, where it bought them), and the
        acceptances of its sales since its last sheet and of its swaps not yet confirmed
        (:meth:`Holdings.shown_receipts`)."""
        offers = [self._offer(s, r, a, lot) for u, a in sorted(selling.items())
                  if u != self.terms.uav and u not in caught for lot in a.lots]
        offers = tuple(o for o in offers if o is not None)
        offered = {*r.lots, *(o.swap for o in offers if o.swap is not None)}
        return Bids(auction, self.terms.uav, offers, r.view, ledger, heard, r.answered,
                    tuple(bought), self.holdings.shown(offered), self.holdings.take_receipts())

    def _offer(self, s: Session, r: Round, a: Announce, lot: Lot) -> Offer | None:
        """This UAV's offer for an announced lot; None if it cannot or would not buy it."""
        quote = None if lot.finish is None else (lot.finish, lot.finish_without)
        if s.moves[lot.contract] >= len(s.members) or self.holdings.holds_poi(lot.poi) \
                or not self.valuer.can_serve(lot.poi) \
                or not a.trust and not r.tradable(lot.contract):
            return None
        price = self._bid(lot.poi, quote, a.trust, a.stage)
        offer = Offer(a.seller, lot.contract, price) if price is not None \
            else self._swap_offer(s, r, a, lot, quote)
        if offer is not None:
            r.offers[(a.seller, lot.contract)] = (offer, quote)
        return offer

    def _bid(self, poi: int, quote, trust: bool, stage: int) -> float | None:
        """Its price for a POI it can serve and does not hold: its marginal value (with the
        finish priced as the seller's stage says), capped by its capital; for a contract
        in trust (paid nothing, and someone must serve it) even a loss, which ranks the
        offers."""
        config = self.terms.config
        finish_price = config.rebalance_price if stage else config.makespan_price
        price = self.valuer.marginal(poi, quote, finish_price)
        if trust:       # paid nothing: the price only ranks the offers
            return round(float(max(min(price, self.holdings.capital),
                                   -self.terms.max_price)), 6)
        price = self._affordable(price)
        return price if price > 0 else None     # capped by a capital spent, no offer

    def _affordable(self, price: float) -> float:
        """The price as a message carries it (6 decimals), capped by the capital: rounding
        must not lift it above the capital, or the bidder could not honour its own offer
        (and every member would see it bid more than it has)."""
        capital = self.holdings.capital
        price = round(float(min(price, capital)), 6)
        while price > capital:
            price = round(price - 1e-6, 6)
        return price

    def _swap_offer(self, s: Session, r: Round, a: Announce, lot: Lot,
                    quote) -> Offer | None:
        """In a rebalancing stage, a member that would not buy the contract outright may
        offer one of its own for it, if the exchange brings the pair's later finish forward
        (the seller weighs that, knowing both sides). It may be the one it auctions itself
        this round: the matching makes only one of the two trades."""
        if a.stage != 1 or a.trust or quote is None:
            return None
        own = {poi: c for c, poi in sorted(self.holdings.contracts.items())
               if s.moves[c] < len(s.members) and r.tradable(c)}
        found = self.valuer.swap_offer(lot.poi, quote, list(own))
        if found is None:
            return None
        out, value, finish, after = found
        price = self._affordable(value)
        return Offer(a.seller, lot.contract, price, own[out], round(finish, 6), round(after, 6))
