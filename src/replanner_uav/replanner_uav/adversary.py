"""An adversary that picks the market's schedule (docs/market.md, section 11).

Real :class:`~replanner_uav.market.MarketAgent` s trade on a :class:`ScriptedBus` on which
nothing moves unless the adversary says so. A hypothesis rule-based state machine
(:class:`MarketMachine`) lets it choose every step: which message in flight is delivered
next, and which are dropped or duplicated (delay is delivering others first); one-way
partitions; the clock, so that any timeout fires while an answer is on its way; crashing
any member; and the world's notices of losses, told to each member at its own time (the
world may also count a live but slow member lost, which that member hears last). Every
invariant is checked after every step; at the end the links heal and every loss is told,
and the session must end and a roll call leave every contract with exactly one live holder.

``replanner bench adversary`` runs many schedules; ``test/test_adversary.py`` a few.
"""
from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import replace

import numpy as np
from hypothesis import strategies as st
from hypothesis.stateful import (RuleBasedStateMachine, initialize, invariant, precondition,
                                 rule)

from replanner_msgs_py.messages import (Ack, Announce, Award, Bids, Lot, Message, Nudge, Offer,
                                        auction_id, is_for)
from replanner_world.reward import RewardConfig

from .config import MarketConfig
from .invariants import (double_holdings, honest_convicted, money_problems, stale_implied,
                         two_trades_in_a_round, unconfirmed_beyond_one)
from .market import Holdings, LocalBus, MarketAgent, initial_deal
from .market.acceptances import TWICE
from .market.conduct import EQUIVOCATED, REFUSED_UNHELD
from .qtable import Legs
from .tour import CostModel, Tour, TourValuer

TOUR_ONLY = MarketConfig(makespan_price=0.0, rebalance_price=0.0)
"""Bids value the tour alone (no price of the finish, no rebalancing stage)."""


# -- markets on straight-line geometry --------------------------------------------------------

def geometry_model(uav_xy, poi_xy, horizon, reward=RewardConfig()) -> CostModel:
    """King-move steps and straight-line distance between points: a stand-in for a table."""
    def legs(a, b):
        delta = np.abs(a[:, None, :] - b[None, :, :])
        return Legs(delta.max(axis=2).astype(float), np.hypot(delta[..., 0], delta[..., 1]))
    lead = legs(uav_xy[None], poi_xy)
    return CostModel(Legs(lead.steps[0], lead.distance[0]), legs(poi_xy, poi_xy), 0, horizon,
                     reward)


def contract_pois(redundancy) -> list[int]:
    return [poi for poi, r in enumerate(redundancy) for _ in range(r)]


def make_agent(u, n_uavs, xy, poi_xy, held, horizon, bus, redundancy,
               config=TOUR_ONLY) -> MarketAgent:
    valuer = TourValuer(Tour(geometry_model(np.array(xy), poi_xy, horizon)))
    holdings = Holdings(dict(held), config.capital, valuer)
    agent = MarketAgent(u, n_uavs, holdings, config, bus, contract_pois(redundancy), horizon)
    bus.attach(agent)
    return agent


def make_market(n_uavs, n_pois, redundancy, horizon, seed, config=TOUR_ONLY,
                bus=None) -> list[MarketAgent]:
    """UAVs and POIs at random cells of a 30x30 square, the contracts dealt at random."""
    rng = np.random.default_rng(seed)
    uav_xy = rng.integers(0, 30, size=(n_uavs, 2))
    poi_xy = rng.integers(0, 30, size=(n_pois, 2))
    bus = LocalBus() if bus is None else bus
    held = initial_deal(redundancy, range(n_uavs), seed)
    agents = [make_agent(u, n_uavs, uav_xy[u], poi_xy, held[u], horizon, bus, redundancy,
                         config) for u in range(n_uavs)]
    for agent in agents:
        agent.ledger.deal(held)         # the deal is public: every member keeps a ledger
    return agents


def blind_to(agent: MarketAgent, poi: int) -> None:
    """Re-cost the agent's tour as if its table could not fly to ``poi`` from anywhere."""
    model = agent.valuer.tour.model
    lead = Legs(model.lead.steps.copy(), model.lead.distance.copy())
    legs = Legs(model.legs.steps.copy(), model.legs.distance.copy())
    lead.steps[poi] = legs.steps[:, poi] = np.inf
    agent.valuer.tour = Tour(CostModel(lead, legs, model.now, model.horizon, model.reward,
                                       model.latency_price), agent.valuer.tour.order)


# -- one member with a valid key that lies (docs/market.md, section 13) ------------------------

def offers_what_it_does_not_hold(liar, agents):
    """Its announcements carry a lot of a contract another member holds."""
    theirs = next((c for a in agents if a.uav != liar.uav for c in sorted(a.wallet.contracts)),
                  None)
    if theirs is None:
        return None             # nobody else holds anything to lie about
    poi = liar.contract_pois[theirs]

    def lie(m, receiver):
        if isinstance(m, Announce) and not m.roll and not m.trust \
                and not any(lot.contract == theirs for lot in m.lots):
            return replace(m, lots=m.lots + (Lot(theirs, poi, 10.0, 5.0, 0.0),))
        return m
    return lie


def swaps_what_it_does_not_hold(liar, agents):
    """Every offer of its sheets becomes a swap of a contract another member holds."""
    theirs = next((c for a in agents if a.uav != liar.uav for c in sorted(a.wallet.contracts)),
                  None)
    if theirs is None:
        return None

    def lie(m, receiver):
        if isinstance(m, Bids):
            return replace(m, offers=tuple(replace(o, swap=theirs, price=0.0, finish=1.0,
                                                   finish_after=1.0) for o in m.offers))
        return m
    return lie


def pays_more_than_it_has(liar, agents):
    """Every offer of its sheets is twice its capital."""
    def lie(m, receiver):
        if isinstance(m, Bids):
            return replace(m, offers=tuple(replace(o, price=2 * liar.config.capital)
                                           for o in m.offers))
        return m
    return lie


def pays_what_it_does_not_have(liar, agents):
    """Every offer it makes is twice the configured capital, and it takes what it wins,
    its capital going below zero."""
    held = liar.holdings
    held.can_take = lambda award, poi: not held.holds_poi(poi) \
        and (award.swap is None or award.swap in held.contracts)
    liar.rounds.bidder._affordable = lambda price: 2 * liar.config.capital
    return None


def accepts_for_the_seller_only(matching: str | None):
    """It signs, for the seller's copy only, an acceptance of each award it refuses (the
    others get the refusal), naming its own matching (``matching`` None) or another."""
    def lies(liar, agents):
        def lie(m, receiver):
            if isinstance(m, Ack) and not m.accepted and receiver == m.auctioneer:
                return replace(m, accepted=True, matching=m.matching if matching is None
                               else matching)
            return m
        return lie
    return lies


def swaps_one_contract_twice(to_all: bool):
    """Its rebalancing sheets offer every other seller's lot a swap of one contract of its
    own and all its money on top, saying it then finishes at once, and it accepts every award to it, which it
    refuses in its own state: in the copy to the seller only (``to_all`` False), or to
    everyone. Two sellers of a round may so each take that contract (section 7)."""
    def lies(liar, agents):
        def lie(m, receiver):
            own = sorted(liar.wallet.contracts)
            s = liar.session
            if isinstance(m, Bids) and own and s and s.stage == 1 and s.round.sheets:
                poi, price = liar.contract_pois[own[0]], liar.rounds.bidder._affordable(1e9)
                return replace(m, offers=tuple(
                    Offer(u, lot.contract, price, own[0], 1.0, 1.0)
                    for u, a in sorted(s.round.announces.items()) if u != liar.uav
                    and not a.trust for lot in a.lots if lot.poi != poi))
            if isinstance(m, Ack) and not m.accepted and (to_all or receiver == m.auctioneer):
                return replace(m, accepted=True, matching='not the matching')
            return m
        return lie
    return lies


def withholds_once_it_split_an_answer(base: str, kind: type):
    """The lie ``base``, and once it signed one answer two ways, it sends no more messages
    of ``kind`` (bid sheets, or announcements; the rest still goes out): the members then
    wait for what never comes, and must not need it to catch the liar (section 13).
    ``forge`` returning None drops the copy."""
    def withholding(liar, agents):
        forge = LIES[base](liar, agents)
        split = []

        def lie(m, receiver):
            forged = forge(m, receiver)
            if isinstance(m, Ack) and forged != m:
                split.append(m.auction)
            return None if split and isinstance(m, kind) else forged
        return lie
    return withholding


def refuses_what_it_wins(liar, agents):
    """It bids, and refuses every award it wins (it cannot take anything)."""
    liar.holdings.can_take = lambda award, poi: False
    return None


def refuses_as_if_it_had_left_the_view(liar, agents):
    """It refuses every award it wins, saying it never matched the round (as an honest
    member says after a view change made it abandon the round), and trades on."""
    answer = liar.handshake.answer

    def refuse(m, offer_and_quote, matched, can_serve, matching='', wire='', sold=''):
        return answer(m, None, False, None)
    liar.handshake.answer = refuse
    return None


def refuses_naming_another_matching(liar, agents):
    """It refuses every award it wins and names a matching nobody computed: as an honest
    member would whom a third member's two versions of a message made match otherwise.
    Nobody can convict it of that; it must still not keep the session going."""
    answer = liar.handshake.answer

    def refuse(m, offer_and_quote, matched, can_serve, matching='', wire='', sold=''):
        return answer(m, None, False, None, 'not the matching')
    liar.handshake.answer = refuse
    return None


def offers_again_and_again(liar, agents):
    """It announces the same lots round after round, as if it never offered them."""
    original = liar.rounds.seller.lots

    def lots(s):
        s.tested.clear()
        return original(s)
    liar.rounds.seller.lots = lots
    return None


def _to_the_first(liar, agents, kind, change):
    """A lie that signs two versions of each message of ``kind``: the lowest other member
    gets ``change(message)``, the others the message as it is."""
    first = min(a.uav for a in agents if a is not liar)

    def lie(m, receiver):
        return change(m) if isinstance(m, kind) and receiver == first else m
    return lie


def equivocates(liar, agents):
    """It signs two versions of its announcements: the lowest other member gets them
    without their first lot, the others as they are (the members' bid sheets then name
    different announcements, and each relays its copies: section 13)."""
    return _to_the_first(liar, agents, Announce,
                         lambda m: replace(m, lots=m.lots[1:]) if m.lots else m)


def equivocates_sheets(liar, agents):
    """It signs two versions of its bid sheets: the lowest other member gets them without
    their offers (members then differ on which sellers award: one waits for an award its
    seller never sends, and its nudge names the sheets it decided by)."""
    return _to_the_first(liar, agents, Bids,
                         lambda m: replace(m, offers=()) if m.offers else m)


def sells_twice(liar, agents):
    """It signs two versions of each award it makes: the lowest other member gets one
    naming it the winner at the price it offered, if it offered (both winners accept; the
    next round's bid sheets void both purchases: sections 7 and 13)."""
    first = min(a.uav for a in agents if a is not liar)

    def change(m):
        sheet = liar.session.round.sheets.get(first) if liar.session else None
        offer = next((o for o in getattr(sheet, 'offers', ()) if o.seller == liar.uav
                      and o.contract == m.contract and o.swap is None), None)
        if m.trust or m.winner in (None, first) or offer is None:
            return m
        return replace(m, winner=first, price=offer.price)
    return _to_the_first(liar, agents, Award, change)


def naming_a_made_up_record(base: str):
    """The lie ``base``, its bid sheets naming a record nobody has (so that no round's
    records agree: docs/market.md, section 13)."""
    def made_up(liar, agents):
        forge = LIES[base](liar, agents)

        def lie(m, receiver):
            m = m if forge is None else forge(m, receiver)
            return replace(m, ledger='made up') if isinstance(m, Bids) else m
        return lie
    return made_up


EQUIVOCATES = EQUIVOCATED
EQUIVOCATES_SHEETS = 'signed two different bid sheets for one slot'
SELLS_TWICE = 'signed two awards of one lot to two winners'
MADE_UP = ', naming a made-up record'
PAYS_ANYWAY = 'offered more money than it has, and paid it'
MADE_UP_BASES = ('offered a contract it does not hold',
                 'offered a swap of a contract it does not hold', 'refused an award it won',
                 PAYS_ANYWAY)
LIES = {
    'offered a contract it does not hold': offers_what_it_does_not_hold,
    'offered more money than it has': pays_more_than_it_has,
    PAYS_ANYWAY: pays_what_it_does_not_have,
    'offered a swap of a contract it does not hold': swaps_what_it_does_not_hold,
    'refused an award it won': refuses_what_it_wins,
    'refused an award it won, as if it had left the view': refuses_as_if_it_had_left_the_view,
    'offered a contract again before a trade': offers_again_and_again,
    'refused, naming another matching': refuses_naming_another_matching,
    EQUIVOCATES: equivocates,
    EQUIVOCATES_SHEETS: equivocates_sheets,
    SELLS_TWICE: sells_twice,
}
LIES.update({base + MADE_UP: naming_a_made_up_record(base) for base in MADE_UP_BASES})
ACCEPTS_FOR_THE_SELLER = 'signed, for its seller only, an acceptance of an award it refused'
SPLITS_A_TRADE = ACCEPTS_FOR_THE_SELLER + ', naming another matching'
LIES[ACCEPTS_FOR_THE_SELLER] = accepts_for_the_seller_only(None)
LIES[SPLITS_A_TRADE] = accepts_for_the_seller_only('not the matching')
SWAPS_TWICE = ACCEPTS_FOR_THE_SELLER + ', giving one contract in two swaps'
LIES[SWAPS_TWICE] = swaps_one_contract_twice(to_all=False)
LIES[TWICE] = swaps_one_contract_twice(to_all=True)
WITHHOLDS = SWAPS_TWICE + ', then withholding its bid sheets'
LIES[WITHHOLDS] = withholds_once_it_split_an_answer(SWAPS_TWICE, Bids)
WITHHOLDS_ANNOUNCEMENTS = ACCEPTS_FOR_THE_SELLER + ', then withholding its announcements'
LIES[WITHHOLDS_ANNOUNCEMENTS] = withholds_once_it_split_an_answer(ACCEPTS_FOR_THE_SELLER,
                                                                  Announce)
SELLS_FOR_THE_IMPLIED = {SPLITS_A_TRADE, SWAPS_TWICE, TWICE, WITHHOLDS}
"""Lies whose acceptances name another matching than their seller's: it takes them as
they say, and sells what every member implies it still offers (section 4)."""
"""What a lying member does, by name: each returns how it alters what it sends
(``forge(message, receiver)``), or None if it changes its own conduct."""
OFFENCES = {EQUIVOCATES_SHEETS: EQUIVOCATES, SELLS_TWICE: EQUIVOCATES,
            PAYS_ANYWAY: 'offered more money than it has'}
OFFENCES.update({base + MADE_UP: OFFENCES.get(base, base) for base in MADE_UP_BASES})


def offence(lie: str) -> str:
    """What a member that lies so is caught for (the lie's own name, unless it says)."""
    return OFFENCES.get(lie, lie)


NOT_CAUGHT = {
    # Own lots offered again are neutralised before any check: after a round without a
    # trade the others imply an empty announcement for it, and what it sends instead is
    # dropped (section 4); only contracts in trust could be offered again.
    'offered a contract again before a trade',
    # A refused trade is no trade: it opens no offers, so the stage still ends.
    'refused, naming another matching',
}
"""Lies that are harmless rather than caught."""
ESCAPES: set[str] = set()
"""Lies neither caught nor harmless yet: the state machine draws them, and every invariant
must still hold."""
MACHINE_LIES = set(LIES)
"""The lies the state machine draws: every one. (A liar that forges what it sends also
equivocates whenever the adversary delivers a copy of what it signed first.)"""


# -- a bus the adversary drives ---------------------------------------------------------------

class ScriptedBus:
    """Every message published waits in flight, one copy per receiver, until the adversary
    delivers, drops or duplicates it. A one-way cut drops what its sender sends over it."""

    def __init__(self):
        self.agents: dict[int, MarketAgent] = {}
        self.inflight: list[tuple[int, Message]] = []
        self.cut: set[tuple[int, int]] = set()
        self.crashed: set[int] = set()
        self.history: list[Message] = []
        """Everything published, for copies that come back late."""
        self.now = 0.0
        self.deliveries = 0
        self.forger: tuple[int, object] | None = None
        """(UAV, forge): what that member sends, each receiver gets as
        ``forge(message, receiver)`` (a member with a valid key signs what it likes)."""

    def attach(self, agent: MarketAgent) -> None:
        self.agents[agent.uav] = agent

    def publish(self, message: Message) -> None:
        if message.sender in self.crashed:
            return
        self.history.append(message)
        forge = self.forger[1] if self.forger and self.forger[0] == message.sender else None
        copies = [(r, message if forge is None else forge(message, r))
                  for r in self.receivers(message) if (message.sender, r) not in self.cut]
        self.inflight += [(r, m) for r, m in copies if m is not None]   # None: withheld

    def receivers(self, message: Message) -> list[int]:
        return [u for u in sorted(self.agents) if is_for(message, u)]

    def deliver(self, i: int) -> None:
        receiver, message = self.inflight.pop(i)
        if receiver not in self.crashed:
            self.deliveries += 1
            self.agents[receiver].on_message(message, self.now)

    def flush(self, receivers=None) -> int:
        """Deliver everything in flight, oldest first, to ``receivers`` (all: None)."""
        done = 0
        while True:
            pending = [i for i, (r, _) in enumerate(self.inflight)
                       if receivers is None or r in receivers]
            if not pending:
                return done
            self.deliver(pending[0])
            done += 1


# -- the state machine -----------------------------------------------------------------------

HEAL_LIMIT = 200_000
"""Deliveries and clock steps allowed, once the links heal, for every session to end."""


class MarketMachine(RuleBasedStateMachine):
    """One market session under an adversary's schedule; every invariant after every step."""

    draw_liars = True
    """Whether a schedule may make one member lie (``start``'s ``liar``)."""

    def __init__(self):
        super().__init__()
        self.bus = ScriptedBus()
        self.agents: list[MarketAgent] = []
        self.losses: list[int] = []
        """UAVs the world counts lost (crashed, or counted lost while alive), in the order
        its ticks said so: each member learns a prefix of it."""
        self.known: dict[int, int] = defaultdict(int)
        """How much of ``losses`` each member has been told."""
        self.out: set[int] = set()
        """Members that heard the world count them lost and let everything go."""
        self.capital = 0.0
        self.contracts = 0
        self.redundancy: list[int] = []
        self.stats: Counter = Counter()
        """What the adversary did, for ``replanner bench adversary``."""
        self.config = TOUR_ONLY
        self.liars: set[int] = set()
        """Members that break the rules on purpose (none unless a test says so)."""
        self.lie = ''
        """How the liar lies (one of ``LIES``)."""

    @initialize(n_uavs=st.integers(2, 4), n_pois=st.integers(1, 6), seed=st.integers(0, 10**4),
                k=st.integers(1, 2), priced=st.booleans(), roll=st.booleans(),
                lost_first=st.one_of(st.none(), st.integers(0, 3)),
                told_first=st.sets(st.integers(0, 3)),
                blind=st.sets(st.tuples(st.integers(0, 3), st.integers(0, 5)), max_size=6),
                capital=st.sampled_from([None, 3.1415926535, 47.000000049]),
                liar=st.one_of(st.none(), st.tuples(st.integers(0, 3),
                                                     st.sampled_from(sorted(MACHINE_LIES)))))
    def start(self, n_uavs, n_pois, seed, k, priced, roll, lost_first, told_first, blind,
              capital, liar):
        """A market session; with ``lost_first``, that UAV dies as it begins, and the
        members of ``told_first`` begin already knowing (their first tick counted it);
        each (UAV, POI) of ``blind``: that UAV's table cannot fly to that POI (its
        contracts go into trust, and some may be nobody's to serve); ``capital`` (not a
        round sum, and small enough that bids are capped by it) replaces the configured;
        ``liar``: (member, lie) one member lies so, with its valid key (section 13)."""
        config = MarketConfig(offer_timeout=5.0, retry_interval=1.0) if priced else \
            TOUR_ONLY
        if capital is not None:
            config = replace(config, capital=capital)
        self.config = config
        self.redundancy = [min(k, n_uavs - 1)] * n_pois
        self.contracts = sum(self.redundancy)
        self.agents = make_market(n_uavs, n_pois, self.redundancy, 60, seed, config, self.bus)
        self.capital = config.capital
        for uav, poi in sorted(blind):
            if uav < n_uavs and poi < n_pois:
                blind_to(self.agents[uav], poi)
        if liar is not None and self.draw_liars:
            self._lie(self.agents[liar[0] % n_uavs], liar[1])
        if lost_first is not None and n_uavs > 2:
            self.bus.crashed.add(lost_first % n_uavs)
            self.losses.append(lost_first % n_uavs)
        for agent in self.agents:
            if agent.uav in self.bus.crashed:
                continue
            if self.losses and agent.uav in told_first:
                self.known[agent.uav] = 1
                members = [u for u in range(n_uavs) if u not in self.losses]
                agent.begin(0, members, 0.0, self.redundancy, roll=roll, view=1)
            else:
                agent.begin(0, range(n_uavs), 0.0, self.redundancy, roll=roll)

    def _lie(self, agent: MarketAgent, lie: str) -> None:
        forge = LIES[lie](agent, self.agents)
        if forge is not None:
            self.bus.forger = (agent.uav, forge)
        self.liars, self.lie = {agent.uav}, lie
        self.stats[f'liars: {lie}'] += 1

    # -- the adversary's moves ---------------------------------------------------------------

    def _pick(self, i: int) -> int:
        return i % len(self.bus.inflight)

    @precondition(lambda self: self.bus.inflight)
    @rule(picks=st.lists(st.integers(0, 10**6), min_size=1, max_size=60))
    def deliver(self, picks):
        """Deliveries in the adversary's order (a market needs many to get anywhere worth
        attacking), every invariant checked after each."""
        for i in picks:
            if not self.bus.inflight:
                return
            self.bus.deliver(self._pick(i))
            self.stats['deliveries'] += 1
            self.market_invariants()

    @rule(n=st.sampled_from([3, 10, 30, 100, 300]))
    def flow(self, n):
        """The network works for a while: the ``n`` oldest messages arrive in order."""
        for _ in range(n):
            if not self.bus.inflight:
                return
            self.bus.deliver(0)
            self.stats['deliveries'] += 1
            self.market_invariants()

    @precondition(lambda self: self.bus.inflight)
    @rule(i=st.integers(0, 10**6))
    def drop(self, i):
        self.bus.inflight.pop(self._pick(i))
        self.stats['dropped'] += 1

    @precondition(lambda self: self.bus.inflight)
    @rule(i=st.integers(0, 10**6))
    def duplicate(self, i):
        self.bus.inflight.append(self.bus.inflight[self._pick(i)])
        self.stats['duplicated'] += 1

    @precondition(lambda self: self.bus.history)
    @rule(i=st.integers(0, 10**6), j=st.integers(0, 3))
    def copy_comes_back(self, i, j):
        """A copy of any message ever sent arrives again, however late (a re-send, a
        middleware's history): to one of its receivers."""
        message = self.bus.history[i % len(self.bus.history)]
        receivers = [r for r in self.bus.receivers(message)
                     if r not in self.bus.crashed and r not in self.out]
        if receivers:
            self.agents[receivers[j % len(receivers)]].on_message(message, self.bus.now)
            self.stats['late copies'] += 1

    @rule(a=st.integers(0, 3), b=st.integers(0, 3), session=st.integers(0, 2),
          turn=st.one_of(st.integers(0, 40), st.integers(0, 4000), st.integers(0, 10**9)))
    def nudge_about_anything(self, a, b, session, turn):
        """A member asks about any auction at all, of any session and round."""
        a, b = a % len(self.agents), b % len(self.agents)
        if a != b and b not in self.bus.crashed and b not in self.out:
            view = turn // len(self.agents) // self.config.max_rounds
            self.agents[b].on_message(Nudge(auction_id(session, turn), a, b, view), self.bus.now)
            self.stats['nudges about anything'] += 1

    @rule(a=st.integers(0, 3), b=st.integers(0, 3))
    def cut_or_heal_one_way(self, a, b):
        """Cut the link from ``a`` to ``b`` (one way), or heal it if it was cut."""
        if a != b:
            self.bus.cut ^= {(a, b)}
            self.stats['one-way cuts'] += (a, b) in self.bus.cut

    @rule(dt=st.sampled_from([0.3, 1.0, 6.0, 61.0, 250.0]), who=st.integers(0, 3))
    def wait(self, dt, who):
        """Time passes; one member's clock fires (its retries, its timeouts)."""
        self.bus.now += dt
        agent = self.agents[who % len(self.agents)]
        if agent.uav not in self.bus.crashed and agent.uav not in self.out:
            agent.tick(self.bus.now)
            self.stats['clocks fired'] += 1

    @property
    def world_lost(self) -> set[int]:
        return set(self.losses)

    @precondition(lambda self: len(self.agents) - len(self.losses) >= 2)
    @rule(u=st.integers(0, 3))
    def crash(self, u):
        u %= len(self.agents)
        if u not in self.losses:
            self.bus.crashed.add(u)
            self.losses.append(u)
            self.stats['crashes'] += 1

    @precondition(lambda self: len(self.agents) - len(self.losses) >= 2)
    @rule(u=st.integers(0, 3))
    def count_lost_while_alive(self, u):
        """The world's failure detector is wrong about a slow member."""
        u %= len(self.agents)
        if u not in self.losses:
            self.losses.append(u)
            self.stats['live members counted lost'] += 1

    def _caught_by_all(self) -> bool:
        live = [a for a in self.live() if a.uav not in self.liars]
        return bool(live) and any(liar not in self.losses and all(
            liar in a.breaches for a in live) for liar in self.liars)

    @precondition(_caught_by_all)
    @rule()
    def world_puts_out_the_liar(self):
        """Every honest member caught the liar and told the world in its heartbeat: the
        world counts it lost (its notice then reaches each member at its own time)."""
        self.losses += sorted(self.liars - set(self.losses))
        self.stats['liars put out during the session'] += 1

    def _world(self) -> None:
        """Once the links heal: the world puts out a liar every honest member caught, and
        its notice reaches everyone."""
        if self._caught_by_all():
            self.world_puts_out_the_liar()
            for agent in self.live():
                self.told_upto(agent, len(self.losses))

    @rule(who=st.integers(0, 3), jump=st.booleans())
    def tell(self, who, jump):
        """The world's next notice (or its latest, ``jump``) reaches one member: each
        member learns of the losses at its own time, in the world's order."""
        agent = self.agents[who % len(self.agents)]
        if agent.uav in self.bus.crashed or agent.uav in self.out:
            return
        self.told_upto(agent, len(self.losses) if jump else self.known[agent.uav] + 1)

    def told_upto(self, agent: MarketAgent, upto: int) -> None:
        known = self.known[agent.uav]
        news = self.losses[known:upto]
        if not news:
            return
        self.known[agent.uav] = known + len(news)
        self.stats['loss notices told'] += 1
        if agent.uav in news:
            agent.release()          # it rejoins the mission empty-handed, later
            self.out.add(agent.uav)
        else:
            agent.lose(news, self.bus.now, view=known + len(news))

    # -- what must hold after every step ---------------------------------------------------

    def live(self) -> list[MarketAgent]:
        return [a for a in self.agents if a.uav not in self.world_lost]

    def honest(self) -> list[MarketAgent]:
        return [a for a in self.agents if a.uav not in self.liars]

    @invariant()
    def market_invariants(self):
        if not self.agents:
            return
        honest = [a for a in self.live() if a.uav not in self.liars]
        found = double_holdings(honest) + money_problems(self.agents, self.capital, self.liars) \
            + two_trades_in_a_round(self.agents) + unconfirmed_beyond_one(self.honest()) \
            + honest_convicted(self.honest(), self.liars)
        if self.lie not in SELLS_FOR_THE_IMPLIED:
            # I5, but where a liar's seller took a sale its matching left out (the
            # implied announcement of it is then stale: it awards no lot it sold)
            found += stale_implied(self.honest())
        if not self.liars:      # honest members never disagree on what was signed
            found += [f'UAV {a.uav} relayed with no liar' for a in self.agents
                      if a.rounds.judge.relayed]
            found += [f'UAV {a.uav} refused an award its record did not back, with no liar'
                      for a in self.agents if a.dropped[REFUSED_UNHELD]]
        assert not found, found

    def teardown(self):
        if self.agents:
            self.heal_and_finish()

    def _put_out(self, liar: set, live: list, honest: list) -> list:
        """The world counts the liar lost: every other member caught it (section 13), or
        the honest members wait for it alone (a member with a key can always stall a
        session by silence, section 12; the world's failure detector is what ends that).
        Returns the members left."""
        self.losses += sorted(liar - set(self.losses))
        for agent in live:
            self.told_upto(agent, len(self.losses))
        self.stats['liars put out by the world'] += 1
        settle(honest, self.bus, self.market_invariants)
        return honest

    def heal_and_finish(self) -> None:
        """The links heal and the world's notices reach everyone: every session ends (I6),
        and a roll call then leaves every contract with exactly one live holder (I2)."""
        bus = self.bus
        bus.cut.clear()
        live = self.live()
        for agent in live:
            self.told_upto(agent, len(self.losses))
        honest = [a for a in live if a.uav not in self.liars]
        liar = self.liars & {a.uav for a in live}
        stuck = settle(live, bus, self.market_invariants, until=honest, stuck_on=self.liars,
                       world=self._world)
        caught = bool(liar and honest) and all(liar <= set(a.breaches) for a in honest)
        if liar:
            self.stats['liars caught by every honest member'] += caught
            self.stats[f'liars caught by every honest member: {self.lie}'] += caught
        live = [a for a in live if a.uav not in self.world_lost]
        liar &= {a.uav for a in live}
        if liar and (stuck or caught):
            live = self._put_out(liar, live, honest)
        if not live:
            return          # no honest member left to hold anything
        lost = len(self.losses)
        if roll_call(live, self.redundancy, bus, view=lost, check=self.market_invariants,
                     stuck_on=self.liars, world=self._world):
            live = self._put_out(liar, live, honest)
        if len(self.losses) > lost:     # the liar went out during it: its contracts too
            live = [a for a in live if a.uav not in self.world_lost]
            roll_call(live, self.redundancy, bus, session=2, view=len(self.losses),
                      check=self.market_invariants)
        owners = defaultdict(list)
        honest = [a for a in live if a.uav not in self.liars]
        for agent in live:
            held = {*agent.wallet.contracts, *agent.trust} if agent in honest else \
                self.signed_holdings(agent, honest)
            for contract in held:
                owners[contract].append(agent.uav)
        assert sorted(owners) == list(range(self.contracts)), owners
        assert all(len(h) == 1 for h in owners.values()), owners
        self.market_invariants()


    def signed_holdings(self, liar: MarketAgent, honest: list) -> set[int]:
        """What a liar left in the mission holds by what it signed, as its honest peers'
        ledgers tell it: its own state need not match (it may have signed a seller alone an
        acceptance it refused in its own state, and so hold what it never took, or have
        handed over by its signature what it still keeps)."""
        kept = {*liar.wallet.contracts, *liar.trust}
        return {c for c in range(self.contracts)
                if all(a.ledger.holders[c] == {liar.uav} for a in honest)
                or c in kept and all(liar.uav in a.ledger.holders[c] for a in honest)}


def settle(agents, bus: ScriptedBus, check=lambda: None, until=None, stuck_on=(),
           world=lambda: None) -> bool:
    """Deliver everything to ``agents``, oldest first, their clocks running, until no
    session of ``until`` (by default: of them all) is active (``check()`` after every
    delivery and clock step; ``world()`` before each, for the world's notices), or (True)
    each one still active waits for members of ``stuck_on`` only, with nothing left in
    flight; AssertionError if neither comes."""
    receivers = {a.uav for a in agents}
    until = agents if until is None else until
    for _ in range(HEAL_LIMIT):
        world()
        active = [a for a in until if a.active]
        if not active:
            return False
        if stuck_on and not bus.inflight and all(a.rounds.waiting_for() <= set(stuck_on)
                                                 for a in active):
            return True
        while bus.inflight and bus.inflight[0][0] not in receivers:
            bus.inflight.pop(0)         # to a member no longer there: it never arrives
        if bus.inflight:
            bus.deliver(0)
        else:
            bus.now += 1.0
            for agent in agents:
                agent.tick(bus.now)
        check()
    raise AssertionError(f'the sessions did not end: {[a.progress for a in until]}')


def roll_call(agents, remaining, bus: ScriptedBus, session: int = 1, view: int = 0,
              check=lambda: None, stuck_on=(), world=lambda: None) -> bool:
    """A session with a roll call among ``agents`` on a bus that delivers everything
    (``check()`` after every step); True if it is left waiting for ``stuck_on`` alone."""
    members = [a.uav for a in agents]
    bus.inflight.clear()
    for agent in sorted(agents, key=lambda a: a.uav):
        agent.begin(session, members, bus.now, remaining, roll=True, view=view)
    honest = [a for a in agents if a.uav not in set(stuck_on)]
    return settle(agents, bus, check, until=honest, stuck_on=stuck_on, world=world)


def run(schedules: int, steps: int = 60, liars: bool = False) -> Counter:
    """Run ``schedules`` adversarial schedules of at most ``steps`` moves each (hypothesis,
    derandomized: the same schedules every time), with a lying member in some if
    ``liars``; returns what they did. The first violation raises, with the schedule that
    shows it, shrunk."""
    from hypothesis import HealthCheck, settings
    from hypothesis.stateful import run_state_machine_as_test
    totals: Counter = Counter()
    config = settings(max_examples=schedules, stateful_step_count=steps, deadline=None,
                      database=None, derandomize=True, suppress_health_check=list(HealthCheck))

    class Counting(MarketMachine):
        draw_liars = liars

        def teardown(self):
            if not self.agents:
                return
            super().teardown()
            totals.update(self.stats)
            totals['schedules'] += 1
            totals['sales closed'] += sum(a.trades for a in self.agents)
            totals['placements closed'] += sum(a.placements for a in self.agents)
            totals['rounds abandoned at a view change'] += sum(
                a.rounds.abandoned for a in self.agents)
            totals['relays sent'] += sum(a.rounds.judge.relayed for a in self.agents)
            totals['purchases voided (their seller signed two awards)'] += sum(
                len(a.rounds.purchases.voided) for a in self.agents)
    run_state_machine_as_test(Counting, settings=config)
    return totals
