"""A session and its rounds (docs/market.md, sections 1, 4 and 10): the state every member
keeps, and the pure functions by which every member decides a round alike: which sellers
award, the matching, and the announcements implied by the last round."""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from enum import Enum

from replanner_msgs_py.messages import Announce, Award, auction_id


class Phase(str, Enum):
    """What a round waits for (section 4). ``abandoned``: a view change came before this
    UAV matched the round, and its own award of the round waits for its answer before the
    new view's first round (section 1)."""

    ROLL = 'roll'
    ANNOUNCE = 'announce'
    COLLECT = 'collect'
    AWARDS = 'awards'
    SETTLE = 'settle'
    ABANDONED = 'abandoned'

    def __str__(self) -> str:
        return self.value


UNMATCHED = (Phase.ROLL, Phase.ANNOUNCE, Phase.COLLECT, Phase.AWARDS)
"""The phases of a round not yet matched: a view change abandons such a round."""


@dataclass
class Round:
    index: int
    view: int
    members: frozenset
    """The members of the view the round is decided in: every announcement, sheet, award
    and claim a round keeps is from one of them (the agent drops the others), so what
    the round gathered needs no filtering by membership."""
    phase: Phase = Phase.ANNOUNCE
    announces: dict = field(default_factory=dict)
    answered: str = ''
    """The digest of the answers to the last round's awards, as this UAV heard them."""
    implied: dict = field(default_factory=dict)
    """The announcements of the round every member told from the last, sent by nobody."""
    sheets: dict = field(default_factory=dict)
    awards: dict = field(default_factory=dict)
    # This UAV as a seller.
    lots: dict = field(default_factory=dict)
    """contract -> the :class:`Lot` this UAV announced."""
    trust: bool = False
    award: Award | None = None
    # This UAV as a bidder.
    offers: dict = field(default_factory=dict)
    """(seller, contract) -> (the offer this UAV made, the seller's quote)."""
    awarding: set = field(default_factory=set)
    matched: dict | None = None
    """The round's trades, seller -> award, as this UAV matched them (None: not yet)."""
    matching: str = ''
    """The digest of ``matched`` its answers name."""
    traded: dict = field(default_factory=dict)
    """The matched trades that happened (accepted, or placed with the seller itself)."""
    purchase: Award | None = None
    """The award the matching gives this UAV, waiting for its own award to be answered."""
    acks: dict = field(default_factory=dict)
    """seller -> the winner's answer to its award, as every member hears it."""
    record: object = None
    """The public ledger at the start of the round (this UAV's bid sheet names its
    digest), which the round's checks go by."""
    agreed: bool = False
    """Every bid sheet of the round named this UAV's ledger: the members decide on the
    same public record, and may convict on it (docs/market.md, section 13)."""

    def tradable(self, contract: int) -> bool:
        """The round's record leaves ``contract``'s holding uncontested (no record: a test
        harness's rounds), so this UAV may give or take it in a trade of its choice."""
        return self.record is None or self.record.tradable(contract)


@dataclass
class Session:
    id: int
    members: set
    remaining: tuple
    """Visits each POI still needs, from the tick the session started at."""
    view: int = 0
    roll: bool = False
    """The session opens with a roll call (again after every view change)."""
    adopt: frozenset | None = None
    """The POIs whose contracts nobody holds a roll call may take (None: all)."""
    round: Round | None = None
    claims: dict = field(default_factory=dict)
    tested: set = field(default_factory=set)
    """Contracts this UAV offered since the last trade."""
    offered: dict = field(default_factory=dict)
    """member -> the contracts it offered since the last trade (nobody offers one twice
    between trades)."""
    refused: dict = field(default_factory=dict)
    """member -> (award, refusal) of the last round: a trade it refused as if a view
    change had made it abandon the round (see :func:`.conduct.went_on`)."""
    full: dict = field(default_factory=dict)
    """Each member's full announcement: its first of its own contracts since offers were
    last cleared (it offers them all then), what it offers again after a trade."""
    fresh: set | None = None
    """Members whose next announcement of their own contracts is their full one (None:
    every member)."""
    entrusted: set = field(default_factory=set)
    """Members that announced contracts in trust in this stage and view: they offer them
    again after every trade, so they are never implied."""
    moves: Counter = field(default_factory=Counter)
    """Times each contract changed hands this stage, as this UAV matched the rounds:
    nobody bids for one that moved once per member, so a stage ends."""
    stage: int = 0
    """0 while trading, 1 once the trades converged and the tours are being rebalanced."""
    done: bool = False
    converged: bool = False
    started: float = 0.0
    """When the current phase began."""
    retry_at: float = 0.0
    retry_gap: float = 0.0
    heard: dict = field(default_factory=dict)
    """When this UAV last heard each member say anything about this session."""
    suspected: set = field(default_factory=set)
    """Members reported silent for ``market.offer_timeout`` (logged once each)."""
    lost: set = field(default_factory=set)
    """UAVs the world counted lost during the session (each raises the view once)."""


    def clear_offers(self, anew: bool = False) -> None:
        """A trade, or (``anew``) a new stage or view: every member may offer everything
        again; and in a new stage or view, nobody's full announcement is known yet, and
        no contract has moved yet."""
        self.tested.clear()
        self.offered.clear()
        self.fresh = None
        if anew:
            self.full.clear()
            self.entrusted.clear()
            self.moves.clear()

    def note_trades(self, r: Round) -> None:
        """The round's matched trades that happened (accepted, or placed with the seller
        itself): each opens the offers again and counts a move of its contracts."""
        r.traded = {seller: a for seller, a in r.matched.items() if a.winner == a.seller
                    or getattr(r.acks.get(seller), 'accepted', False)}
        if r.traded:
            self.clear_offers()     # a trade: every member may offer everything again
        for award in r.traded.values():
            self.moves[award.contract] += 1
            if award.swap is not None:
                self.moves[award.swap] += 1

    def note_full(self, announces: dict) -> None:
        """Keep each member's full announcement from the round's (all in, in id order),
        and which members hold contracts in trust."""
        self.entrusted |= {u for u, a in announces.items() if a.trust}
        for u, a in sorted(announces.items()):
            if not a.trust and not a.roll and (self.fresh is None or u in self.fresh):
                self.full[u] = a
        fresh = set(self.members) if self.fresh is None else self.fresh
        self.fresh = fresh - {u for u, a in announces.items() if not a.trust}


def match(awards) -> dict[int, Award]:
    """The round's trades, seller -> award: awards that name a winner, contracts in trust
    first, then by gain (ties to the lower seller), each UAV in at most one."""
    busy, chosen = set(), {}
    for award in sorted((a for a in awards if a.winner is not None),
                        key=lambda a: (not a.trust, -a.gain, a.seller)):
        if award.seller not in busy and award.winner not in busy:
            busy.update((award.seller, award.winner))
            chosen[award.seller] = award
    return chosen


def sales(r: Round) -> dict[int, Announce]:
    """The round's announcements with lots, by seller."""
    return {u: a for u, a in r.announces.items() if a.lots}


def awarding_sellers(r: Round, min_gain: float) -> set:
    """The sellers of the round that send an award: those with a lot in trust, or an offer
    that could clear (a swap, or a price above the lot's reserve by more than
    ``min_gain``), as every member reads the same announcements and sheets. The others
    sell nothing, and say nothing more."""
    selling = sales(r)
    awarding = {u for u, a in selling.items() if a.trust}
    reserves = {(u, lot.contract): lot.reserve for u, a in selling.items() for lot in a.lots}
    for bidder, sheet in r.sheets.items():
        for o in sheet.offers:
            reserve = reserves.get((o.seller, o.contract))
            if reserve is not None and (o.swap is not None or o.price - reserve > min_gain):
                awarding.add(o.seller)
    return awarding


def awarded(r: Round) -> list[Award]:
    """The awards of the round's awarding sellers that name another UAV, by seller."""
    return [a for u, a in sorted(r.awards.items()) if u in r.awarding
            and a.winner is not None and a.winner != a.seller]


def unanswered(s: Session, uav: int) -> list[Award]:
    """The awards of the round being settled whose answer ``uav`` has not heard, both
    parties still members (every member hears every answer before the next round: its
    ledger, and the checks of section 13, need them all; of a lost party's trade the
    ledger keeps every outcome possible)."""
    return [a for a in awarded(s.round) if a.seller not in s.round.acks
            and {a.winner, a.seller} <= s.members and a.winner != uav]


def implied(previous: Round | None, r: Round, s: Session, n_uavs: int) -> dict[int, Announce]:
    """The announcements of round ``r`` that every member tells from the last one, sent by
    nobody: a member in no trade of that round's matching, whose lots were its own, offers
    again its full announcement after a round with a trade (its tour did not change, and
    everyone may offer everything again), and nothing after a round without one (it
    offered everything since). Only within a stage and a view, and never for a member
    that holds contracts in trust."""
    if previous is None or previous.matched is None or previous.view != r.view:
        return {}
    busy = {u for award in previous.matched.values() for u in (award.seller, award.winner)}
    return {u: _announce(s.id, r.index * n_uavs + u, u,
                         s.full[u].lots if previous.traded else (), s.stage, r.view)
            for u, a in sorted(previous.announces.items())
            if u in r.members and u not in busy and not a.trust and not a.roll
            and a.stage == s.stage and u in s.full and u not in s.entrusted}


def _announce(session: int, turn: int, seller: int, lots, stage: int, view: int) -> Announce:
    return Announce(auction_id(session, turn), session, turn, seller, lots, False, False,
                    stage, view)
