"""The contract market as message-driven state machines, one per UAV.

A market *session* is a sequence of *turns*. The UAVs of the session take turns in id order;
on its turn a UAV either auctions one contract it has not yet offered since the last trade
(announce), or passes the turn. The announcement carries the steps at which the seller's
tour would end with and without the contract. Every other UAV answers with an offer (its
own marginal value of the contract, capped by its capital; with ``market.makespan_price``
this includes what the move brings the pair's later finish forward) or a pass. The seller
awards the best offer (ties to the lower id) if it beats what the contract is worth to the
seller by more than ``min_gain``; the winner pays on the award and acknowledges, and the
seller is paid on the ack. Every trade raises the pair's estimated utility (their tours'
values, plus the priced change of the pair's later finish) by more than ``min_gain``; each
UAV offers each contract at most once between trades, and a contract changes hands at most
once per peer in a session, so a session ends: when every UAV in a row has passed its
turn.

The agents only exchange :mod:`replanner_msgs_py.messages` through a :class:`Bus`; given the
same seed, holdings and live peers, every session plays out identically.
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from replanner_msgs_py.messages import Ack, Announce, Award, Message, Offer, Pass

from .config import MarketConfig


class Bus(Protocol):
    def publish(self, message: Message) -> None: ...


class Valuer(Protocol):
    """What a UAV's contracts are worth to it; see :class:`replanner_uav.tour.TourValuer`."""

    def reservation(self, poi: int) -> float: ...
    def marginal(self, poi: int, quote: tuple[float, float] | None = None) -> float: ...
    def quote(self, poi: int) -> tuple[float, float]: ...
    def can_serve(self, poi: int) -> bool: ...
    def gain(self, poi: int) -> None: ...
    def give(self, poi: int) -> None: ...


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


@dataclass
class _Session:
    id: int
    order: tuple[int, ...]
    turn: int = 0
    quiet: int = 0
    tested: set = field(default_factory=set)
    moves: Counter = field(default_factory=Counter)
    """Times each contract changed hands this session (every agent hears every ack): one
    moves at most once per peer, so a session ends even when bids price the pair's finish
    (no potential bounds those trades)."""
    phase: str = 'wait'
    auction: str = ''
    seller: int = -1
    contract: int | None = None
    poi: int | None = None
    reserve: float = 0.0
    orphan: bool = False
    offers: dict = field(default_factory=dict)
    offer_deadline: float = 0.0
    turn_deadline: float = 0.0
    done: bool = False
    converged: bool = False


MARKET_RULES = 3
"""Version of the trading rules (bumped when a change alters outcomes; caches key on it)."""
MAX_PENDING = 1000
"""Messages kept waiting for their turn at most (a flood of future ones cannot grow memory)."""


class MarketAgent:
    """One UAV's side of the market."""

    def __init__(self, uav: int, wallet: Wallet, valuer: Valuer, config: MarketConfig,
                 bus: Bus, contract_pois=None):
        self.uav = uav
        self.contract_pois = contract_pois
        """Contract id -> POI id, to drop announcements that do not add up (None: trust)."""
        self.wallet = wallet
        self.valuer = valuer
        self.config = config
        self.bus = bus
        self.sent: Counter = Counter()
        self.trades = 0
        self.auctions = 0
        self.timeouts = 0
        """Deadlines that expired: offers missing, or a silent turn (a peer may be gone)."""
        self.session: _Session | None = None
        self.pending: list[Message] = []
        self.orphans: dict[int, int] = {}
        """Contracts of lost UAVs this UAV auctions on their behalf (contract -> POI)."""

    # -- session control -------------------------------------------------------------------

    def begin(self, session: int, peers, now: float) -> None:
        order = tuple(sorted(set(peers) | {self.uav}))
        self.session = _Session(session, order)
        self._start_turn(now)
        self._drain_pending(now)

    @property
    def active(self) -> bool:
        return self.session is not None and not self.session.done

    def tick(self, now: float) -> None:
        """Act on deadlines: decide with the offers at hand, or give up on a silent turn."""
        s = self.session
        if not self.active:
            return
        if s.phase == 'selling' and now >= s.offer_deadline:
            self.timeouts += 1
            self._decide(now)
        elif now >= s.turn_deadline:
            self.timeouts += 1
            if s.phase == 'awarded' and s.seller == self.uav:
                self._publish(Award(s.auction, self.uav, s.contract, None, 0.0))
            self._end_turn('pass', now)
        self._drain_pending(now)

    # -- messages --------------------------------------------------------------------------

    def on_message(self, message: Message, now: float) -> None:
        """Handle one market message. Topics need not keep causal order between them, so a
        message that comes early (an ack before its award, the next turn's announcement, the
        next session) waits in a buffer until the state it needs; stale ones are dropped."""
        if message.sender == self.uav or not hasattr(message, 'auction'):
            return
        self.pending.append(message)
        self._drain_pending(now)

    def _drain_pending(self, now: float) -> None:
        progress = True
        while progress and self.pending:
            progress = False
            for message in list(self.pending):
                verdict = self._try(message, now)
                if verdict != 'wait':
                    self.pending.remove(message)
                    progress = progress or verdict == 'done'
        del self.pending[:-MAX_PENDING]

    def _try(self, message: Message, now: float) -> str:
        """'done' (applied), 'drop' (stale or irrelevant) or 'wait' (too early)."""
        try:
            session, turn = (int(part) for part in message.auction.split(':'))
        except ValueError:
            return 'drop'
        s = self.session
        if s is None or session > s.id or (session == s.id and turn > s.turn):
            return 'wait'
        if session < s.id or turn < s.turn or s.done:
            return 'drop'
        handler = {Announce: self._on_announce, Offer: self._on_answer, Pass: self._on_answer,
                   Award: self._on_award, Ack: self._on_ack}[type(message)]
        return handler(message, now)

    def _on_announce(self, m: Announce, now: float) -> str:
        s = self.session
        if m.seller != s.seller or s.phase != 'wait' or not self._consistent(m):
            return 'drop'
        if m.contract is None:
            self._end_turn('pass', now)
            return 'done'
        s.contract, s.poi, s.phase = m.contract, m.poi, 'bidding'
        quote = None if m.finish is None or m.finish_without is None \
            else (m.finish, m.finish_without)
        price = None if s.moves[m.contract] >= len(s.order) else self._bid(m.poi, quote)
        if price is None:
            self._publish(Pass(m.auction, self.uav))
        else:
            self._publish(Offer(m.auction, self.uav, price))
        return 'done'

    def _consistent(self, m: Announce) -> bool:
        if m.contract is None:
            return m.poi is None
        known = self.contract_pois
        return known is None or (0 <= m.contract < len(known) and known[m.contract] == m.poi)

    def _bid(self, poi: int, quote) -> float | None:
        if self.wallet.holds_poi(poi) or not self.valuer.can_serve(poi):
            return None
        price = min(self.valuer.marginal(poi, quote), self.wallet.capital)
        return round(float(price), 6) if price > 0 else None

    def _on_answer(self, m: Offer | Pass, now: float) -> str:
        s = self.session
        if s.phase != 'selling' or m.bidder not in s.order or m.bidder in s.offers \
                or (isinstance(m, Offer) and m.price < 0):
            return 'drop'
        s.offers[m.bidder] = m.price if isinstance(m, Offer) else None
        if len(s.offers) == len(s.order) - 1:
            self._decide(now)
        return 'done'

    def _on_award(self, m: Award, now: float) -> str:
        s = self.session
        if m.seller != s.seller:
            return 'drop'
        if s.phase == 'wait':
            return 'wait'   # the announcement is still on its way
        if m.contract != s.contract or m.price < 0:
            return 'drop'
        if m.winner is None:
            self._end_turn('no_sale', now)
        elif m.winner == self.uav:
            self._accept(m, now)
        else:
            s.phase = 'awarded'
        return 'done'

    def _accept(self, m: Award, now: float) -> None:
        poi = self.session.poi
        ok = (not self.wallet.holds_poi(poi) and self.wallet.capital >= m.price
              and self.valuer.can_serve(poi))
        if ok:
            self.wallet.contracts[m.contract] = poi
            self.wallet.capital -= m.price
            self.valuer.gain(poi)
        self._publish(Ack(m.auction, self.uav, m.seller, m.contract, m.price, bool(ok)))
        self._end_turn('trade' if ok else 'no_sale', now)

    def _on_ack(self, m: Ack, now: float) -> str:
        s = self.session
        if m.seller != s.seller:
            return 'drop'
        if s.phase in ('wait', 'bidding'):
            return 'wait'   # the award is still on its way
        if s.phase != 'awarded' or m.contract != s.contract:
            return 'drop'
        if m.seller == self.uav and m.accepted:
            if s.orphan:
                self.orphans.pop(m.contract)
            else:
                del self.wallet.contracts[m.contract]
                self.wallet.capital += m.price
                self.valuer.give(s.poi)
        if m.accepted:
            self.trades += self.uav == m.seller
            s.moves[m.contract] += 1
        self._end_turn('trade' if m.accepted else 'no_sale', now)
        return 'done'

    # -- the seller's side -----------------------------------------------------------------

    def take_orphans(self, contracts: dict[int, int]) -> None:
        """Auction these contracts of lost UAVs on their behalf, ahead of this UAV's own."""
        held = set(self.wallet.contracts)
        self.orphans.update({c: p for c, p in contracts.items() if c not in held})

    def _announce(self, now: float) -> None:
        s = self.session
        orphans = [c for c in sorted(self.orphans) if c not in s.tested]
        contract = orphans[0] if orphans else self._pick_for_sale()
        if contract is None:
            self._publish(Announce(s.auction, s.id, s.turn, self.uav, None, None, now))
            self._end_turn('pass', now)
            return
        s.orphan = bool(orphans)
        s.contract = contract
        s.poi = self.orphans[contract] if s.orphan else self.wallet.contracts[contract]
        s.reserve = 0.0 if s.orphan else self.valuer.reservation(s.poi)
        # Orphans are sold for nothing, with no finish steps: the bidders bid their own gain.
        finish, without = (None, None) if s.orphan else \
            (round(f, 6) for f in self.valuer.quote(s.poi))
        s.tested.add(contract)
        self.auctions += 1
        s.phase, s.offers = 'selling', {}
        s.offer_deadline = now + self.config.offer_timeout
        self._publish(Announce(s.auction, s.id, s.turn, self.uav, contract, s.poi,
                               s.offer_deadline, finish, without))
        if len(s.order) == 1:
            self._decide(now)

    def _pick_for_sale(self) -> int | None:
        """The untested contract that is worth least to this UAV (unreachable ones first)."""
        s = self.session
        candidates = [c for c in sorted(self.wallet.contracts) if c not in s.tested]
        if not candidates:
            return None
        return min(candidates,
                   key=lambda c: (self.valuer.reservation(self.wallet.contracts[c]), c))

    def _decide(self, now: float) -> None:
        s = self.session
        offers = [(price, -bidder) for bidder, price in s.offers.items() if price is not None]
        best = max(offers, default=None)
        if s.orphan:
            self._place_orphan(best, now)
            return
        if best is None or best[0] - s.reserve <= self.config.min_gain:
            self._publish(Award(s.auction, self.uav, s.contract, None, 0.0))
            self._end_turn('no_sale', now)
            return
        s.phase = 'awarded'
        self._publish(Award(s.auction, self.uav, s.contract, -best[1], best[0]))

    def _place_orphan(self, best, now: float) -> None:
        """An orphan goes, for nothing, to whoever values it most, this UAV included; with no
        offer this UAV keeps it if it can, whatever it is worth (someone must fly there)."""
        s = self.session
        able = not self.wallet.holds_poi(s.poi) and self.valuer.can_serve(s.poi)
        own = self.valuer.marginal(s.poi) if able else None
        if able and (best is None or own >= best[0]):
            self._publish(Award(s.auction, self.uav, s.contract, self.uav, 0.0))
            self.orphans.pop(s.contract)
            self.wallet.contracts[s.contract] = s.poi
            self.valuer.gain(s.poi)
            self._publish(Ack(s.auction, self.uav, self.uav, s.contract, 0.0, True))
            self._end_turn('trade', now)
        elif best is not None:
            s.phase = 'awarded'
            self._publish(Award(s.auction, self.uav, s.contract, -best[1], 0.0))
        else:
            self._publish(Award(s.auction, self.uav, s.contract, None, 0.0))
            self._end_turn('no_sale', now)

    # -- turns -----------------------------------------------------------------------------

    def _start_turn(self, now: float) -> None:
        s = self.session
        if s.quiet >= len(s.order) or s.turn >= self.config.max_turns:
            s.done, s.converged = True, s.quiet >= len(s.order)
            return
        s.auction = f'{s.id}:{s.turn}'
        s.seller = s.order[s.turn % len(s.order)]
        s.phase, s.contract, s.poi = 'wait', None, None
        s.turn_deadline = now + self.config.turn_timeout
        if s.seller == self.uav:
            self._announce(now)

    def _end_turn(self, outcome: str, now: float) -> None:
        s = self.session
        s.quiet = s.quiet + 1 if outcome == 'pass' else 0
        if outcome == 'trade':
            s.tested.clear()
        s.turn += 1
        self._start_turn(now)

    def _publish(self, message: Message) -> None:
        self.sent[type(message).__name__.lower()] += 1
        self.bus.publish(message)


class LocalBus:
    """In-process broadcast: every message reaches every other agent, in publish order."""

    def __init__(self):
        self.agents: list[MarketAgent] = []
        self.listeners: list = []
        """Called with every published message (the world's audit listens here)."""
        self.queue: deque = deque()
        self.delivered = 0

    def attach(self, agent: MarketAgent) -> None:
        self.agents.append(agent)

    def publish(self, message: Message) -> None:
        self.queue.append(message)
        for listener in self.listeners:
            listener(message)

    def drain(self, now: float = 0.0) -> None:
        while self.queue:
            message = self.queue.popleft()
            for agent in self.agents:
                if agent.uav != message.sender:
                    agent.on_message(message, now)
                    self.delivered += 1


def run_session(agents, session: int, now: float = 0.0) -> bool:
    """Run one session among in-process agents sharing a :class:`LocalBus`; True if converged.

    Starting an agent may already publish (the first seller's announcement), so each is
    started and the bus drained in id order, exactly as messages would arrive over ROS.
    """
    agents = sorted(agents, key=lambda a: a.uav)
    peers = [a.uav for a in agents]
    bus = agents[0].bus
    for agent in agents:
        agent.begin(session, peers, now)
    bus.drain(now)
    return all(a.session.converged for a in agents)
