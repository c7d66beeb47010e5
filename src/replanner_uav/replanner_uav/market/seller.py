"""The seller's side of a round (docs/market.md, section 5): what it offers, and to whom it
awards."""
from __future__ import annotations

from replanner_msgs_py.messages import Award, Lot

from . import checks
from .checks import Terms
from .holdings import Holdings
from .rounds import Round, Session

OPEN_SWAP = 'swap offered of a contract whose holding the record leaves contested'
"""Under which a seller counts the swaps it does not take (``dropped``): a contract whose
holding a member's conflicting signed messages left open (a liar's two trades of one
round, say) may be another member's, which may sell it in the same round (docs/market.md,
section 13)."""


class Seller:
    def __init__(self, terms: Terms, holdings: Holdings, events: list):
        self.terms = terms
        self.holdings = holdings
        self.events = events
        self.unplaced: set[int] = set()
        """Contracts in trust that no member could take (reported once)."""

    @property
    def valuer(self):
        return self.holdings.valuer

    def lots(self, s: Session) -> tuple[dict[int, Lot], bool]:
        """What this UAV offers this round, and whether in trust: its contracts in trust
        not offered since the last trade, or else its own such contracts not offered since
        the last trade that can still move this stage (the matching may give one to a
        winner that never takes it: a seller does not offer it for ever). Contracts in
        trust go for nothing, with no finish steps (bidders bid their own gain)."""
        lots = {c: Lot(c, poi) for c, poi in sorted(self.holdings.trust.items())
                if c not in s.tested}
        if lots:
            return lots, True
        for c, poi in sorted(self.holdings.contracts.items()):
            if c not in s.tested and s.moves[c] < len(s.members):
                finish, without = (round(f, 6) for f in self.valuer.quote(poi))
                reserve = round(float(self.valuer.reservation(poi)), 6)
                lots[c] = Lot(c, poi, finish, without, reserve)
        return lots, False

    def held(self, r: Round, contract: int) -> bool:
        """The lot is still this UAV's to award (its implied lots could, in principle,
        name one it no longer holds: that lot gets no award)."""
        return contract in self.holdings.held(r.trust)

    def offers(self, r: Round, stage: int, caught, dropped) -> list:
        """(bidder, offer) for this UAV's lots of the round, from members it has not
        ``caught`` breaking the rules, that fit the lots (the others dropped and counted in
        ``dropped``), for lots it still holds."""
        fitting = []
        for bidder, sheet in sorted(r.sheets.items()):
            if bidder in caught:
                continue
            for offer in (o for o in sheet.offers if o.seller == self.terms.uav):
                problem = checks.offer_problem(self.terms, offer, r.lots, r.trust, stage) or (
                    OPEN_SWAP if offer.swap is not None and not r.tradable(offer.swap) else '')
                if problem:
                    dropped[problem] += 1
                elif self.held(r, offer.contract):
                    fitting.append((bidder, offer))
        return fitting

    def decide(self, r: Round, offers, awarding: bool, auction: str) -> Award:
        """This UAV's award of the round (``offers``: (bidder, offer) that fit, for lots it
        still holds). A seller that does not award (``awarding`` False) names no winner
        and sends nothing."""
        first = min(r.lots)
        if not awarding:
            return Award(auction, self.terms.uav, first, None, 0.0, view=r.view)
        if r.trust:
            contract, winner, gain = self._placement(r, offers)
            return Award(auction, self.terms.uav, first if contract is None else contract,
                         winner, 0.0, None, round(float(gain), 6), True, r.view)
        gains = [(self._surplus(r, o), -o.contract, -b, o) for b, o in offers]
        best = max((g for g in gains if g[0] is not None), default=None, key=lambda g: g[:3])
        if best is None or best[0] <= self.terms.config.min_gain:
            return Award(auction, self.terms.uav, first, None, 0.0, view=r.view)
        gain, _, bidder, offer = best
        return Award(auction, self.terms.uav, offer.contract, -bidder, offer.price, offer.swap,
                     round(float(gain), 6), False, r.view)

    def _surplus(self, r: Round, m) -> float | None:
        """What the pair gains by the offer: a sale, its price over what the contract is
        worth to this UAV; a swap, its price plus what the exchange changes this UAV's
        utility by plus the pair's later finish brought forward, at the rebalancing price
        (None: a swap this UAV cannot take)."""
        if m.swap is None:
            return m.price - r.lots[m.contract].reserve
        poi = self.terms.contract_pois[m.swap]
        if self.holdings.holds_poi(poi) or not self.valuer.can_serve(poi) \
                or self.holdings.capital < -m.price:
            return None
        lot = r.lots[m.contract]
        change, after = self.valuer.swap_value(lot.poi, poi)
        forward = max(lot.finish, m.finish) - max(after, m.finish_after)
        return m.price + change + self.terms.config.rebalance_price * forward

    def _placement(self, r: Round, offers) -> tuple[int | None, int | None, float]:
        """A contract in trust goes, for nothing, to whoever values it most, this UAV
        included (of the lots, the placement valued most; ties to the lower contract, then
        to this UAV, then to the lower bidder); with no offer this UAV keeps one if it can,
        whatever it is worth (someone must fly there), or else keeps them in trust:
        (contract, winner, value), or (None, None, 0) for no placement."""
        n = self.terms.n_uavs
        takers = [(o.price, -o.contract, -b) for b, o in offers]
        for contract, lot in r.lots.items():
            if not self.holdings.holds_poi(lot.poi) and self.valuer.can_serve(lot.poi):
                own = max(self.valuer.marginal(lot.poi), -self.terms.max_price)
                takers.append((own, -contract, n))
            elif contract not in self.unplaced and not any(o.contract == contract
                                                           for _, o in offers):
                self.unplaced.add(contract)
                self.events.append(('warning', f'contract {contract} (POI {lot.poi}): no '
                                               'member can reach it in time; it stays '
                                               'unserved unless a UAV joins that can'))
        if not takers:
            return None, None, 0.0
        value, contract, taker = max(takers)
        return -contract, self.terms.uav if taker == n else -taker, value
