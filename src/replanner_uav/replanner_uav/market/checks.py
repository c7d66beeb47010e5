"""What a member checks before it takes a message in (docs/market.md, sections 2 to 8):
each function returns why a message cannot be what it says, '' when it can. A message
that fails is dropped and counted by that reason; nothing it carries is kept."""
from __future__ import annotations

from dataclasses import dataclass

from replanner_msgs_py.messages import (Ack, Announce, Award, Bids, Claim, Evidence, Message,
                                        Offer, parse_auction)

from ..config import MarketConfig


@dataclass(frozen=True)
class Terms:
    """What every member of a mission knows alike: the UAVs, the contracts, the horizon
    and the market's settings."""

    uav: int
    n_uavs: int
    contract_pois: tuple
    horizon: int
    config: MarketConfig

    @property
    def max_price(self) -> float:
        """No UAV can pay more than all the money there is."""
        return self.n_uavs * self.config.capital

    def view_of(self, index: int) -> int:
        """The view a round index belongs to (rounds of view v start at v * max_rounds)."""
        return index // self.config.max_rounds

    def first_round(self, view: int) -> int:
        """The index of a view's first round (its roll call, in a session with one)."""
        return view * self.config.max_rounds

    def price_possible(self, price: float, signed: bool) -> bool:
        """No price beyond all the money there is; below zero only where a price may be
        negative (a contract in trust, a swap)."""
        return (-self.max_price if signed else 0) <= price <= self.max_price

    def is_contract(self, contract: int | None) -> bool:
        return contract is not None and 0 <= contract < len(self.contract_pois)


def message_problem(terms: Terms, message: Message) -> str:
    """What is wrong with a market message whatever the state ('' if nothing)."""
    if not 0 <= message.sender < terms.n_uavs:
        return 'sender that is not a UAV'
    where = parse_auction(message.auction)
    if where is None:
        return 'malformed auction id'
    return address_problem(message, where[1] % terms.n_uavs) \
        or view_problem(terms, message, where[1] // terms.n_uavs) \
        or shape_problem(terms, message)


def address_problem(message: Message, slot: int) -> str:
    """An announcement, bid sheet or award is about its sender's own auction; a claim or
    an ack goes to the UAV whose auction it is."""
    if isinstance(message, (Announce, Bids, Award, Evidence)) and slot != message.sender:
        return 'auction id of another UAV'
    if isinstance(message, (Claim, Ack)) and message.auctioneer != slot:
        return 'answer addressed to a UAV that is not the seller'
    return ''


def view_problem(terms: Terms, message: Message, index: int) -> str:
    """A message of a round names that round's view (an ack, its award's)."""
    return '' if message.view == terms.view_of(index) else 'view other than its round\'s'


MAX_UNCONFIRMED = 2
"""Purchases a bid sheet may name as not yet confirmed (docs/market.md, section 7). A
member holds one at most: it buys at most once a round, and a round's sheets confirm the
purchases before them, before any award of that round."""


def shape_problem(terms: Terms, m: Message) -> str:
    """What can be checked of a message before it meets any state: the contracts an award
    or a claim names exist (a late award is answered without its round)."""
    if isinstance(m, Award):
        return award_problem(terms, m)
    if isinstance(m, Claim):
        return claim_problem(terms, m)
    if isinstance(m, Evidence) and len(m.messages) > 3 * terms.n_uavs + 2:
        return 'relay of more messages than a round has'
    if isinstance(m, Bids) and len(m.bought) > MAX_UNCONFIRMED:
        return 'bid sheet naming more purchases than a member holds unconfirmed'
    if isinstance(m, Bids) and len(m.held) > len(terms.contract_pois):
        return 'bid sheet showing more trades than there are contracts'
    return ''


def announce_problem(terms: Terms, m: Announce) -> str:
    if m.stage not in (0, 1):
        return 'announcement of a stage that does not exist'
    if m.roll:
        return 'roll call outside the first round'
    if len({lot.contract for lot in m.lots}) != len(m.lots):
        return 'announced contract does not exist'
    for lot in m.lots:
        if not terms.is_contract(lot.contract) or terms.contract_pois[lot.contract] != lot.poi:
            return 'announced contract does not exist'
        steps = [f for f in (lot.finish, lot.finish_without) if f is not None]
        if m.trust != (not steps) or len(steps) == 1 \
                or any(not 0 <= f <= terms.horizon for f in steps):
            return 'finish step outside the mission'
        if m.trust != (lot.reserve is None):
            return 'lot without its reserve'
    return ''


def form_problem(terms: Terms, m: Message) -> str:
    """What is wrong with an announcement or a bid sheet in itself (whatever the state):
    such a message is dropped, and fills no slot (section 13)."""
    if isinstance(m, Announce) and not m.roll:
        return announce_problem(terms, m)
    if isinstance(m, Bids):
        return sheet_problem(m)
    return ''


def sheet_problem(m: Bids) -> str:
    lots = [(o.seller, o.contract) for o in m.offers]
    if len(set(lots)) != len(lots) or any(seller == m.bidder for seller, _ in lots):
        return 'bid sheet with two offers for one lot'
    return ''


def award_contradicts(m: Award, announced: Announce | None) -> str:
    """An award of a lot the seller announced (when the announcement is known), in trust
    as announced."""
    if announced is not None and (m.contract not in {lot.contract for lot in announced.lots}
                                  or m.trust != announced.trust):
        return 'award that contradicts the auction'
    return ''


def award_problem(terms: Terms, m: Award) -> str:
    """An award of a contract that exists, to a UAV that exists, at a price there can
    be, in trust for nothing."""
    if not terms.is_contract(m.contract) \
            or (m.winner is not None and not 0 <= m.winner < terms.n_uavs) \
            or (m.swap is not None and not terms.is_contract(m.swap)) \
            or (m.trust and (m.price != 0 or m.swap is not None)) \
            or not terms.price_possible(m.price, m.swap is not None):
        return 'award that contradicts the auction'
    return ''


def claim_problem(terms: Terms, m: Claim) -> str:
    if all(terms.is_contract(c) for c in m.contracts):
        return ''
    return 'claim of a contract that does not exist'


def offer_problem(terms: Terms, m: Offer, lots: dict, trust: bool, stage: int) -> str:
    """An offer to this UAV: for a lot it announced, no price beyond all the money there
    is, and a swap that fits the auction."""
    if m.contract not in lots:
        return 'offer for a lot never announced'
    if not terms.price_possible(m.price, trust or m.swap is not None):
        return 'price beyond all the money there is'
    if _swap_problem(terms, m, lots, trust, stage):
        return 'swap that does not fit the auction'
    return ''


def _swap_problem(terms: Terms, m: Offer, lots: dict, trust: bool, stage: int) -> bool:
    """A swap offer outside a rebalancing sale, of a contract that does not exist or of
    the same POI, or with finish steps outside the mission."""
    fields = (m.swap, m.finish, m.finish_after)
    if all(f is None for f in fields):
        return False
    return (any(f is None for f in fields) or stage != 1 or trust
            or not terms.is_contract(m.swap)
            or terms.contract_pois[m.swap] == lots[m.contract].poi
            or not all(0 <= f <= terms.horizon for f in (m.finish, m.finish_after)))
