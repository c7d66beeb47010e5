"""A UAV's holdings (docs/market.md, section 3): its own contracts, those it holds in trust,
those in escrow, its capital and payments, and its tour, kept in step by one object.

Nothing else changes them: the market's handshake, its roll call and the UAV's view of the
world (a visit done, a contract no longer needed) all go through these methods, and the
invariant checks read them.
"""
from __future__ import annotations

from typing import Protocol

from replanner_msgs_py.messages import Award, parse_auction


class Valuer(Protocol):
    """What a UAV's contracts are worth to it; see :class:`replanner_uav.tour.TourValuer`."""

    def reservation(self, poi: int) -> float: ...
    def marginal(self, poi: int, quote: tuple[float, float] | None = None,
                 finish_price: float = 0.0) -> float: ...
    def quote(self, poi: int) -> tuple[float, float]: ...
    def can_serve(self, poi: int) -> bool: ...
    def gain(self, poi: int, quote: tuple[float, float] | None = None,
             bid: bool = False) -> None: ...
    def give(self, poi: int) -> None: ...
    def swap_offer(self, poi: int, quote: tuple[float, float], own) -> tuple | None: ...
    def swap_value(self, out: int, poi: int) -> tuple[float, float]: ...
    def rebalance(self) -> None: ...
    def settle(self) -> None: ...


class Holdings:
    """Contracts (contract id -> POI id) own, in trust and in escrow, capital and payments;
    the valuer's tour always holds exactly the POIs of the own contracts."""

    def __init__(self, contracts=None, capital: float = 0.0, valuer: Valuer | None = None):
        self.contracts: dict[int, int] = {}
        """Its own contracts: flown and rewarded."""
        self.trust: dict[int, int] = {}
        """Held for the swarm and placed for nothing: those of lost UAVs, and its own
        that it cannot reach."""
        self.escrow: dict[int, int] = {}
        """Awarded and not yet answered by the winner."""
        self.capital = float(capital)
        self.paid: dict[str, float] = {}
        """Payments it made as a winner, by auction."""
        self.received: dict[str, float] = {}
        """Payments it received as a seller, by auction."""
        self.receipts: dict[str, str] = {}
        """Auction -> the acceptance, as its winner signed it, of each sale it was paid
        for since its last bid sheet (which shows them: docs/market.md, section 13)."""
        self.unconfirmed: dict[str, tuple[Award, str]] = {}
        """Its purchases not yet confirmed, by auction, each with the award's wire text as
        its seller signed it: held like its own, until the next round whose every bid
        sheet it has seen confirms or voids them (docs/market.md, section 7)."""
        self.intakes: dict[str, tuple[Award, str]] = {}
        """Its swaps not yet confirmed (the contracts it took as a seller), by auction, each
        with the acceptance as its winner signed it: held like its own, until the next
        round whose every bid sheet it has seen confirms or voids them (section 7)."""
        self.taken: dict[int, tuple[Award, str]] = {}
        """Contract -> the award of the swap it took the contract in, with the acceptance as
        its winner signed it: its bid sheets show that while it holds the contract (a member
        that bought the contract from that winner in the same round voids its purchase by
        it: section 7)."""
        self.reclaimed: dict[int, tuple[str, ...]] = {}
        """Contract -> the acceptances, as their winner signed them, that voided the swap
        it had sold it in: its bid sheets show them while it holds the contract (a member
        that never saw them would take the winner for its holder, and might buy it)."""
        self.proofs: dict[int, tuple[str, ...]] = {}
        """Contract -> the signed messages that show how it came by it or kept it, where
        it bought it, took it in a swap, had its award of it refused, or had it back from a
        purchase it voided: the award as its seller signed it, the winner's answer as
        signed, or the seller's two versions of the award. Its bid sheets show these for
        what they offer, so that a member whose record missed that trade (or heard the
        winner sign two answers) does not take it for a liar (docs/market.md, section
        13)."""
        self.claimed: tuple[tuple[int, int], frozenset] | None = None
        """(session, view) of the last roll call its holdings went by, and what it
        answered for then (a void takes back no contract the caller may have adopted)."""
        self.valuer = valuer
        for contract, poi in dict(contracts or {}).items():   # in the order given
            self._own(contract, poi)

    def held(self, in_trust: bool) -> dict[int, int]:
        """Its contracts in trust, or its own."""
        return self.trust if in_trust else self.contracts

    def holds_poi(self, poi: int) -> bool:
        return poi in self.contracts.values()

    def answers_for(self) -> tuple[int, ...]:
        """Everything it answers for in a roll call: own, in trust and in escrow."""
        return tuple(sorted({*self.contracts, *self.trust, *self.escrow}))

    def claim(self, session: int, view: int) -> tuple[int, ...]:
        """What it answers for in the roll call of (``session``, ``view``), noted."""
        self.claimed = (session, view), frozenset(self.answers_for())
        return tuple(sorted(self.claimed[1]))

    def _may_take_back(self, award: Award, contract: int) -> bool:
        """A void may take ``contract`` back unless a roll call since ``award``'s trade
        went by holdings without it (its caller may have adopted it as an orphan)."""
        if self.claimed is None:
            return True
        when, held = self.claimed
        return when <= (parse_auction(award.auction)[0], award.view) or contract in held

    # -- the UAV's own view ------------------------------------------------------------------

    def deal(self, contracts: dict[int, int]) -> None:
        """Its share of the initial deal."""
        for contract, poi in sorted(contracts.items()):
            self._own(contract, poi)

    def drop_needless(self, needed) -> None:
        """The world's tick: a contract whose POI ``needed(poi)`` is False (visited by this
        UAV, or needing no more visits) is fulfilled, or nobody's to fly; it is dropped."""
        for contract, poi in list(self.contracts.items()):
            if not needed(poi, own=True):
                del self.contracts[contract]
                self._tour_without(poi)
        for contract, poi in list(self.trust.items()):
            if not needed(poi, own=False):
                del self.trust[contract]

    def entrust(self, contract: int) -> int:
        """One of its own that it cannot reach goes into its trust; returns the POI."""
        poi = self.contracts.pop(contract)
        self.trust[contract] = poi
        self._tour_without(poi)
        return poi

    def adopt(self, orphans: dict[int, int]) -> None:
        """A roll call it called: contracts no live member holds go into its trust."""
        self.trust.update(orphans)

    def release(self) -> None:
        """The world counts this UAV lost: the others re-place everything it held."""
        for poi in list(self.contracts.values()):
            self._tour_without(poi)
        self.contracts.clear()
        self.trust.clear()
        self.escrow.clear()
        self.unconfirmed.clear()
        self.intakes.clear()
        self.taken.clear()
        self.claimed = None
        self.reclaimed.clear()
        self.proofs.clear()
        self.receipts.clear()

    # -- the handshake (docs/market.md, section 7) ------------------------------------------

    def to_escrow(self, contract: int, from_trust: bool) -> None:
        """Its award names another UAV: the contract waits in escrow for the answer."""
        self.escrow[contract] = self.held(from_trust).pop(contract)

    def take_back(self, contract: int, to_trust: bool, wire: str = '') -> None:
        """Its award was refused, unmatched, or its winner is lost (the tour still has
        the POI: it was never given away; ``wire``: the refusal as its winner signed
        it)."""
        self.held(to_trust)[contract] = self.escrow.pop(contract)
        if wire:
            self.proofs[contract] = (wire,)

    def settle_sale(self, award: Award, swap_poi: int | None, wire: str = '') -> None:
        """The winner accepted: the contract leaves escrow; a sale is paid, and a swap's
        contract comes in (a placement in trust is for nothing; ``wire``: the acceptance
        as its winner signed it)."""
        poi = self.escrow.pop(award.contract)
        self.taken.pop(award.contract, None)
        if award.trust:
            return
        self.capital += award.price
        self.received[award.auction] = award.price
        if wire and award.price > 0:
            self.receipts[award.auction] = wire
        self._tour_without(poi)
        if award.swap is not None:
            self._own(award.swap, swap_poi)
            self.proofs[award.swap] = (wire,)
            self.intakes[award.auction] = (award, wire)
            self.taken[award.swap] = (award, wire)

    def buy(self, award: Award, poi: int, quote, bid: bool, wire: str = '') -> None:
        """It accepted an award: it takes the contract (where it bid for it), pays, and
        hands over the swap's contract; the purchase is unconfirmed until the next round's
        bid sheets (``wire``: the award as its seller signed it)."""
        if award.swap is not None:
            self._tour_without(self.contracts.pop(award.swap))
        self.contracts[award.contract] = poi
        self.capital -= award.price
        self.paid[award.auction] = award.price
        self.unconfirmed[award.auction] = (award, wire)
        self.proofs[award.contract] = (wire,)
        if self.valuer is not None:
            self.valuer.gain(poi, quote, bid=bid)

    def void(self, auction: str, swap_poi: int | None, versions=()) -> Award:
        """An unconfirmed purchase whose seller signed another award of the lot, which
        another member may have accepted: undone as if refused. The contract goes (unless
        a visit fulfilled it meanwhile), the price comes back, the swap's contract
        returns (``versions``: the seller's signed awards of the lot that show why)."""
        award, wire = self.unconfirmed.pop(auction)
        self.capital += award.price
        self.paid.pop(auction, None)
        self._undo(award, award.contract, award.swap, swap_poi, (wire, *versions))
        return award

    def void_intake(self, auction: str, poi: int, versions=()) -> Award:
        """An unconfirmed swap whose winner signed another member an acceptance of the same
        round, which may give that member the same contract: undone as if refused. The
        swap's contract goes, the contract sold and the price come back (``poi``: the
        contract sold's; ``versions``: the winner's acceptances that show why), unless
        the sale of it stands (a roll call went by without it: then it stays paid)."""
        award, wire = self.intakes.pop(auction)
        self.taken.pop(award.swap, None)
        if self._undo(award, award.swap, award.contract, poi, (wire, *versions)):
            self.reclaimed[award.contract] = self.proofs[award.contract]
            self.capital -= award.price
            self.received.pop(auction, None)
            self.receipts.pop(auction, None)
        return award

    def _undo(self, award: Award, out: int, back: int | None, back_poi: int | None,
              texts: tuple) -> bool:
        """One party's side of a void trade: contract ``out`` goes (unless a visit
        fulfilled it meanwhile; its proof stays, to show why it was offered), and
        ``back``, the one it gave, returns with ``texts`` (the signed messages that show
        why) as its proof, unless a roll call went by without it (:meth:`_may_take_back`).
        True if it returned."""
        poi = self.contracts.pop(out, None)
        if poi is not None:
            self._tour_without(poi)
        if back is None or not self._may_take_back(award, back):
            return False
        self._own(back, back_poi)
        self.proofs[back] = tuple(dict.fromkeys(texts))
        return True

    def shown_receipts(self) -> tuple[str, ...]:
        """The acceptances a bid sheet shows: of its sales since its last sheet (see
        ``receipts``), and, while it holds the contract, of the swap it took it in (see
        ``taken``) and of those that voided the swap it had sold it in (``reclaimed``)."""
        held = self.answers_for()
        return tuple(sorted({*self.receipts.values(),
                             *(wire for c, (_, wire) in self.taken.items() if c in held and wire),
                             *(t for c, texts in self.reclaimed.items() if c in held
                               for t in texts)}))

    def take_receipts(self) -> tuple[str, ...]:
        """What the bid sheet being made shows (:meth:`shown_receipts`); the sales are then
        shown, and the next sheet shows them no more."""
        shown = self.shown_receipts()
        self.receipts.clear()
        return shown

    def shown(self, contracts) -> tuple[str, ...]:
        """How it came by ``contracts`` (see ``proofs``): what it offers this round, held
        when it announced them (a purchase it voided since still shows why it offered)."""
        return tuple(sorted({text for c in contracts for text in self.proofs.get(c, ())
                             if text}))

    def keep_placed(self, contract: int) -> None:
        """A contract in trust that it placed with itself becomes its own."""
        poi = self.trust.pop(contract)
        self.contracts[contract] = poi
        if self.valuer is not None:
            self.valuer.gain(poi, None, bid=True)

    def can_take(self, award: Award, poi: int) -> bool:
        """It can still honour an award: not holding that POI, enough capital, the swap's
        contract still its own."""
        return (not self.holds_poi(poi) and self.capital >= award.price
                and (award.swap is None or award.swap in self.contracts))

    # -- the tour ----------------------------------------------------------------------------

    def _own(self, contract: int, poi: int) -> None:
        self.contracts[contract] = poi
        if self.valuer is not None:
            self.valuer.gain(poi)

    def _tour_without(self, poi: int) -> None:
        if self.valuer is not None and poi in self.valuer.tour.order:
            self.valuer.give(poi)
