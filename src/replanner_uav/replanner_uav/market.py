"""The contract market as message-driven state machines, one per UAV, that keep their
invariants on a bus that loses, duplicates and reorders messages, among UAVs that may die.

A market *session* runs at one step of the mission among its *members* (the live UAVs of
the tick), in *rounds* in which every member trades at once. In round ``r`` (its auctions
are the turns ``r * N + seller``, N UAVs in the scenario):

1. every member *announces* as *lots* the contracts it has not offered since the last
   trade (those in trust, if any, else its own), each with the steps at which its tour
   would end with and without it; or it passes. After the first round of a stage, only
   the members the last round's matching gave a trade (and those that held contracts in
   trust) send theirs: every member tells the others' from that round alone (the same
   lots again after a round with a trade, since their tours did not change; nothing after
   a round without one), so a round costs messages in proportion to its trades;
2. with every announcement in, every member sends one *bid sheet*: its offer for each
   announced lot it would buy (its own marginal value, capped by its capital; with
   ``market.makespan_price`` this includes what the move brings the pair's later finish
   forward);
3. every seller *awards* one lot, to the offer that beats what the lot is worth to it by
   the most (ties to the lower contract, then the lower bidder), if by more than
   ``min_gain``, or announces no sale, with what the trade gains the pair;
4. every member *matches* the round's awards alike: contracts in trust first, then by
   gain (ties to the lower seller), each UAV in at most one trade, since a bidder priced all
   its offers, and a seller its contract, on its tour at the start of the round. A winner
   accepts the award the matching gives it and refuses every other; while its own sale is
   still open it accepts only once that sale was refused.

Nothing a member decides depends on the order the messages of a round came in, so the
same seed gives the same result in-process and over ROS. The session ends after a round
in which every member passed. Its second stage then *rebalances* (with
``market.rebalance_price`` > 0): every contract may be offered again, tours are kept in
their shortest order, a step of the pair's later finish is priced at ``rebalance_price``,
and a member that would not buy outright may offer a *swap*: one of its own contracts in
exchange, a price on top (negative: it asks
to be paid) and its finish steps now and after. The seller takes the offer that raises the
pair's estimated utility (plus, for a swap, the pair's finish brought forward at that
price) the most. Each announcement carries its stage, and bidders price by it.

At the first session at which the set of live UAVs changed, every member first sends the
*caller* (the lowest member) a *claim* of everything it holds, and the caller takes in
trust, to auction ahead of its own, the contracts that live UAVs hold fewer of than their
POIs still need (those of UAVs lost, and whatever they were buying when they died). A
contract in trust goes, for nothing, to whoever values it most, the seller included.

A trade is a handshake with escrow: on the award the seller moves the contract out of its
wallet; the winner checks the award against its own offer, takes the contract, pays and
acknowledges; the seller, checking the ack against its own award, is paid (refused, it
takes the contract back). Money is conserved (capital plus payments in flight, ``paid``
minus ``received``), a contract never has two live holders, and a contract in escrow goes
back to the seller only if the winner refused it or is lost; in a swap the winner hands
its own contract over with its ack. Every trade raises the pair's estimated utility by
more than ``min_gain``; each UAV offers each contract at most once between trades, and a
contract changes hands at most once per member in each stage of a session, so sessions
end.

Robustness: every message is idempotent. A UAV that waits for a peer's announcement,
bid sheet, award, claim or ack *nudges* it, with backoff, and the peer sends again what it
sent about that auction, from its journal (at most once per retry interval however many
ask); a seller sends its award again until the winner acknowledged it, and an award for a
round its winner has closed is answered from the journal (or refused). Messages ahead of
a UAV's state wait in a bounded buffer. A member the world reports lost leaves the session
at once (an award to it is taken back). Deadlines are in the caller's clock (seconds, or
simulated seconds in the in-process network). Only as a last resort against a peer that is
alive but never answers does a UAV go on without it, after ``offer_timeout`` of its silence
(``turn_timeout`` at most); a seller takes back a contract whose winner never acknowledged
it after four times ``turn_timeout``.
"""
from __future__ import annotations

import math
from collections import Counter, defaultdict, deque
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from replanner_msgs_py.messages import (ADDRESSED, Ack, Announce, Award, Bids, Claim, Lot,
                                        Message, Nudge, Offer, parse_auction)

from .config import MarketConfig


class Bus(Protocol):
    def publish(self, message: Message) -> None: ...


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


@dataclass
class Wallet:
    """Contracts held (contract id -> POI id) and capital."""

    contracts: dict[int, int] = field(default_factory=dict)
    capital: float = 0.0

    def holds_poi(self, poi: int) -> bool:
        return poi in self.contracts.values()


def initial_deal(redundancy, uavs, seed: int, present=None) -> dict[int, dict[int, int]]:
    """Deal every contract at random and evenly, never two contracts of one POI to one UAV.

    POIs come in random order and each gives its contracts to that many of the least-loaded
    UAVs, so holdings never differ by more than one. A pure function of the scenario seed and
    the UAV set, so that every UAV computes the same deal on its own. With ``present`` (a
    flag per POI), only the contracts of the POIs present at the start are dealt; the others
    enter the market when their POI appears.
    """
    rng = np.random.default_rng([seed, 0x5EED])
    uavs = sorted(uavs)
    rank = dict(zip(uavs, rng.permutation(len(uavs)).tolist()))
    first = np.cumsum([0] + list(redundancy))
    held: dict[int, dict[int, int]] = {u: {} for u in uavs}
    for poi in rng.permutation(len(redundancy)).tolist():
        if present is not None and not present[poi]:
            continue
        takers = sorted(uavs, key=lambda u: (len(held[u]), rank[u]))[:redundancy[poi]]
        for copy, uav in enumerate(takers):
            held[uav][int(first[poi]) + copy] = poi
    return held


MARKET_RULES = 15
"""Version of the trading rules (bumped when a change alters outcomes; caches key on it)."""
MAX_PENDING = 1000
"""Messages kept waiting for their round at most (a flood of future ones cannot grow memory)."""
STUCK_AFTER = {'sale': 4, 'purchase': 2}
"""Turn timeouts after which a trade a live peer never finished ends: a seller waiting for
its winner's ack takes the contract back (longest: that is safe only once an honest ack
cannot be on its way), a winner waiting for its own sale to close refuses the purchase."""
RETRY_CAP = 4
"""The re-send interval doubles up to this many times ``market.retry_interval``."""

JOURNALED = (Announce, Bids, Award, Claim, Ack)
"""What a UAV sends again, from its journal, to a peer that nudges it about an auction."""


@dataclass
class _Round:
    index: int
    phase: str = 'announce'
    members: frozenset = frozenset()
    """The session's members as the round began."""
    """'roll' (the caller gathers claims), 'announce', 'collect' (every member gathers the
    bid sheets), 'awards' (and the awards of the sellers that award), 'settle' (trades
    close)."""
    announces: dict = field(default_factory=dict)
    sheets: dict = field(default_factory=dict)
    awards: dict = field(default_factory=dict)
    ack: Ack | None = None
    """The winner's ack of this UAV's award (it may come before this UAV's matching)."""
    # This UAV's auction.
    lots: dict = field(default_factory=dict)
    """contract -> the :class:`Lot` this UAV announced."""
    trust: bool = False
    award: Award | None = None
    sold: bool | None = None
    """Its award closed: sold (True) or not (False); None while the winner's ack is due."""
    # This UAV as a bidder.
    offers: dict = field(default_factory=dict)
    """(seller, contract) -> (the offer this UAV made, the seller's quote)."""
    awarding: set = field(default_factory=set)
    """The sellers that award, read from the bid sheets (see ``MarketAgent._awarding``)."""
    matched: dict = field(default_factory=dict)
    """The round's trades, seller -> award, as this UAV matched them."""
    purchase: Award | None = None
    """The award the matching gives this UAV, waiting for its own sale to close."""
    answered: set = field(default_factory=set)
    """Sellers whose award to this UAV it acknowledged (or refused)."""


@dataclass
class _Session:
    id: int
    members: set
    remaining: tuple
    """Visits each POI still needs, from the tick the session started at."""
    round: _Round | None = None
    claims: dict = field(default_factory=dict)
    tested: set = field(default_factory=set)
    moves: Counter = field(default_factory=Counter)
    """Times each contract changed hands this stage, as this UAV matched the rounds:
    nobody bids for one that moved once per member, so a session ends even when bids
    price the pair's finish (no potential bounds those trades)."""
    stage: int = 0
    """0 while trading, 1 once the trades converged and the tours are being rebalanced."""
    done: bool = False
    converged: bool = False
    started: float = 0.0
    """When the current phase began."""
    retry_at: float = 0.0
    retry_gap: float = 0.0
    adopt: frozenset | None = None
    """The POIs whose contracts nobody holds a roll call may take (None: all)."""
    heard: dict = field(default_factory=dict)
    """When this UAV last heard each member say anything about this session."""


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


class MarketAgent:
    """One UAV's side of the market."""

    def __init__(self, uav: int, n_uavs: int, wallet: Wallet, valuer: Valuer,
                 config: MarketConfig, bus: Bus, contract_pois, horizon: int):
        self.uav = uav
        self.n_uavs = n_uavs
        self.contract_pois = tuple(contract_pois)
        self.contracts_of: dict[int, list[int]] = defaultdict(list)
        for contract, poi in enumerate(self.contract_pois):
            self.contracts_of[poi].append(contract)
        self.horizon = horizon
        self.max_price = n_uavs * config.capital
        """No UAV can pay more than all the money there is."""
        self.wallet = wallet
        self.valuer = valuer
        self.config = config
        self.bus = bus
        self.trust: dict[int, int] = {}
        """Contracts this UAV holds in trust and auctions first, for nothing, to whoever can
        serve them (contract -> POI): those of lost UAVs, and its own that it cannot serve."""
        self.unplaced: set[int] = set()
        """Contracts in trust that no member could take (reported once)."""
        self.escrow: dict[int, int] = {}
        """Contracts awarded and not yet acknowledged by the winner (contract -> POI)."""
        self.paid: dict[str, float] = {}
        """Payments this UAV made as a winner, by auction."""
        self.received: dict[str, float] = {}
        """Payments this UAV received as a seller, by auction."""
        self.journal: dict[tuple[str, type], Message] = {}
        """What this UAV last sent about each auction of the latest sessions, by type."""
        self._republished: dict[tuple, float] = {}
        self.session: _Session | None = None
        self.pending: deque = deque(maxlen=MAX_PENDING)
        self.sent: Counter = Counter()
        self.dropped: Counter = Counter()
        """Messages dropped, by reason."""
        self.events: list[tuple[str, str]] = []
        """(level, text) for the node's log."""
        self.trades = 0
        """Sales this UAV made (each raised the pair's estimated utility by ``min_gain``)."""
        self.placements = 0
        """Contracts in trust this UAV placed (with another member, or kept itself)."""
        self.placed_value = 0.0
        """What the contracts placed with this UAV changed its estimated utility by."""
        self.auctions = 0
        self.stale_implied = 0
        """Implied announcements that differed from what this UAV would have announced
        (never, unless a member was lost mid-round)."""
        self.timeouts = 0
        self.resent = 0

    # -- session control -------------------------------------------------------------------

    def begin(self, session: int, members, now: float, remaining=(), roll: bool = False,
              adopt=None) -> None:
        """Start session ``session`` among ``members``; with ``roll``, the caller takes the
        contracts nobody holds into trust (of the POIs ``adopt`` only, when given: a group
        that is not the whole swarm knows only that nobody held a new POI's)."""
        s = self.session = _Session(session, set(members) | {self.uav}, tuple(remaining),
                                    adopt=None if adopt is None else frozenset(adopt))
        self._entrust_unservable()
        self._forget_before(session - 1)
        if not roll:
            self._start_round(0, now)
        elif min(s.members) == self.uav:
            s.round = _Round(0, 'roll')
            self._set_phase('roll', now)
            self._send_recorded(Announce(self._auction(0), session, self._turn(0), self.uav,
                                         roll=True))
        else:
            caller = min(s.members)
            self._send_recorded(Claim(self._auction(0, caller), self.uav, caller,
                                      self.holdings()))
            self._start_round(1, now)
        self._advance(now)
        self._drain(now)

    def _forget_before(self, session: int) -> None:
        def recent(key) -> bool:
            return parse_auction(key[0])[0] >= session
        self.journal = {k: m for k, m in self.journal.items() if recent(k)}
        self._republished = {k: t for k, t in self._republished.items() if recent(k)}

    def _entrust_unservable(self) -> None:
        """Contracts whose POI this UAV's table cannot reach within the mission go into its
        trust: no price makes selling them a loss, and someone must fly there."""
        for contract, poi in sorted(self.wallet.contracts.items()):
            if not self.valuer.can_serve(poi):
                self.trust[contract] = self.wallet.contracts.pop(contract)
                self.valuer.give(poi)
                self.events.append(('info', f'contract {contract} (POI {poi}): this UAV '
                                            'cannot reach it in time; auctioning it'))

    @property
    def active(self) -> bool:
        return self.session is not None and not self.session.done

    @property
    def progress(self) -> tuple:
        """Where this UAV's session stands (the in-process network tells a stall by it)."""
        s = self.session
        if s is None:
            return ()
        return s.id, s.done, s.round.index, s.round.phase, s.round.sold is None

    def holdings(self) -> tuple[int, ...]:
        """Everything this UAV answers for: its own contracts, in trust and in escrow."""
        return tuple(sorted({*self.wallet.contracts, *self.trust, *self.escrow}))

    def release(self) -> None:
        """The world counts this UAV lost: whatever it held is the others' to re-place."""
        self.wallet.contracts.clear()
        self.trust.clear()
        self.escrow.clear()
        self.session = None
        self.pending.clear()

    def lose(self, uavs, now: float) -> None:
        """Members the world reports lost leave the session at once: nobody waits for them,
        their awards are not matched, and an award to one of them is taken back."""
        s = self.session
        lost = (set(uavs) & s.members) - {self.uav} if s is not None else set()
        if not lost:
            return
        s.members -= lost
        if s.done:
            return
        r = s.round
        if r.phase == 'awards':
            r.awarding = self._awarding()
        if r.phase == 'settle' and r.sold is None and r.award.winner in lost:
            self._close_sale(False)
        self._advance(now)
        self._drain(now)

    def tick(self, now: float) -> None:
        """Act on the fallback deadlines; ask again for what is missing."""
        if not self.active:
            return
        s = self.session
        if s.round.phase == 'settle':
            self._settle_deadlines(now)
        elif now >= self._deadline():
            self.timeouts += 1
            self.events.append(('warning', f'session {s.id} round {s.round.index}: going on '
                                           f'without UAVs {sorted(self._waiting_for())} '
                                           f'({s.round.phase})'))
            self._close_phase(now)
            self._advance(now)
        if self.active and now >= s.retry_at:
            self._retry(now)
        self._drain(now)

    def _deadline(self) -> float:
        """When this UAV goes on without the members it still waits for: once one of them
        has said nothing about this session for ``offer_timeout`` (a member busy with an
        earlier part of the round keeps asking for it), at the latest ``turn_timeout``
        after the phase began."""
        s = self.session
        silent_since = min((max(s.heard.get(m, s.started), s.started)
                            for m in self._waiting_for()), default=s.started)
        return min(silent_since + self.config.offer_timeout,
                   s.started + self.config.turn_timeout)

    def _settle_deadlines(self, now: float) -> None:
        s, r = self.session, self.session.round
        waited = now - s.started
        if r.purchase is not None and waited >= STUCK_AFTER['purchase'] * self.config.turn_timeout:
            self.timeouts += 1
            self.events.append(('warning', f'auction {r.purchase.auction}: this UAV\'s own '
                                           'sale never closed; refusing the purchase'))
            self._refuse(r.purchase)
            r.purchase = None
        if r.sold is None and waited >= STUCK_AFTER['sale'] * self.config.turn_timeout:
            self.timeouts += 1
            self.events.append(('warning', f'auction {r.award.auction}: UAV '
                                           f'{r.award.winner} never acknowledged it; taking '
                                           'the contract back'))
            self._close_sale(False)
            self._advance(now)

    def _retry(self, now: float) -> None:
        """Nudge every member this UAV still waits for; a seller whose ack is due sends its
        award again too."""
        s, r = self.session, self.session.round
        for peer in sorted(self._waiting_for()):
            owner = self.uav if r.phase in ('roll', 'settle') else peer
            self.resent += 1
            self._publish(Nudge(self._auction(r.index, owner), self.uav, peer))
        if r.phase == 'settle' and r.sold is None:
            self._republish(r.award, now)
        s.retry_gap = min(2 * s.retry_gap, RETRY_CAP * self.config.retry_interval)
        s.retry_at = now + s.retry_gap

    # -- messages --------------------------------------------------------------------------

    def on_message(self, message: Message, now: float) -> None:
        """Handle one market message. Topics need not keep causal order between them, so a
        message that comes early (the next round's announcement, the next session) waits in
        a buffer until the state it needs; a late award to this UAV is answered from the
        journal."""
        if message.sender == self.uav or (isinstance(message, ADDRESSED)
                                          and message.auctioneer != self.uav):
            return      # a middleware that cannot filter delivers what is for another UAV
        where = parse_auction(message.auction)
        if where is None:
            self.dropped['malformed auction id'] += 1
            return
        problem = self._address_problem(message, where[1] % self.n_uavs)
        if problem:
            self.dropped[problem] += 1
            return
        if self.session is not None and where[0] == self.session.id:
            self.session.heard[message.sender] = now
        before = self._where()
        if self._try(message, now) == 'wait':
            self.pending.append(message)
        elif self._where() != before:
            self._drain(now)

    @staticmethod
    def _address_problem(message: Message, slot: int) -> str:
        """Why a message's auction id cannot be what it says ('' when it can): an
        announcement, bid sheet or award is about its sender's own auction; a claim or an
        ack goes to the UAV whose auction it is."""
        if isinstance(message, (Announce, Bids, Award)) and slot != message.sender:
            return 'auction id of another UAV'
        if isinstance(message, (Claim, Ack)) and message.auctioneer != slot:
            return 'answer addressed to a UAV that is not the seller'
        return ''

    def _where(self) -> tuple:
        s = self.session
        return () if s is None else (s.id, s.done, s.round.index)

    def _drain(self, now: float) -> None:
        """Try the waiting messages again while the state moves on."""
        where = None
        while self.pending and where != self._where():
            where = self._where()
            for message in list(self.pending):
                if self._try(message, now) != 'wait':
                    self.pending.remove(message)

    def _try(self, message: Message, now: float) -> str:
        """'done' (taken or dropped) or 'wait' (it is ahead of this UAV's state)."""
        session, turn = parse_auction(message.auction)
        index, s = turn // self.n_uavs, self.session
        if s is not None and isinstance(message, Nudge):
            self._on_nudge(message, session, index, now)
            return 'done'
        if s is None or session > s.id or (session == s.id and not s.done
                                           and index > s.round.index):
            return 'wait'
        if session < s.id or s.done or index < s.round.index:
            self._answer_late(message, now)
        elif message.sender not in s.members:
            self.dropped['not a member of the session'] += 1
        else:
            handler = {Announce: self._on_announce, Bids: self._on_bids,
                       Award: self._on_award, Ack: self._on_ack, Claim: self._on_claim}
            handler[type(message)](message, now)
            self._advance(now)
        return 'done'

    def _on_nudge(self, m: Nudge, session: int, index: int, now: float) -> None:
        """A peer waits for what this UAV sent about an auction: send it again; or, when
        this UAV's session ended before that round (the peer saw it go on), pass the
        round. About a round this UAV has not reached, it sends again what it sent in its
        own round: it will send its part there, and meanwhile the peer hears that it is
        alive and behind (not silent: the peer keeps waiting for it)."""
        if m.auctioneer != self.uav:
            return
        sent = self._sent_about(m.auction)
        for message in sent:
            self._republish(message, now)
        s = self.session
        if sent or session != s.id or index <= s.round.index:
            return
        if not s.done:
            for message in self._sent_about(self._auction(s.round.index)):
                self._republish(message, now)
        elif parse_auction(m.auction)[1] % self.n_uavs == self.uav:
            turn = parse_auction(m.auction)[1]
            self._send_recorded(Announce(m.auction, session, turn, self.uav))
            self._send_recorded(Bids(m.auction, self.uav, ()))

    def _sent_about(self, auction: str) -> list[Message]:
        return [self.journal[key] for key in ((auction, kind) for kind in JOURNALED)
                if key in self.journal]

    def _answer_late(self, message: Message, now: float) -> None:
        """An award to this UAV for a round it has closed: its ack again, or a refusal if it
        never answered it (the seller then takes the contract back)."""
        if isinstance(message, Award) and message.winner == self.uav:
            ack = self.journal.get((message.auction, Ack))
            if ack is not None:
                self._republish(ack, now)
            else:
                self._refuse(message)

    def _republish(self, message: Message, now: float) -> None:
        """Send again what this UAV sent about an auction, at most once per retry interval:
        when many peers ask at once, one broadcast answers them all (and a swarm slower
        than the interval does not drown in its own re-sends)."""
        key = (message.auction, type(message))
        if now - self._republished.get(key, -math.inf) < self.config.retry_interval:
            return
        self._republished[key] = now
        self.resent += 1
        self._publish(message)

    # -- taking in the round's messages ----------------------------------------------------

    def _on_announce(self, m: Announce, now: float) -> None:
        r = self.session.round
        known = r.announces.get(m.seller)
        if known is not None and known != m:
            self.dropped['announcement other than the one implied or heard'] += 1
        if r.phase != 'announce' or known is not None:
            return
        self._keep(r.announces, m.seller, m, self._announce_problem(m))

    def _keep(self, gathered: dict, sender: int, message: Message, problem: str) -> None:
        """Keep a message of the round, or drop it and count why."""
        if problem:
            self.dropped[problem] += 1
        else:
            gathered[sender] = message

    def _announce_problem(self, m: Announce) -> str:
        """Why an announcement cannot be what it says ('' when it can)."""
        if m.stage not in (0, 1):
            return 'announcement of a stage that does not exist'
        if m.roll:
            return 'roll call outside the first round'
        if len({lot.contract for lot in m.lots}) != len(m.lots):
            return 'announced contract does not exist'
        for lot in m.lots:
            if not 0 <= lot.contract < len(self.contract_pois) \
                    or self.contract_pois[lot.contract] != lot.poi:
                return 'announced contract does not exist'
            steps = [f for f in (lot.finish, lot.finish_without) if f is not None]
            if m.trust != (not steps) or len(steps) == 1 \
                    or any(not 0 <= f <= self.horizon for f in steps):
                return 'finish step outside the mission'
            if m.trust != (lot.reserve is None):
                return 'lot without its reserve'
        return ''

    def _on_bids(self, m: Bids, now: float) -> None:
        r = self.session.round
        if r.phase not in ('announce', 'collect') or m.bidder in r.sheets:
            return
        lots = [(o.seller, o.contract) for o in m.offers]
        twice = len(set(lots)) != len(lots) or any(seller == m.bidder for seller, _ in lots)
        self._keep(r.sheets, m.bidder, m, 'bid sheet with two offers for one lot' if twice else '')

    def _on_award(self, m: Award, now: float) -> None:
        r = self.session.round
        if r.phase == 'settle' or m.seller in r.awards:
            if m.winner == self.uav and (m.seller in r.answered or m.seller not in r.awards):
                self._answer_late(m, now)   # again, or after this UAV matched the round
            return
        self._keep(r.awards, m.seller, m, self._award_problem(m))

    def _award_problem(self, m: Award) -> str:
        announced = self.session.round.announces.get(m.seller)
        if announced is not None and (m.contract not in {lot.contract for lot in announced.lots}
                                      or m.trust != announced.trust):
            return 'award that contradicts the auction'
        if not 0 <= m.contract < len(self.contract_pois) \
                or (m.winner is not None and not 0 <= m.winner < self.n_uavs) \
                or (m.swap is not None and not 0 <= m.swap < len(self.contract_pois)) \
                or (m.trust and (m.price != 0 or m.swap is not None)) \
                or not self._price_possible(m.price, m.swap is not None):
            return 'award that contradicts the auction'
        return ''

    def _on_ack(self, m: Ack, now: float) -> None:
        r = self.session.round
        award = r.award
        if award is None or award.winner in (None, self.uav) or r.sold is not None:
            return
        if (m.auction, m.winner, m.contract, m.price, m.swap) != (
                award.auction, award.winner, award.contract, award.price, award.swap):
            self.dropped['ack that contradicts the award'] += 1
            return
        r.ack = m
        if r.phase == 'settle':
            self._close_sale(m.accepted)

    def _on_claim(self, m: Claim, now: float) -> None:
        s = self.session
        if s.round.phase != 'roll' or m.uav in s.claims:
            return
        known = all(0 <= c < len(self.contract_pois) for c in m.contracts)
        self._keep(s.claims, m.uav, m, '' if known else 'claim of a contract that does not exist')

    # -- the round -------------------------------------------------------------------------

    def _waiting_for(self) -> set:
        """The members whose part the current phase still needs."""
        s, r = self.session, self.session.round
        others = s.members - {self.uav}
        if r.phase == 'roll':
            return others - set(s.claims)
        if r.phase == 'announce':
            return others - set(r.announces)
        if r.phase == 'collect':
            return others - set(r.sheets)
        if r.phase == 'awards':
            return r.awarding - {self.uav} - set(r.awards)
        return {r.award.winner} if r.sold is None else set()

    def _advance(self, now: float) -> None:
        while self.active and self._phase_complete():
            self._close_phase(now)

    def _phase_complete(self) -> bool:
        """No member's part is still missing (counted first: every message asks)."""
        s, r = self.session, self.session.round
        gathered = {'roll': s.claims, 'announce': r.announces, 'collect': r.sheets}.get(r.phase)
        if gathered is not None and len(gathered) < len(s.members) - (r.phase == 'roll'):
            return False
        return not self._waiting_for()

    def _close_phase(self, now: float) -> None:
        """Go on to the next phase with what the current one gathered."""
        close = {'roll': self._close_roll, 'announce': self._close_announcements,
                 'collect': self._close_collection, 'awards': self._close_awards,
                 'settle': self._close_round}
        close[self.session.round.phase](now)

    def _sales(self) -> dict[int, Announce]:
        s = self.session
        return {u: a for u, a in s.round.announces.items() if a.lots and u in s.members}

    def _start_round(self, index: int, now: float) -> None:
        s = self.session
        if index >= self.config.max_rounds:
            self._end_session(converged=False)
            return
        previous, s.round = s.round, _Round(index, members=frozenset(s.members))
        s.round.announces.update(self._implied(previous))
        self._set_phase('announce', now)
        self._announce()

    def _implied(self, previous: _Round | None) -> dict[int, Announce]:
        """The announcements of the new round that every member tells from the last one,
        sent by nobody: a member in no trade of that round's matching, whose lots were its
        own, offers again exactly what it offered (its tour did not change) after a round
        with a trade, and nothing (it offered everything) after a round without one. Only
        within a stage, and with the members unchanged."""
        s = self.session
        if previous is None or previous.phase != 'settle' or previous.members != s.members:
            return {}
        busy = {u for award in previous.matched.values() for u in (award.seller, award.winner)}
        index = previous.index + 1
        return {u: Announce(self._auction(index, u), s.id, self._turn(index, u), u,
                            a.lots if previous.matched else (), False, False, s.stage)
                for u, a in sorted(previous.announces.items())
                if u in s.members and u not in busy and not a.trust and not a.roll
                and a.stage == s.stage}

    def _close_roll(self, now: float) -> None:
        self._take_orphans()
        self._start_round(1, now)

    def _close_announcements(self, now: float) -> None:
        """Every member announced: a round with no sale ends the stage; otherwise this UAV
        sends its bid sheet."""
        r = self.session.round
        sales = self._sales()
        if not sales:
            self._end_stage(now)
            return
        offers = [self._offer(a, lot) for u, a in sorted(sales.items()) if u != self.uav
                  for lot in a.lots]
        sheet = Bids(self._auction(r.index), self.uav, tuple(o for o in offers if o is not None))
        r.sheets[self.uav] = sheet
        self._send_recorded(sheet)
        self._set_phase('collect', now)

    def _end_stage(self, now: float) -> None:
        """Nothing more to trade in this stage: rebalance next, or end the session."""
        s = self.session
        if s.stage == 0 and self.config.rebalance_price > 0:
            self._start_rebalancing()
            self._start_round(s.round.index + 1, now)
        else:
            self._end_session(converged=True)

    def _awarding(self) -> set:
        """The sellers of the round that send an award: those with a lot in trust, or an
        offer that could clear (a swap, or a price above the lot's reserve by more than
        ``min_gain``), as every member reads the same announcements and sheets. The others
        sell nothing, and say nothing more."""
        s, r = self.session, self.session.round
        sales = self._sales()
        awarding = {u for u, a in sales.items() if a.trust}
        reserves = {(u, lot.contract): lot.reserve for u, a in sales.items() for lot in a.lots}
        for bidder, sheet in r.sheets.items():
            if bidder not in s.members:
                continue
            for o in sheet.offers:
                reserve = reserves.get((o.seller, o.contract))
                if reserve is not None and (o.swap is not None
                                            or o.price - reserve > self.config.min_gain):
                    awarding.add(o.seller)
        return awarding

    def _close_collection(self, now: float) -> None:
        """Every member's bid sheet is in (or this UAV goes on without): award a lot, if
        this UAV is one of the sellers that does."""
        s, r = self.session, self.session.round
        r.awarding = self._awarding()
        if self.uav not in self._sales():
            self._set_phase('awards', now)
            return
        offers = []
        for bidder, sheet in sorted(r.sheets.items()):
            for offer in sheet.offers:
                if offer.seller == self.uav and bidder in s.members and self._offer_fits(offer):
                    offers.append((bidder, offer))
        if self.uav not in r.awarding:
            r.award = Award(self._auction(r.index), self.uav, min(r.lots), None, 0.0)
        elif r.trust:
            self._place_in_trust(offers)
        else:
            gains = [(self._surplus(o), -o.contract, -b, o) for b, o in offers]
            best = max((g for g in gains if g[0] is not None), default=None,
                       key=lambda g: g[:3])
            if best is None or best[0] <= self.config.min_gain:
                self._publish_award(None)
            else:
                gain, _, bidder, offer = best
                self._publish_award(offer.contract, -bidder, offer.price, offer.swap, gain)
        self._set_phase('awards', now)

    def _close_awards(self, now: float) -> None:
        """Every seller's award is in: match them, answer those to this UAV, and wait for
        the ack of its own."""
        s, r = self.session, self.session.round
        live = [a for u, a in sorted(r.awards.items())
                if u in s.members and (a.winner is None or a.winner in s.members)]
        r.matched = match(live)
        own = r.award
        if own is None or own.winner is None:
            r.sold = False
        elif own.winner == self.uav:
            if r.matched.get(self.uav) == own:
                self._keep_in_trust_placement()
            r.sold = False
        elif own.winner not in s.members:
            self._take_back()
            r.sold = False
        for award in live:
            if award.winner == self.uav and award.seller != self.uav:
                if r.matched.get(award.seller) != award:
                    self._refuse(award)
                elif r.sold is None:
                    r.purchase = award
                else:
                    self._accept(award)
        self._set_phase('settle', now)
        if r.sold is None and r.ack is not None:
            self._close_sale(r.ack.accepted)

    def _close_round(self, now: float) -> None:
        s, r = self.session, self.session.round
        if r.matched:
            s.tested.clear()
        for award in r.matched.values():
            s.moves[award.contract] += 1
            if award.swap is not None:
                s.moves[award.swap] += 1
        self._start_round(r.index + 1, now)

    def _start_rebalancing(self) -> None:
        """A round passed in which nobody had anything to offer: every contract may be
        offered, and move, again, now priced for the pair's finish (the session still
        ends: each stage bounds the moves of every contract)."""
        s = self.session
        s.stage = 1
        s.tested.clear()
        s.moves.clear()
        self.valuer.rebalance()

    def _end_session(self, converged: bool) -> None:
        s = self.session
        s.done, s.converged = True, converged
        self.valuer.settle()

    def _set_phase(self, phase: str, now: float) -> None:
        s = self.session
        s.round.phase, s.started = phase, now
        s.retry_gap = self.config.retry_interval
        s.retry_at = now + s.retry_gap

    def _auction(self, index: int, owner: int | None = None) -> str:
        return f'{self.session.id}:{self._turn(index, owner)}'

    def _turn(self, index: int, owner: int | None = None) -> int:
        return index * self.n_uavs + (self.uav if owner is None else owner)

    # -- the seller's side -----------------------------------------------------------------

    def _announce(self) -> None:
        """Auction every contract in trust not offered since the last trade, or else every
        contract of its own not offered since the last trade that can still move this stage
        (the matching may give one to a winner that never takes it: a seller does not offer
        it for ever); contracts in trust go for nothing, with no finish steps (bidders bid
        their own gain). An announcement the others can tell (see ``_implied``) is not
        sent, only kept for a peer that asks."""
        s, r = self.session, self.session.round
        implied = r.announces.get(self.uav)
        r.lots, r.trust = self._lots()
        s.tested.update(r.lots)
        self.auctions += bool(r.lots)
        announcement = Announce(self._auction(r.index), s.id, self._turn(r.index), self.uav,
                                tuple(r.lots.values()), r.trust, False, s.stage)
        if implied is None:
            r.announces[self.uav] = announcement
            self._send_recorded(announcement)
            return
        if implied != announcement:
            # Only after a member was lost mid-round, when the members' matchings of that
            # round differed: the implied lots are what every member goes by, this UAV too.
            self.stale_implied += 1
            r.lots = {lot.contract: lot for lot in implied.lots}
            r.trust = False
        self.journal[(implied.auction, Announce)] = implied   # for a peer that nudges

    def _lots(self) -> tuple[dict[int, Lot], bool]:
        """What this UAV offers this round, and whether in trust: its contracts in trust
        not offered since the last trade, or else its own such contracts that can still
        move this stage."""
        s = self.session
        lots = {c: Lot(c, poi) for c, poi in sorted(self.trust.items()) if c not in s.tested}
        if lots:
            return lots, True
        for c, poi in sorted(self.wallet.contracts.items()):
            if c not in s.tested and s.moves[c] < len(s.members):
                finish, without = (round(f, 6) for f in self.valuer.quote(poi))
                reserve = round(float(self.valuer.reservation(poi)), 6)
                lots[c] = Lot(c, poi, finish, without, reserve)
        return lots, False

    def _offer_fits(self, m: Offer) -> bool:
        """An offer to this UAV is possible: for a lot it announced, no price beyond all the
        money there is, and a swap that fits the auction."""
        r = self.session.round
        if m.contract not in r.lots:
            self.dropped['offer for a lot never announced'] += 1
            return False
        if not self._price_possible(m.price, r.trust or m.swap is not None):
            self.dropped['price beyond all the money there is'] += 1
            return False
        if self._swap_problem(m):
            self.dropped['swap that does not fit the auction'] += 1
            return False
        return True

    def _price_possible(self, price: float, signed: bool) -> bool:
        """No price beyond all the money there is; below zero only where a price may be
        negative (a contract in trust, a swap)."""
        return (-self.max_price if signed else 0) <= price <= self.max_price

    def _swap_problem(self, m: Offer) -> bool:
        """A swap offer outside a rebalancing sale, of a contract that does not exist or
        of the same POI, or with finish steps outside the mission."""
        s, r = self.session, self.session.round
        fields = (m.swap, m.finish, m.finish_after)
        if all(f is None for f in fields):
            return False
        return (any(f is None for f in fields) or s.stage != 1 or r.trust
                or not 0 <= m.swap < len(self.contract_pois)
                or self.contract_pois[m.swap] == r.lots[m.contract].poi
                or not all(0 <= f <= self.horizon for f in (m.finish, m.finish_after)))

    def _surplus(self, m: Offer) -> float | None:
        """What the pair gains by the offer: a sale, its price over what the contract is
        worth to this UAV; a swap, its price plus what the exchange changes this UAV's
        utility by plus the pair's later finish brought forward, at the rebalancing price
        (None: a swap this UAV cannot take)."""
        r = self.session.round
        if m.swap is None:
            return m.price - r.lots[m.contract].reserve
        poi = self.contract_pois[m.swap]
        if self.wallet.holds_poi(poi) or not self.valuer.can_serve(poi) \
                or self.wallet.capital < -m.price:
            return None
        lot = r.lots[m.contract]
        change, after = self.valuer.swap_value(lot.poi, poi)
        forward = max(lot.finish, m.finish) - max(after, m.finish_after)
        return m.price + change + self.config.rebalance_price * forward

    def _publish_award(self, contract: int | None, winner: int | None = None,
                       price: float = 0.0, swap: int | None = None, gain: float = 0.0) -> None:
        """Award one of the round's lots (to ``winner``; None: no sale, of the first lot);
        a contract awarded to another UAV goes into escrow."""
        r = self.session.round
        contract = min(r.lots) if contract is None else contract
        if winner is not None and winner != self.uav:
            held = self.trust if r.trust else self.wallet.contracts
            self.escrow[contract] = held.pop(contract)
        r.award = Award(self._auction(r.index), self.uav, contract, winner, price, swap,
                        round(float(gain), 6), r.trust)
        r.awards[self.uav] = r.award
        self._send_recorded(r.award)

    def _place_in_trust(self, offers) -> None:
        """A contract in trust goes, for nothing, to whoever values it most, this UAV
        included (of the lots, the placement valued most; ties to the lower contract,
        then to this UAV, then to the lower bidder); with no offer this UAV keeps one if it
        can, whatever it is worth (someone must fly there), or else keeps them in trust."""
        r = self.session.round
        takers = [(o.price, -o.contract, -b) for b, o in offers]
        for contract, lot in r.lots.items():
            if not self.wallet.holds_poi(lot.poi) and self.valuer.can_serve(lot.poi):
                own = max(self.valuer.marginal(lot.poi), -self.max_price)
                takers.append((own, -contract, self.n_uavs))
            elif contract not in self.unplaced and not any(o.contract == contract
                                                           for _, o in offers):
                self.unplaced.add(contract)
                self.events.append(('warning', f'contract {contract} (POI {lot.poi}): no '
                                               'member can reach it in time; it stays '
                                               'unserved unless a UAV joins that can'))
        if not takers:
            self._publish_award(None)
            return
        value, contract, taker = max(takers)
        winner = self.uav if taker == self.n_uavs else -taker
        self._publish_award(-contract, winner, gain=value)

    def _keep_in_trust_placement(self) -> None:
        """The matching gave this UAV the contract in trust it placed with itself."""
        r = self.session.round
        contract = r.award.contract
        self.wallet.contracts[contract] = self.trust.pop(contract)
        self.valuer.gain(r.lots[contract].poi, None, bid=True)
        self.placements += 1
        self.placed_value += r.award.gain

    def _close_sale(self, accepted: bool) -> None:
        """The winner's ack (checked against the award), or its loss: the sale closes, and
        a purchase waiting for it is accepted (this UAV did not sell) or refused."""
        r = self.session.round
        if accepted:
            self._settle(r.award)
        elif r.award.contract in self.escrow:
            self._take_back()
        r.sold = accepted
        if r.purchase is not None:
            purchase, r.purchase = r.purchase, None
            (self._refuse if accepted else self._accept)(purchase)

    def _settle(self, award: Award) -> None:
        r = self.session.round
        self.escrow.pop(award.contract)
        if award.trust:
            self.placements += 1
            return
        self.wallet.capital += award.price
        self.received[award.auction] = award.price
        self.valuer.give(r.lots[award.contract].poi)
        if award.swap is not None:
            self.wallet.contracts[award.swap] = self.contract_pois[award.swap]
            self.valuer.gain(self.contract_pois[award.swap])
        self.trades += 1

    def _take_back(self) -> None:
        r = self.session.round
        contract = r.award.contract
        (self.trust if r.trust else self.wallet.contracts)[contract] = self.escrow.pop(contract)

    def _take_orphans(self) -> None:
        """Contracts that the live members hold fewer of than their POIs still need go into
        this UAV's trust (lowest ids first: which token is re-issued does not matter)."""
        s = self.session
        held = set(self.holdings())
        for claim in s.claims.values():
            if claim.uav in s.members:
                held.update(claim.contracts)
        count = Counter(self.contract_pois[c] for c in held)
        orphans = {}
        for poi, need in enumerate(s.remaining):
            if s.adopt is not None and poi not in s.adopt:
                continue
            free = [c for c in self.contracts_of[poi] if c not in held]
            orphans.update({c: poi for c in free[:max(need - count[poi], 0)]})
        if orphans:
            self.trust.update(orphans)
            self.events.append(('info', f'auctioning contracts {sorted(orphans)} that no '
                                        'live UAV holds'))

    # -- the bidder's side -----------------------------------------------------------------

    def _offer(self, a: Announce, lot: Lot) -> Offer | None:
        """This UAV's offer for an announced lot, priced on its tour at the start of the
        round; None if it cannot or would not buy it."""
        s, r = self.session, self.session.round
        quote = None if lot.finish is None else (lot.finish, lot.finish_without)
        if s.moves[lot.contract] >= len(s.members) or self.wallet.holds_poi(lot.poi) \
                or not self.valuer.can_serve(lot.poi):
            return None
        price = self._bid(lot.poi, quote, a.trust, a.stage)
        offer = Offer(a.seller, lot.contract, price) if price is not None \
            else self._swap_offer(a, lot, quote)
        if offer is not None:
            r.offers[(a.seller, lot.contract)] = (offer, quote)
        return offer

    def _bid(self, poi: int, quote, trust: bool = False, stage: int = 0) -> float | None:
        """This UAV's price for a POI it can serve and does not hold: its marginal value
        (with the finish priced as the seller's stage says), capped by its capital; for a
        contract in trust (paid nothing, and someone must serve it) even a loss, which
        ranks the offers."""
        finish_price = self.config.rebalance_price if stage else self.config.makespan_price
        price = min(self.valuer.marginal(poi, quote, finish_price), self.wallet.capital)
        if trust:
            return round(float(max(price, -self.max_price)), 6)
        return round(float(price), 6) if price > 0 else None

    def _swap_offer(self, a: Announce, lot: Lot, quote) -> Offer | None:
        """In a rebalancing stage, a member that would not buy the contract outright may
        offer one of its own for it, if the exchange brings the pair's later finish
        forward (the seller weighs that, knowing both sides). It may be the one it auctions
        itself this round: the matching makes only one of the two trades, and a winner
        accepts only once its own sale closed, with the contract back in its wallet."""
        s = self.session
        if a.stage != 1 or a.trust or quote is None:
            return None
        own = {poi: c for c, poi in sorted(self.wallet.contracts.items())
               if s.moves[c] < len(s.members)}
        found = self.valuer.swap_offer(lot.poi, quote, list(own))
        if found is None:
            return None
        out, value, finish, after = found
        price = round(float(min(value, self.wallet.capital)), 6)
        return Offer(a.seller, lot.contract, price, own[out], round(finish, 6),
                     round(after, 6))

    def _accept(self, m: Award) -> None:
        """Take the contract the matching gave this UAV, if the award is what it offered
        and it still can; acknowledge either way."""
        if (m.auction, Ack) in self.journal:
            return                      # answered once: an award is never answered twice
        r = self.session.round
        offer, quote = r.offers.get((m.seller, m.contract), (None, None))
        expected = 0.0 if m.trust else getattr(offer, 'price', None)
        if offer is None or m.price != expected or m.swap != offer.swap:
            self.dropped['award not matching this UAV\'s offer'] += 1
            self._refuse(m)
            return
        poi = self.contract_pois[m.contract]
        ok = (not self.wallet.holds_poi(poi) and self.wallet.capital >= m.price
              and self.valuer.can_serve(poi)
              and (m.swap is None or m.swap in self.wallet.contracts))
        if ok:
            if m.swap is not None:
                self.valuer.give(self.wallet.contracts.pop(m.swap))
            self.wallet.contracts[m.contract] = poi
            self.wallet.capital -= m.price
            self.paid[m.auction] = m.price
            self.valuer.gain(poi, quote, bid=m.swap is None)
            if m.trust:
                self.placed_value += offer.price
        self._ack(m, ok)

    def _refuse(self, m: Award) -> None:
        self._ack(m, False)

    def _ack(self, m: Award, accepted: bool) -> None:
        if (m.auction, Ack) in self.journal:
            return
        if self.active and self.session.round.index == parse_auction(m.auction)[1] // self.n_uavs:
            self.session.round.answered.add(m.seller)
        self._send_recorded(Ack(m.auction, self.uav, m.seller, m.contract, m.price, accepted,
                                m.swap))

    def _send_recorded(self, message: Message) -> None:
        self.journal[(message.auction, type(message))] = message
        self._publish(message)

    def _publish(self, message: Message) -> None:
        self.sent[type(message).__name__.lower()] += 1
        self.bus.publish(message)


class LocalBus:
    """In-process broadcast without faults: every message reaches every other agent (one
    addressed to a UAV only that UAV), in publish order (the trainer's allocations use it;
    missions use the network)."""

    def __init__(self):
        self.agents: list[MarketAgent] = []
        self.queue: deque = deque()
        self.delivered = 0

    def attach(self, agent: MarketAgent) -> None:
        self.agents.append(agent)

    def publish(self, message: Message) -> None:
        self.queue.append(message)

    def drain(self, now: float = 0.0) -> None:
        while self.queue:
            self.deliver(self.queue.popleft(), now)

    def deliver(self, message: Message, now: float = 0.0) -> None:
        for agent in self.agents:
            if agent.uav != message.sender and (not isinstance(message, ADDRESSED)
                                                or agent.uav == message.auctioneer):
                agent.on_message(message, now)
                self.delivered += 1


def run_session(agents, session: int, now: float = 0.0, remaining=()) -> bool:
    """Run one session among in-process agents sharing a :class:`LocalBus`; True if converged.

    Starting an agent may already publish (its first announcement), so each is started and
    the bus drained in id order, exactly as messages would arrive over ROS.
    """
    agents = sorted(agents, key=lambda a: a.uav)
    peers = [a.uav for a in agents]
    bus = agents[0].bus
    for agent in agents:
        agent.begin(session, peers, now, remaining)
    bus.drain(now)
    return all(a.session.converged for a in agents)
