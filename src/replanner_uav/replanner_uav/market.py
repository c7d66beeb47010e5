"""The contract market as message-driven state machines, one per UAV, that keep their
invariants on a bus that loses, duplicates and reorders messages, among UAVs that may die.

A market *session* runs at one step of the mission among its *members* (the live UAVs of
the tick). It is a sequence of *turns*; turn ``t`` belongs to UAV ``t mod N`` (N UAVs in the
scenario), and the turn of a UAV that is not a member passes at once. On its turn a UAV
announces one of:

- a *sale* of the contract worth least to it that it has not offered since the last trade,
  with the steps at which its tour would end with and without it. Every other member
  answers with an offer (its own marginal value of the contract, capped by its capital;
  with ``market.makespan_price`` this includes what the move brings the pair's later
  finish forward) or a pass. The seller awards the best offer (ties to the lower id) if it
  beats what the contract is worth to the seller by more than ``min_gain``;
- a *turn pass* (nothing left to offer), which every member acknowledges with a pass;
- a *roll call*, in the first turn of a session at which the set of live UAVs changed:
  every member answers with a claim of all it holds, and the caller takes in trust, to
  auction ahead of its own, the contracts that live UAVs hold fewer of than their POIs
  still need (those of UAVs lost, and whatever they were buying when they died).

Once a full round of turns passes without a trade, the session's second stage
*rebalances* (with ``market.rebalance_price`` > 0): every contract may be offered again,
tours are kept in their shortest order, a step of the pair's later finish is priced at
``rebalance_price``, and a member that would not buy outright may offer a *swap*: one of
its own contracts in exchange, a price on top (negative: it asks to be paid) and its
finish steps now and after. The seller takes the offer that raises the pair's estimated
utility (plus, for a swap, the pair's finish brought forward at that price) the most.
Each announcement carries its stage, and bidders price by it.

A trade is a handshake with escrow: on the award the seller moves the contract out of its
wallet; the winner checks the award against its own offer, takes the contract, pays and
acknowledges; the seller, checking the ack against its own award, is paid. Money is
conserved (capital plus payments in flight, ``paid`` minus ``received``), a contract
never has two live holders, and a contract in escrow goes back to the seller only if the
winner is lost; in a swap the winner hands its own contract over with its ack (if the
seller dies before it takes it, the roll call re-places it). Every trade raises the
pair's estimated utility by more than ``min_gain``; each UAV offers each contract at
most once between trades, and a contract changes hands at most once per member in each
stage of a session, so sessions end: when a full round of N turns has passed in the last
stage.

Robustness: every message is idempotent. The side that waits re-sends (the seller its
announcement until every member answered, then its award until the winner acknowledged;
a bidder its answer until the turn closes), with backoff, and a message about a turn a
UAV has already closed is answered from its journal with what it sent then (the answer,
the award or the ack). Messages ahead of a UAV's state wait in a bounded buffer. A
member the world reports lost leaves the session at once (its turn passes, awards to it
are taken back). Deadlines are in the caller's clock (seconds, or simulated seconds in
the in-process network). A member still waiting for an announcement nudges its seller;
a seller whose session is over (it saw the last passes, the member did not, since a seller
lost mid-auction leaves its peers with different counts of passes) then passes that turn.
Only as a last resort against a peer that is alive but never answers does a silent turn
pass after ``turn_timeout``, or a seller decide with the offers at hand after
``offer_timeout``.
"""
from __future__ import annotations

import math
from collections import Counter, defaultdict, deque
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from replanner_msgs_py.messages import (ADDRESSED, Ack, Announce, Award, Claim, Message,
                                        Nudge, Offer, Pass, parse_auction)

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
    def gain(self, poi: int) -> None: ...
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


def initial_deal(redundancy, uavs, seed: int) -> dict[int, dict[int, int]]:
    """Deal every contract at random and evenly, never two contracts of one POI to one UAV.

    POIs come in random order and each gives its contracts to that many of the least-loaded
    UAVs, so holdings never differ by more than one. A pure function of the scenario seed and
    the UAV set, so that every UAV computes the same deal on its own.
    """
    rng = np.random.default_rng([seed, 0x5EED])
    uavs = sorted(uavs)
    rank = dict(zip(uavs, rng.permutation(len(uavs)).tolist()))
    first = np.cumsum([0] + list(redundancy))
    held: dict[int, dict[int, int]] = {u: {} for u in uavs}
    for poi in rng.permutation(len(redundancy)).tolist():
        takers = sorted(uavs, key=lambda u: (len(held[u]), rank[u]))[:redundancy[poi]]
        for copy, uav in enumerate(takers):
            held[uav][int(first[poi]) + copy] = poi
    return held


MARKET_RULES = 12
"""Version of the trading rules (bumped when a change alters outcomes; caches key on it)."""
MAX_PENDING = 1000
"""Messages kept waiting for their turn at most (a flood of future ones cannot grow memory)."""
STUCK_AFTER = {'bid': 2, 'awarded': 2, 'award': 4}
"""Turn timeouts after which a turn a live peer never finished ends without a sale: a
member waiting for the award or the winner's ack, a seller waiting for the winner's ack
(longest: taking the contract back is safe only once the winner's ack cannot be on its
way)."""
RETRY_CAP = 4
"""The re-send interval doubles up to this many times ``market.retry_interval``."""

SELLER_PHASES = ('collect', 'award')
"""The seller waits for every member's answer, then (a sale) for the winner's ack."""
MEMBER_PHASES = ('wait', 'bid', 'awarded')
"""A member waits for the announcement, then for the award, then for the winner's ack."""


@dataclass
class _Session:
    id: int
    members: set
    remaining: tuple
    """Visits each POI still needs, from the tick the session started at."""
    roll: bool = False
    """A roll call is still due (the set of live UAVs changed)."""
    turn: int = 0
    quiet: int = 0
    tested: set = field(default_factory=set)
    moves: Counter = field(default_factory=Counter)
    """Times this UAV saw each contract change hands this session (as seller or third
    party): nobody bids for one that moved once per member, so a session ends even when
    bids price the pair's finish (no potential bounds those trades)."""
    stage: int = 0
    """0 while trading, 1 once the trades converged and the tours are being rebalanced."""
    done: bool = False
    converged: bool = False
    # The current turn.
    auction: str = ''
    seller: int = -1
    phase: str = 'wait'
    kind: str = ''
    """What the seller announced: 'sale', 'pass' or 'roll'."""
    contract: int | None = None
    poi: int | None = None
    trust: bool = False
    reserve: float = 0.0
    answers: dict = field(default_factory=dict)
    finish: float | None = None
    """The seller's announced finish step with the contract."""
    winner: int | None = None
    price: float = 0.0
    swap: int | None = None
    """The winner's contract that goes to the seller in exchange."""
    started: float = 0.0
    retry_at: float = 0.0
    retry_gap: float = 0.0
    heard: dict = field(default_factory=dict)
    """When this UAV last heard each member say anything about this session."""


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
        self.journal: dict[str, Message] = {}
        """The last message this UAV sent about each auction of the latest sessions."""
        self._republished: dict[tuple, float] = {}
        self.unanswered: dict[str, tuple[int, ...]] = {}
        """What this UAV held when it closed a turn it never answered, by auction."""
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
        self.timeouts = 0
        self.resent = 0

    # -- session control -------------------------------------------------------------------

    def begin(self, session: int, members, now: float, remaining=(), roll: bool = False) -> None:
        self.session = _Session(session, set(members) | {self.uav}, tuple(remaining), roll)
        self._entrust_unservable()
        self.journal = {a: m for a, m in self.journal.items()
                        if parse_auction(a)[0] >= session - 1}
        self.unanswered = {a: h for a, h in self.unanswered.items()
                           if parse_auction(a)[0] >= session - 1}
        self._republished = {k: t for k, t in self._republished.items()
                             if parse_auction(k[0])[0] >= session - 1}
        self._start_turn(now)
        self._drain(now)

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
        """Members the world reports lost leave the session at once."""
        s = self.session
        lost = (set(uavs) & s.members) - {self.uav} if s is not None else set()
        if not lost:
            return
        s.members -= lost
        if s.done:
            return
        if s.phase == 'award' and s.winner in lost:
            self._take_back()
            self._end_turn('no_sale', now)
        elif s.phase == 'awarded' and s.winner in lost:
            self._end_turn('no_sale', now)
        elif s.phase in ('wait', 'bid') and s.seller in lost:
            if s.phase == 'bid':
                # Whatever award may still be on its way, this UAV refuses it: peers that
                # saw one go to it learn so when they ask.
                self.journal[s.auction] = Ack(s.auction, self.uav, s.seller, s.contract, 0.0,
                                              False)
            self._end_turn('pass', now)
        elif s.phase == 'collect':
            self._maybe_decide(now)
        self._drain(now)

    def tick(self, now: float) -> None:
        """Re-send what is unanswered; act on the fallback deadlines."""
        s = self.session
        if not self.active:
            return
        if s.phase == 'collect' and s.kind in ('sale', 'pass') \
                and now >= self._offer_deadline():
            self.timeouts += 1
            self._decide(now)
        elif s.phase == 'wait' and now - s.started >= self.config.turn_timeout:
            self.timeouts += 1
            self.events.append(('warning', f'turn {s.auction} of UAV {s.seller} was silent'))
            self._end_turn('pass', now)
        elif s.phase in STUCK_AFTER and \
                now - s.started >= STUCK_AFTER[s.phase] * self.config.turn_timeout:
            self.timeouts += 1
            self._give_up(now)
        elif now >= s.retry_at:
            self._resend(now)
        self._drain(now)

    def _give_up(self, now: float) -> None:
        """A live peer started a turn with this UAV and never finished it (an award that
        never came, an ack that never came): the turn ends without a sale. A member
        refuses whatever award may still come; a seller takes its contract back (an
        honest winner's ack cannot stay lost that long while the seller re-sends)."""
        s = self.session
        waited_for = s.winner if s.phase in ('award', 'awarded') else s.seller
        self.events.append(('warning', f'turn {s.auction}: UAV {waited_for} never finished '
                                       'it; ending it without a sale'))
        if s.phase == 'bid':
            self.journal[s.auction] = Ack(s.auction, self.uav, s.seller, s.contract, 0.0,
                                          False)
        elif s.phase == 'award':
            self._take_back()
        self._end_turn('no_sale', now)

    def _offer_deadline(self) -> float:
        """When the seller decides without the members still to answer: once one of them
        has said nothing about this session for ``offer_timeout`` (a member still busy with
        an earlier turn keeps re-sending there), and at the latest ``turn_timeout`` after
        the announcement."""
        s = self.session
        missing = s.members - {self.uav} - set(s.answers)
        silent_since = min((max(s.heard.get(m, s.started), s.started) for m in missing),
                           default=s.started)
        return min(silent_since + self.config.offer_timeout,
                   s.started + self.config.turn_timeout)

    def _resend(self, now: float) -> None:
        s = self.session
        mine = Nudge(s.auction, self.uav, s.seller) if s.phase == 'wait' else self.journal.get(s.auction)
        if mine is not None:
            self.resent += 1
            self._publish(mine)
        s.retry_gap = min(2 * s.retry_gap, RETRY_CAP * self.config.retry_interval)
        s.retry_at = now + s.retry_gap

    # -- messages --------------------------------------------------------------------------

    def on_message(self, message: Message, now: float) -> None:
        """Handle one market message. Topics need not keep causal order between them, so a
        message that comes early (an ack before its award, the next turn's announcement, the
        next session) waits in a buffer until the state it needs; one about a closed turn is
        answered from the journal if its sender is waiting for this UAV."""
        if message.sender == self.uav:
            return
        where = parse_auction(message.auction)
        if where is None:
            self.dropped['malformed auction id'] += 1
            return
        if isinstance(message, ADDRESSED) and message.auctioneer != where[1] % self.n_uavs:
            self.dropped['answer addressed to a UAV that is not the seller'] += 1
            return
        if self.session is not None and where[0] == self.session.id:
            self.session.heard[message.sender] = now
        self.pending.append(message)
        self._drain(now)

    def _drain(self, now: float) -> None:
        progress = True
        while progress and self.pending:
            progress = False
            for message in list(self.pending):
                verdict = self._try(message, now)
                if verdict != 'wait':
                    self.pending.remove(message)
                    progress = progress or verdict == 'done'

    def _try(self, message: Message, now: float) -> str:
        """'done' (applied), 'drop' (stale, answered if need be, or refused) or 'wait'."""
        session, turn = parse_auction(message.auction)
        s = self.session
        if s is not None and isinstance(message, Nudge):
            self._on_nudge(message, session, turn, now)
            return 'drop'
        if s is None or session > s.id or (session == s.id and turn > s.turn and not s.done):
            return 'wait'
        if session < s.id or turn < s.turn or s.done:
            self._answer_late(message, now)
            return 'drop'
        if message.sender not in s.members:
            self.dropped['not a member of the session'] += 1
            return 'drop'
        handler = {Announce: self._on_announce, Offer: self._on_answer, Pass: self._on_answer,
                   Claim: self._on_answer, Award: self._on_award, Ack: self._on_ack}
        verdict = handler[type(message)](message, now)
        if verdict == 'drop':
            self._answer_late(message, now)
        return verdict

    def _on_nudge(self, m: Nudge, session: int, turn: int, now: float) -> None:
        """A member waits for this UAV's announcement: send it again; or, when this UAV's
        session is over (the member saw the session go on), pass that turn. A nudge for a
        turn this UAV has not reached yet needs nothing: it will announce there."""
        s = self.session
        if turn % self.n_uavs != self.uav:
            return
        mine = self.journal.get(m.auction)
        if mine is not None:
            self._republish(mine, now)
        elif session == s.id and s.done and turn >= s.turn:
            self._send_recorded(Announce(m.auction, session, turn, self.uav, None, None))

    def _answer_late(self, message: Message, now: float) -> None:
        """Answer a peer that is still waiting on a turn this UAV has closed: the seller
        re-sends its close (the award), the winner its ack, a member its answer. A member
        that closed a turn without answering it (its announcement was lost, the turn timed
        out) answers now: a pass, or for a roll call what it held when it closed the turn,
        so that the claims of a roll call all describe the same point of the session."""
        mine = self.journal.get(message.auction)
        if mine is None:
            if isinstance(message, Announce):
                held = self.unanswered.get(message.auction, self.holdings())
                self._send_recorded(
                    Claim(message.auction, self.uav, message.seller, held) if message.roll
                    else Pass(message.auction, self.uav, message.seller))
            return
        waiting_for_answer = isinstance(message, Announce) and \
            isinstance(mine, (Offer, Pass, Claim, Ack))
        waiting_for_close = isinstance(message, (Offer, Pass, Claim)) and \
            isinstance(mine, (Award, Ack))
        waiting_for_ack = isinstance(message, Award) and isinstance(mine, Ack)
        if waiting_for_answer or waiting_for_close or waiting_for_ack:
            self._republish(mine, now)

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

    # -- a member's side -------------------------------------------------------------------

    def _on_announce(self, m: Announce, now: float) -> str:
        s = self.session
        if m.seller != s.seller or s.phase != 'wait':
            return 'drop'
        problem = self._announce_problem(m)
        if problem:
            self.dropped[problem] += 1
            return 'drop'
        s.contract, s.poi, s.trust = m.contract, m.poi, m.trust
        if m.roll:
            s.roll = False
            self._send_recorded(Claim(m.auction, self.uav, m.seller, self.holdings()))
            self._end_turn('roll', now)
            return 'done'
        if m.contract is None:
            self._send_recorded(Pass(m.auction, self.uav, m.seller))
            self._end_turn('pass', now)
            return 'done'
        quote = None if m.finish is None or m.finish_without is None \
            else (m.finish, m.finish_without)
        offer = None
        if s.moves[m.contract] < len(s.members) and not self.wallet.holds_poi(m.poi) \
                and self.valuer.can_serve(m.poi):
            price = self._bid(m.poi, quote, m.trust, m.stage)
            offer = Offer(m.auction, self.uav, m.seller, price) if price is not None \
                else self._swap_offer(m, quote)
        self._set_phase('bid', now)
        self._send_recorded(offer or Pass(m.auction, self.uav, m.seller))
        return 'done'

    def _announce_problem(self, m: Announce) -> str:
        """Why an announcement cannot be what it says ('' when it can)."""
        if m.session != self.session.id or m.auction != f'{m.session}:{m.turn}':
            return 'announcement that contradicts its auction id'
        if m.stage not in (0, 1):
            return 'announcement of a stage that does not exist'
        if m.contract is None:
            return '' if m.poi is None and not m.trust else 'turn pass naming a contract'
        if m.roll or not 0 <= m.contract < len(self.contract_pois) \
                or self.contract_pois[m.contract] != m.poi:
            return 'announced contract does not exist'
        steps = [f for f in (m.finish, m.finish_without) if f is not None]
        if m.trust != (not steps) or len(steps) == 1 \
                or any(not 0 <= f <= self.horizon for f in steps):
            return 'finish step outside the mission'
        return ''

    def _bid(self, poi: int, quote, trust: bool = False, stage: int = 0) -> float | None:
        """This UAV's offer for a POI it can serve and does not hold: its marginal value
        (with the finish priced as the seller's stage says), capped by its capital; for a
        contract in trust (paid nothing, and someone must serve it) even a loss, which
        ranks the offers."""
        finish_price = self.config.rebalance_price if stage else self.config.makespan_price
        price = min(self.valuer.marginal(poi, quote, finish_price), self.wallet.capital)
        if trust:
            return round(float(max(price, -self.max_price)), 6)
        return round(float(price), 6) if price > 0 else None

    def _swap_offer(self, m: Announce, quote) -> Offer | None:
        """In a rebalancing stage, a member that would not buy the contract outright may
        offer one of its own for it, if the exchange brings the pair's later finish
        forward (the seller weighs that, knowing both sides)."""
        s = self.session
        if m.stage != 1 or m.trust or quote is None:
            return None
        own = {poi: c for c, poi in sorted(self.wallet.contracts.items())
               if s.moves[c] < len(s.members)}
        found = self.valuer.swap_offer(m.poi, quote, list(own))
        if found is None:
            return None
        out, value, finish, after = found
        price = round(float(min(value, self.wallet.capital)), 6)
        return Offer(m.auction, self.uav, m.seller, price, own[out], round(finish, 6), round(after, 6))

    def _on_award(self, m: Award, now: float) -> str:
        s = self.session
        if m.seller != s.seller or s.phase not in MEMBER_PHASES:
            return 'drop'
        if (s.contract is not None and m.contract != s.contract) \
                or not self._price_possible(m.price, m.swap is not None) \
                or (m.winner is not None and not 0 <= m.winner < self.n_uavs) \
                or (m.swap is not None and not 0 <= m.swap < len(self.contract_pois)):
            self.dropped['award that contradicts the auction'] += 1
            return 'drop'
        if m.winner is None or m.winner not in s.members:
            self._end_turn('no_sale', now)   # a winner lost: the seller takes it back
        elif m.winner == m.seller:       # a contract in trust the seller keeps itself
            s.moves[m.contract] += 1
            self._end_turn('trade', now)
        elif m.winner == self.uav:
            return self._accept(m, now)
        elif s.phase != 'awarded':      # a copy of the award must not restart the clock
            s.winner, s.price, s.contract, s.swap = m.winner, m.price, m.contract, m.swap
            self._set_phase('awarded', now)
        return 'done'

    def _accept(self, m: Award, now: float) -> str:
        s = self.session
        mine = self.journal.get(m.auction)
        expected = 0.0 if s.trust else getattr(mine, 'price', None)
        if s.phase != 'bid' or not isinstance(mine, Offer) or m.price != expected \
                or m.swap != mine.swap:
            self.dropped['award not matching this UAV\'s offer'] += 1
            if s.phase == 'bid':      # refused at once: the seller need not wait for an ack
                self._send_recorded(Ack(m.auction, self.uav, m.seller, m.contract, m.price,
                                        False, m.swap))
                self._end_turn('no_sale', now)
                return 'done'
            return 'drop'
        poi = s.poi
        ok = (not self.wallet.holds_poi(poi) and self.wallet.capital >= m.price
              and self.valuer.can_serve(poi)
              and (m.swap is None or m.swap in self.wallet.contracts))
        if ok:
            if m.swap is not None:
                self.valuer.give(self.wallet.contracts.pop(m.swap))
            self.wallet.contracts[m.contract] = poi
            self.wallet.capital -= m.price
            self.paid[m.auction] = m.price
            self.valuer.gain(poi)
            if s.trust:
                self.placed_value += mine.price
        self._send_recorded(Ack(m.auction, self.uav, m.seller, m.contract, m.price, ok,
                                m.swap))
        self._end_turn('trade' if ok else 'no_sale', now)
        return 'done'

    def _on_ack(self, m: Ack, now: float) -> str:
        s = self.session
        if m.seller != s.seller or (s.contract is not None and m.contract != s.contract):
            self.dropped['ack that contradicts the auction'] += 1
            return 'drop'
        if s.phase == 'award':
            return self._settle(m, now)
        if s.phase not in MEMBER_PHASES:
            return 'drop'
        if s.winner is not None and (m.winner != s.winner or m.swap != s.swap
                                     or (m.accepted and m.price != s.price)):
            self.dropped['ack that contradicts the award'] += 1
            return 'drop'
        if m.accepted:
            s.moves[m.contract] += 1
            if m.swap is not None:
                s.moves[m.swap] += 1
        self._end_turn('trade' if m.accepted else 'no_sale', now)
        return 'done'

    # -- the seller's side -----------------------------------------------------------------

    def _announce(self, now: float) -> None:
        s = self.session
        s.kind, s.trust, s.contract, s.poi = 'pass', False, None, None
        finish = without = None
        if s.roll:
            s.roll, s.kind = False, 'roll'
        else:
            trusted = [c for c in sorted(self.trust) if c not in s.tested]
            contract = trusted[0] if trusted else self._pick_for_sale()
            if contract is not None:
                s.kind, s.contract, s.trust = 'sale', contract, bool(trusted)
                s.poi = self.trust[contract] if s.trust else self.wallet.contracts[contract]
                s.reserve = 0.0 if s.trust else self.valuer.reservation(s.poi)
                # Contracts in trust go for nothing, with no finish steps: bidders bid their
                # own gain.
                if not s.trust:
                    finish, without = (round(f, 6) for f in self.valuer.quote(s.poi))
                    s.finish = finish
                s.tested.add(contract)
                self.auctions += 1
        s.answers = {}
        self._set_phase('collect', now)
        self._send_recorded(Announce(s.auction, s.id, s.turn, self.uav, s.contract, s.poi,
                                     finish, without, s.trust, s.kind == 'roll', s.stage))
        self._maybe_decide(now)

    def _pick_for_sale(self) -> int | None:
        """The untested contract that is worth least to this UAV (unreachable ones first)."""
        s = self.session
        candidates = [c for c in sorted(self.wallet.contracts) if c not in s.tested]
        if not candidates:
            return None
        return min(candidates,
                   key=lambda c: (self.valuer.reservation(self.wallet.contracts[c]), c))

    def _on_answer(self, m: Offer | Pass | Claim, now: float) -> str:
        s = self.session
        if s.phase != 'collect' or s.seller != self.uav or m.sender in s.answers:
            return 'drop'
        expected = {'sale': (Offer, Pass), 'pass': (Pass,), 'roll': (Claim,)}[s.kind]
        if not isinstance(m, expected):
            self.dropped['answer that does not fit the announcement'] += 1
            return 'drop'
        if isinstance(m, Offer):
            if not self._price_possible(m.price, s.trust or m.swap is not None):
                self.dropped['price beyond all the money there is'] += 1
                return 'drop'
            if self._swap_problem(m):
                self.dropped['swap that does not fit the auction'] += 1
                return 'drop'
        if isinstance(m, Claim) and not all(0 <= c < len(self.contract_pois)
                                            for c in m.contracts):
            self.dropped['claim of a contract that does not exist'] += 1
            return 'drop'
        s.answers[m.sender] = m
        self._maybe_decide(now)
        return 'done'

    def _price_possible(self, price: float, signed: bool) -> bool:
        """No price beyond all the money there is; below zero only where a price may be
        negative (a contract in trust, a swap)."""
        return (-self.max_price if signed else 0) <= price <= self.max_price

    def _swap_problem(self, m: Offer) -> bool:
        """A swap offer outside a rebalancing sale, of a contract that does not exist or
        of the same POI, or with finish steps outside the mission."""
        s = self.session
        fields = (m.swap, m.finish, m.finish_after)
        if all(f is None for f in fields):
            return False
        return (any(f is None for f in fields) or s.stage != 1 or s.trust
                or not 0 <= m.swap < len(self.contract_pois)
                or self.contract_pois[m.swap] == s.poi
                or not all(0 <= f <= self.horizon for f in (m.finish, m.finish_after)))

    def _maybe_decide(self, now: float) -> None:
        s = self.session
        if s.phase == 'collect' and s.members - {self.uav} <= set(s.answers):
            self._decide(now)

    def _decide(self, now: float) -> None:
        s = self.session
        if s.kind == 'pass':
            self._end_turn('pass', now)
            return
        if s.kind == 'roll':
            self._take_orphans()
            self._end_turn('roll', now)
            return
        offers = [m for bidder, m in s.answers.items()
                  if isinstance(m, Offer) and bidder in s.members]
        if s.trust:
            best = max(((m.price, -m.bidder) for m in offers), default=None)
            self._place_in_trust(best, now)
            return
        surplus = {m.bidder: self._surplus(m) for m in offers}
        best = max(((gain, -bidder) for bidder, gain in surplus.items()
                    if gain is not None), default=None)
        if best is None or best[0] <= self.config.min_gain:
            self._close_without_sale(now)
        else:
            self._award(s.answers[-best[1]], now)

    def _surplus(self, m: Offer) -> float | None:
        """What the pair gains by the offer: a sale, its price over what the contract is
        worth to this UAV; a swap, its price plus what the exchange changes this UAV's
        utility by plus the pair's later finish brought forward, at the rebalancing price
        (None: a swap this UAV cannot take)."""
        s = self.session
        if m.swap is None:
            return m.price - s.reserve
        poi = self.contract_pois[m.swap]
        if self.wallet.holds_poi(poi) or not self.valuer.can_serve(poi) \
                or self.wallet.capital < -m.price:
            return None
        change, after = self.valuer.swap_value(s.poi, poi)
        forward = max(s.finish, m.finish) - max(after, m.finish_after)
        return m.price + change + self.config.rebalance_price * forward

    def _award(self, offer: Offer, now: float) -> None:
        s = self.session
        held = self.trust if s.trust else self.wallet.contracts
        self.escrow[s.contract] = held.pop(s.contract)
        s.winner, s.price, s.swap = offer.bidder, offer.price, offer.swap
        self._set_phase('award', now)
        self._send_recorded(Award(s.auction, self.uav, s.contract, offer.bidder, offer.price,
                                  offer.swap))

    def _close_without_sale(self, now: float) -> None:
        s = self.session
        self._send_recorded(Award(s.auction, self.uav, s.contract, None, 0.0))
        self._end_turn('no_sale', now)

    def _place_in_trust(self, best, now: float) -> None:
        """A contract in trust goes, for nothing, to whoever values it most, this UAV
        included; with no offer this UAV keeps it if it can, whatever it is worth (someone
        must fly there), or else keeps it in trust."""
        s = self.session
        able = not self.wallet.holds_poi(s.poi) and self.valuer.can_serve(s.poi)
        own = self.valuer.marginal(s.poi) if able else None
        if able and (best is None or own >= best[0]):
            self.wallet.contracts[s.contract] = self.trust.pop(s.contract)
            self.valuer.gain(s.poi)
            self.placements += 1
            self.placed_value += own
            self._send_recorded(Award(s.auction, self.uav, s.contract, self.uav, 0.0))
            self._end_turn('trade', now)
        elif best is not None:
            self._award(Offer(s.auction, -best[1], self.uav, 0.0), now)
        else:
            if not able and s.contract not in self.unplaced:
                self.unplaced.add(s.contract)
                self.events.append(('warning', f'contract {s.contract} (POI {s.poi}): no '
                                               'member can reach it in time; it stays '
                                               'unserved unless a UAV joins that can'))
            self._close_without_sale(now)

    def _settle(self, m: Ack, now: float) -> str:
        """The winner's ack, checked against this seller's own award."""
        s = self.session
        if (m.auction, m.winner, m.contract, m.price, m.swap) != (
                s.auction, s.winner, s.contract, s.price, s.swap):
            self.dropped['ack that contradicts the award'] += 1
            return 'drop'
        if not m.accepted:
            self._take_back()
            self._end_turn('no_sale', now)
            return 'done'
        self.escrow.pop(s.contract)
        if s.trust:
            self.placements += 1
        else:
            self.wallet.capital += m.price
            self.received[m.auction] = m.price
            self.valuer.give(s.poi)
            if m.swap is not None:
                self.wallet.contracts[m.swap] = self.contract_pois[m.swap]
                self.valuer.gain(self.contract_pois[m.swap])
                s.moves[m.swap] += 1
            self.trades += 1
        s.moves[s.contract] += 1
        self._end_turn('trade', now)
        return 'done'

    def _take_back(self) -> None:
        s = self.session
        (self.trust if s.trust else self.wallet.contracts)[s.contract] = \
            self.escrow.pop(s.contract)

    def _take_orphans(self) -> None:
        """Contracts that the live members hold fewer of than their POIs still need go into
        this UAV's trust (lowest ids first: which token is re-issued does not matter)."""
        s = self.session
        held = set(self.holdings())
        for claim in s.answers.values():
            if claim.sender in s.members:
                held.update(claim.contracts)
        count = Counter(self.contract_pois[c] for c in held)
        orphans = {}
        for poi, need in enumerate(s.remaining):
            free = [c for c in self.contracts_of[poi] if c not in held]
            orphans.update({c: poi for c in free[:max(need - count[poi], 0)]})
        if orphans:
            self.trust.update(orphans)
            self.events.append(('info', f'auctioning contracts {sorted(orphans)} that no '
                                        'live UAV holds'))

    # -- turns -----------------------------------------------------------------------------

    def _start_turn(self, now: float) -> None:
        s = self.session
        while True:
            if s.quiet >= self.n_uavs and s.stage == 0 and self.config.rebalance_price > 0:
                self._start_rebalancing()
            if s.quiet >= self.n_uavs or s.turn >= self.config.max_turns:
                s.done, s.converged = True, s.quiet >= self.n_uavs
                self.valuer.settle()
                return
            s.seller = s.turn % self.n_uavs
            if s.seller in s.members:
                break
            s.quiet += 1     # the turn of a UAV that is not in the session passes at once
            s.turn += 1
        s.auction = f'{s.id}:{s.turn}'
        s.contract = s.poi = s.winner = s.swap = s.finish = None
        s.trust, s.kind, s.answers = False, '', {}
        self._set_phase('wait', now)
        if s.seller == self.uav:
            self._announce(now)

    def _start_rebalancing(self) -> None:
        """A full round passed without a trade: every contract may be offered, and move,
        again, now priced for the pair's finish (the session still ends: each stage
        bounds the moves of every contract)."""
        s = self.session
        s.stage, s.quiet = 1, 0
        s.tested.clear()
        s.moves.clear()
        self.valuer.rebalance()

    def _set_phase(self, phase: str, now: float) -> None:
        s = self.session
        s.phase, s.started = phase, now
        s.retry_gap = self.config.retry_interval
        s.retry_at = now + s.retry_gap

    def _end_turn(self, outcome: str, now: float) -> None:
        s = self.session
        if s.auction not in self.journal:
            self.unanswered[s.auction] = self.holdings()
        s.quiet = s.quiet + 1 if outcome == 'pass' else 0
        if outcome == 'trade':
            s.tested.clear()
        s.turn += 1
        self._start_turn(now)

    def _send_recorded(self, message: Message) -> None:
        self.journal[message.auction] = message
        self._publish(message)

    def _publish(self, message: Message) -> None:
        self.sent[type(message).__name__.lower()] += 1
        self.bus.publish(message)


class LocalBus:
    """In-process broadcast without faults: every message reaches every other agent (an
    answer only its seller), in publish order (the trainer's allocations use it; missions
    use the network)."""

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
            message = self.queue.popleft()
            for agent in self.agents:
                if agent.uav != message.sender and (not isinstance(message, ADDRESSED)
                                                    or agent.uav == message.auctioneer):
                    agent.on_message(message, now)
                    self.delivered += 1


def run_session(agents, session: int, now: float = 0.0, remaining=()) -> bool:
    """Run one session among in-process agents sharing a :class:`LocalBus`; True if converged.

    Starting an agent may already publish (the first seller's announcement), so each is
    started and the bus drained in id order, exactly as messages would arrive over ROS.
    """
    agents = sorted(agents, key=lambda a: a.uav)
    peers = [a.uav for a in agents]
    bus = agents[0].bus
    for agent in agents:
        agent.begin(session, peers, now, remaining)
    bus.drain(now)
    return all(a.session.converged for a in agents)
