"""The market's invariants, on tours costed from random geometry (no tables involved)."""
import heapq
import itertools
from collections import defaultdict
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from replanner_msgs_py.faults import FaultInjector, FaultModel
from replanner_msgs_py.messages import (Ack, Announce, Award, Bids, Claim, Lot, Nudge, Offer,
                                        parse_auction)
from replanner_uav.adversary import TOUR_ONLY, blind_to, geometry_model, make_agent, make_market
from replanner_uav.config import MarketConfig
from replanner_uav.invariants import (double_holdings, money_problems, stale_implied,
                                      two_trades_in_a_round)
from replanner_uav.market import LocalBus, initial_deal, match, run_session
from replanner_uav.qtable import Legs
from replanner_uav.tour import CostModel, Tour, utility
from replanner_world.reward import RewardConfig

REWARD = RewardConfig()


def assert_nothing_placeable_in_trust(agents):
    """A contract left in trust after a session is one that no member can serve (its table
    cannot reach the POI in time, or it holds that POI already): none is stranded."""
    for a in agents:
        for poi in a.trust.values():
            able = [b.uav for b in agents
                    if not b.wallet.holds_poi(poi) and b.valuer.can_serve(poi)]
            assert able == [], (a.uav, poi, able)


def total_utility(agents):
    return sum(a.valuer.tour.value() for a in agents)


def holders(agents, with_trust=False):
    owners = {}
    for a in agents:
        for contract in {*a.wallet.contracts, *(a.trust if with_trust else ())}:
            owners.setdefault(contract, []).append(a.uav)
    return owners


def assert_holdings_sound(agents, contracts, capital):
    """Every contract has exactly one holder (in its wallet, or in trust when no UAV can
    serve it), nobody holds two contracts of one POI, tours match wallets, and capital only
    moves (it is conserved)."""
    owners = holders(agents, with_trust=True)
    assert sorted(owners) == list(range(contracts))
    assert all(len(h) == 1 for h in owners.values())
    assert_nothing_placeable_in_trust(agents)
    for a in agents:
        assert len(set(a.wallet.contracts.values())) == len(a.wallet.contracts)
        assert sorted(a.valuer.tour.order) == sorted(a.wallet.contracts.values())
        assert a.wallet.capital >= 0
    assert sum(a.wallet.capital for a in agents) == pytest.approx(capital)


market_cases = st.tuples(st.integers(1, 5), st.integers(1, 12), st.integers(15, 120),
                         st.integers(0, 10_000), st.integers(1, 3))


@settings(max_examples=60, deadline=None)
@given(market_cases)
@example((5, 5, 15, 1, 1))   # a contract placed at a loss: no sale's gain to show for it
def test_market_invariants(case):
    n_uavs, n_pois, horizon, seed, k = case
    redundancy = [min(k, n_uavs)] * n_pois
    agents = make_market(n_uavs, n_pois, redundancy, horizon, seed)
    contracts = sum(redundancy)
    capital = sum(a.wallet.capital for a in agents)
    before = total_utility(agents)
    converged = run_session(agents, 0)
    assert_holdings_sound(agents, contracts, capital)
    assert two_trades_in_a_round(agents) == [] and stale_implied(agents) == []
    # The session converged, within the bound every trade's gain implies; a contract its
    # holder could not serve went to a UAV that can, at the value that UAV offered.
    trades = sum(a.trades for a in agents)
    placed = sum(a.placed_value for a in agents)
    gain = total_utility(agents) - before
    assert converged
    assert gain >= trades * MarketConfig().min_gain + placed - 1e-6
    # Between two rounds with a trade, every member offers another of its contracts each
    # round (or passes): the rounds are bounded by the trades.
    rounds = agents[0].session.round.index + 1
    placements = sum(a.placements for a in agents)
    assert rounds <= (trades + placements + 1) * (contracts + 1)
    # Every agent saw the same session.
    assert len({a.session.round.index for a in agents}) == 1


@settings(max_examples=20, deadline=None)
@given(market_cases)
def test_same_inputs_same_outcome(case):
    n_uavs, n_pois, horizon, seed, k = case
    redundancy = [min(k, n_uavs)] * n_pois
    outcomes = []
    for _ in range(2):
        agents = make_market(n_uavs, n_pois, redundancy, horizon, seed)
        run_session(agents, 0)
        outcomes.append([(dict(a.wallet.contracts), a.wallet.capital, a.valuer.tour.order)
                         for a in agents])
    assert outcomes[0] == outcomes[1]


def two_uavs(holdings, poi_xy, config=TOUR_ONLY):
    """UAV 0 at the origin and UAV 1 at the far corner, holding ``holdings``."""
    bus = LocalBus()
    redundancy = [1] * len(poi_xy)
    return [make_agent(u, 2, xy, poi_xy, held, 100, bus, redundancy, config)
            for u, (xy, held) in enumerate(zip([(0, 0), (29, 29)], holdings))]


def test_a_far_contract_goes_to_the_uav_near_it_and_the_seller_is_paid():
    # UAV 0 at the origin holds a POI next to UAV 1, far away; UAV 1 holds nothing.
    agents = two_uavs([{0: 0, 1: 1}, {}], np.array([[28, 28], [1, 1]]))
    run_session(agents, 0)
    assert agents[0].wallet.contracts == {1: 1}
    assert agents[1].wallet.contracts == {0: 0}
    assert agents[0].wallet.capital > 1000.0 > agents[1].wallet.capital
    assert agents[0].trades == 1
    assert agents[0].received == agents[1].paid and len(agents[1].paid) == 1


def test_no_trade_when_it_would_not_lower_the_pair_cost():
    # Each UAV already holds the POI next to it: every auction ends without a sale.
    agents = two_uavs([{0: 0}, {1: 1}], np.array([[1, 1], [28, 28]]))
    assert run_session(agents, 0)
    assert [a.wallet.contracts for a in agents] == [{0: 0}, {1: 1}]
    assert sum(a.trades for a in agents) == 0
    assert sum(a.auctions for a in agents) == 2


def test_initial_deal_is_even_and_respects_redundancy():
    held = initial_deal([2, 1, 3, 1, 2], range(3), seed=4)
    sizes = sorted(len(h) for h in held.values())
    assert sizes[-1] - sizes[0] <= 1 and sum(sizes) == 9
    for h in held.values():
        assert len(set(h.values())) == len(h)
    assert held == initial_deal([2, 1, 3, 1, 2], range(3), seed=4)


def test_a_silent_live_member_is_nudged_and_reported_but_never_left_out():
    """No timeout ends a round (docs/market.md, section 12): UAV 0 is alive but never
    speaks; the others nudge it, report it once after ``offer_timeout``, and keep waiting
    with nothing moved, until the world counts it lost."""
    config = MarketConfig()
    agents = make_market(3, 4, [1] * 4, 80, 1, config)
    bus = agents[0].bus
    bus.agents = agents[1:]
    before = [(dict(a.wallet.contracts), a.wallet.capital) for a in agents[1:]]
    for a in agents[1:]:                      # UAV 0 is alive but never speaks
        a.begin(0, [0, 1, 2], now=0.0)
    bus.drain(0.0)
    assert all(a.rounds.waiting_for() == {0} for a in agents[1:])
    for now in (config.offer_timeout - 0.1, config.offer_timeout + 0.1,
                100 * config.offer_timeout):
        for a in agents[1:]:
            a.tick(now)
    assert any(isinstance(m, Nudge) and m.auctioneer == 0 for m in bus.queue)
    assert all(a.progress[:4] == (0, False, 0, 'announce') and a.suspicions == 1
               for a in agents[1:])
    assert [(a.wallet.contracts, a.wallet.capital) for a in agents[1:]] == before
    bus.queue.clear()
    for a in agents[1:]:                      # the world's notice: a new view, without it
        a.lose([0], 101 * config.offer_timeout)
    bus.drain(0.0)
    assert all(not a.active and a.session.view == 1 for a in agents[1:])


def silenced(agent, kind):
    """The agent stays alive and keeps talking, but never sends messages of ``kind``."""
    publish = agent._publish
    agent._publish = agent.journal.publish = \
        lambda m: None if isinstance(m, kind) else publish(m)


def run_until_done(agents, until, step=1.0):
    bus, now = agents[0].bus, 0.0
    for a in sorted(agents, key=lambda a: a.uav):
        a.begin(0, [b.uav for b in agents], now)
    bus.drain(now)
    while now < until and any(a.active for a in agents):
        now += step
        for a in agents:
            a.tick(now)
        bus.drain(now)
    return now


@pytest.mark.parametrize('kind', [Bids, Award])
def test_a_live_peer_that_never_sends_its_part_holds_the_round_and_moves_nothing(kind):
    """A member alive but silent in a round (its bid sheet, or its award, never sent) is
    waited for however long: nobody decides the round without it, so nothing changes
    hands; the world's notice of its loss is what lets the others go on."""
    config = replace(MarketConfig(), offer_timeout=5.0)
    agents = make_market(3, 6, [1] * 6, 80, 2, config)
    silenced(agents[1], kind)
    before = {a.uav: a.holdings.answers_for() for a in agents}
    capital = [a.wallet.capital for a in agents]
    run_until_done(agents, until=5_000.0, step=50.0)
    stuck = [a for a in agents if a.active]
    assert stuck and sum(a.suspicions for a in agents) >= 1
    # A contract may sit in a seller's escrow (its award went unheard), never elsewhere.
    assert {a.uav: a.holdings.answers_for() for a in agents} == before
    assert [a.wallet.capital for a in agents] == capital
    now = 5_000.0
    for a in agents:
        if a.uav != 1:
            a.lose([1], now)
    bus = agents[0].bus
    bus.agents = [a for a in agents if a.uav != 1]
    while any(a.active for a in bus.agents):
        now += 1.0
        for a in bus.agents:
            a.tick(now)
        bus.drain(now)
        assert now < 6_000.0
    assert double_holdings(bus.agents) == []


def test_a_winner_whose_acks_are_lost_one_way_is_waited_for_and_the_contract_held_once():
    """The seller's award reaches the winner, which takes the contract and pays; every
    ack it sends back is lost, for far longer than any timeout. The contract stays in the
    seller's escrow (held by the winner alone), the seller sends its award again, the
    winner answers from its journal, and the first ack that gets through closes the sale
    once: the seller is paid what the winner paid. (Market rules 15 took the contract
    back after four turn timeouts: held twice, sold again, a payment in flight for ever.)"""
    seller, bidder, sale, sheet = seller_and_bidder()
    bus = seller.bus
    seller.on_message(sheet, 0.0)
    award, = [m for m in bus.queue if isinstance(m, Award)]
    bus.queue.clear()
    bidder.on_message(award, 0.0)
    assert award.contract in bidder.wallet.contracts and seller.escrow == {0: 0}
    acks = []
    for now in np.arange(1.0, 2_000.0, 7.0):
        seller.tick(now)
        bidder.tick(now)
        while bus.queue:
            m = bus.queue.popleft()
            if isinstance(m, Ack):
                acks.append(m)              # lost, one way
            elif m.sender == seller.uav:
                bidder.on_message(m, now)
        assert double_holdings([seller, bidder]) == []
        assert money_problems([seller, bidder], MarketConfig().capital) == []
        assert seller.escrow == {0: 0} and seller.active
    assert len(acks) > 1 and len(set(acks)) == 1 and acks[0].accepted
    seller.on_message(acks[0], 2_000.0)
    seller.on_message(acks[0], 2_000.0)       # a second copy changes nothing
    assert seller.escrow == {} and seller.received == bidder.paid
    assert money_problems([seller, bidder], MarketConfig().capital) == []


def test_a_seller_whose_bidders_never_send_their_sheets_waits_and_awards_nothing():
    config = MarketConfig()
    seller, bidder, sale, sheet = seller_and_bidder(config)
    assert seller.session.round.phase == 'collect'
    seller.tick(config.offer_timeout + 0.1)     # UAV 1 alive, its sheet not coming
    seller.tick(100 * config.offer_timeout)
    assert seller.session.round.phase == 'collect' and seller.suspicions == 1
    assert not [m for m in seller.bus.queue if isinstance(m, Award)] and not seller.escrow
    seller.on_message(sheet, 100 * config.offer_timeout)
    award, = [m for m in seller.bus.queue if isinstance(m, Award)]
    assert award.winner == 1 and seller.escrow == {0: 0}


def test_an_award_that_does_not_match_the_offer_is_refused_at_once():
    seller, bidder, sale, sheet = seller_and_bidder()
    offer, = [o for o in sheet.offers if o.contract == 0]
    bidder.on_message(Award(sale.auction, 0, 0, 1, offer.price + 1), 0.0)
    refusal, = [m for m in bidder.bus.queue if isinstance(m, Ack)]
    assert not refusal.accepted and refusal.price == offer.price + 1
    assert bidder.wallet.contracts == {} and bidder.session.round.index == 1


def test_a_seller_the_world_reports_lost_leaves_the_session_at_once():
    agents = make_market(3, 4, [1] * 4, 80, 1)
    bus = agents[0].bus
    bus.agents = agents[1:]
    for a in agents[1:]:
        a.begin(0, [0, 1, 2], now=0.0)
        a.lose([0], now=0.0)
    bus.drain(0.0)                            # no deadline waited for
    assert all(not a.active and a.session.converged and a.suspicions == 0
               for a in agents[1:])


def test_stale_and_foreign_messages_are_ignored():
    agents = make_market(2, 3, [1] * 3, 80, 2)
    agent = agents[1]
    agent.begin(0, [0, 1], now=0.0)
    before = (agent.progress, dict(agent.wallet.contracts), agent.wallet.capital)
    agent.on_message(Announce('9:8', 9, 8, 0, (Lot(0, 0, 1.0, 1.0),)), 0.0)  # a future session
    agent.on_message(Award('0:1', 0, 0, 1, 5.0), 0.0)   # in the auction of UAV 1
    agent.on_message(Bids('0:1', 0, ()), 0.0)           # the same
    agent.on_message(Award('0:0', 0, 0, 1, 5.0), 0.0)   # an award for an offer never made
    assert (agent.progress, agent.wallet.contracts, agent.wallet.capital) == before
    assert agent.dropped['auction id of another UAV'] == 2


def seller_and_bidder(config=TOUR_ONLY):
    """UAV 0 auctions contracts 0 (POI 0, next to UAV 1) and 1, UAV 1 passes; both have
    every announcement, UAV 1 has UAV 0's bid sheet and waits for its award, and UAV 1's
    sheet is not yet delivered."""
    poi_xy = np.array([[28, 28], [1, 1]])
    agents = two_uavs([{0: 0, 1: 1}, {}], poi_xy, config)
    seller, bidder = agents
    bus = seller.bus
    for a in agents:
        a.begin(0, [0, 1], now=0.0)
    sale, passed = [m for m in bus.queue if isinstance(m, Announce)]
    bus.queue.clear()
    bidder.on_message(sale, 0.0)
    seller.on_message(passed, 0.0)
    sheet, = [m for m in bus.queue if isinstance(m, Bids) and m.bidder == 1]
    assert {(o.seller, o.contract) for o in sheet.offers} >= {(0, 0)}
    own, = [m for m in bus.queue if isinstance(m, Bids) and m.bidder == 0]
    bus.queue.clear()
    bidder.on_message(own, 0.0)
    assert bidder.session.round.phase == 'awards' and not bus.queue
    return seller, bidder, sale, sheet


@pytest.mark.parametrize('forged', [Offer(0, 0, 5.0, 1, 10.0, 3.0),   # not a rebalancing sale
                                    Offer(0, 0, 5.0, 1, 10.0, None)])  # finish steps missing
def test_a_swap_offer_that_does_not_fit_the_auction_is_dropped(forged):
    seller, bidder, sale, sheet = seller_and_bidder()
    seller.on_message(Bids(sheet.auction, 1, (forged,)), 0.0)
    assert seller.dropped['swap that does not fit the auction'] == 1
    award, = [m for m in seller.bus.queue if isinstance(m, Award)]
    assert award.winner is None and not seller.escrow


def test_an_award_naming_a_swap_the_bidder_never_offered_is_refused():
    seller, bidder, sale, sheet = seller_and_bidder()
    offer, = [o for o in sheet.offers if o.contract == 0]
    bidder.on_message(Award(sale.auction, 0, 0, 1, offer.price, 1), 0.0)
    assert bidder.wallet.contracts == {} and bidder.wallet.capital == 1000.0
    assert bidder.dropped['award not matching this UAV\'s offer'] == 1


def test_an_award_at_another_price_than_offered_is_refused():
    seller, bidder, sale, sheet = seller_and_bidder()
    offer, = [o for o in sheet.offers if o.contract == 0]
    bidder.on_message(Award(sale.auction, 0, 0, 1, offer.price - 50), 0.0)
    assert bidder.wallet.contracts == {} and bidder.wallet.capital == 1000.0
    assert bidder.dropped


def test_an_ack_that_does_not_match_the_award_mints_nothing():
    seller, bidder, sale, sheet = seller_and_bidder()
    seller.on_message(sheet, 0.0)
    award, = [m for m in seller.bus.queue if isinstance(m, Award)]
    assert award.winner == 1 and seller.escrow == {0: 0}
    for forged in (Ack(award.auction, 1, 0, award.contract, award.price * 10, True),
                   Ack(award.auction, 1, 0, 1, award.price, True)):
        seller.on_message(forged, 0.0)
    assert seller.wallet.capital == 1000.0 and seller.received == {}
    assert seller.dropped['ack that contradicts the award'] == 2
    seller.on_message(Ack(award.auction, 1, 0, award.contract, award.price, True), 0.0)
    assert seller.wallet.capital == 1000.0 + award.price and seller.escrow == {}
    seller.on_message(Ack(award.auction, 1, 0, award.contract, award.price, True), 0.0)
    assert seller.wallet.capital == 1000.0 + award.price      # a duplicate changes nothing


def test_a_contract_awarded_to_a_winner_lost_before_its_ack_goes_back_to_the_seller():
    seller, bidder, sale, sheet = seller_and_bidder()
    seller.on_message(sheet, 0.0)
    assert 0 not in seller.wallet.contracts
    seller.lose([1], 0.0)
    assert seller.wallet.contracts[0] == 0 and not seller.escrow


def test_an_announcement_with_a_finish_outside_the_mission_gets_no_offer():
    seller, bidder, announce, sheet = seller_and_bidder()
    bidder.begin(1, [0, 1], now=0.0)
    lot = announce.lots[0]
    forged = Announce('1:0', 1, 0, 0, (replace(lot, finish=1e9, finish_without=0.0),))
    bidder.on_message(forged, 0.0)
    assert not [m for m in bidder.bus.queue if isinstance(m, Bids) and m.offers]
    assert 'finish step outside the mission' in bidder.dropped


def test_an_announcement_of_a_stage_that_does_not_exist_gets_no_offer():
    seller, bidder, announce, sheet = seller_and_bidder()
    bidder.begin(1, [0, 1], now=0.0)
    forged = Announce('1:0', 1, 0, 0, announce.lots, stage=2)
    bidder.on_message(forged, 0.0)
    assert not [m for m in bidder.bus.queue if isinstance(m, Bids) and m.offers]
    assert bidder.dropped['announcement of a stage that does not exist'] == 1


def test_an_offer_above_all_the_money_there_is_is_dropped():
    seller, bidder, sale, sheet = seller_and_bidder()
    seller.on_message(Bids(sheet.auction, 1, (Offer(0, 0, 1e12),)), 0.0)
    assert seller.dropped['price beyond all the money there is'] == 1 and not seller.escrow


def test_tour_utility_prices_time_like_the_reward():
    model = geometry_model(np.array([0, 0]), np.array([[3, 0], [6, 0]]), 50)
    value = utility(model, [0, 1])
    expected = sum(REWARD.poi_value(t, 50) for t in (3, 6)) - 6 * REWARD.step_cost \
        - 6 * REWARD.move_cost
    assert value == pytest.approx(expected)
    assert utility(model, [1, 0]) < value


def test_a_tour_is_valued_as_flown_so_a_poi_unflyable_from_here_goes_last():
    """The UAV flies its tour in order: a POI its table cannot fly to from here (only from
    another POI) ahead of the others would keep it hovering, so it earns nothing there,
    and the tour puts it after a POI it flies to, even though (with time priced this
    high) the two visits are worth less than nothing to it: a UAV flies what it holds."""
    model = geometry_model(np.array([0, 0]), np.array([[3, 0], [30, 0]]), 200)
    model.lead.steps[1] = np.inf
    model = CostModel(model.lead, model.legs, 0, 200, REWARD, latency_price=6.0)
    assert utility(model, [1, 0]) == 0.0 and utility(model, [0, 1]) < 0.0
    tour = Tour(model, [1, 0])
    tour.improve()
    assert tour.order == [0, 1] and tour.next_target() == 0
    tour = Tour(model, [0])
    tour.insert(1)
    assert tour.order == [0, 1]


def test_a_tour_shortened_finishes_soonest_and_still_makes_every_visit():
    # With time priced this high the reward visits the nearest POI first, (0, -5), and
    # comes back for (7, 3) at step 31; flying out to it first ends at step 25.
    poi_xy = np.array([[7, 3], [0, -5], [-4, -10], [-9, -10]])
    model = geometry_model(np.array([0, 0]), poi_xy, 200)
    model = CostModel(model.lead, model.legs, 0, 200, REWARD, latency_price=6.0)
    tour = Tour(model, [3, 2, 1, 0])
    tour.improve()
    assert tour.order == [1, 2, 3, 0] and tour.finish() == 31
    tour.shorten()
    assert tour.finish() == 25 == min(Tour(model, list(p)).finish()
                                      for p in itertools.permutations(range(4)))
    model.lead.steps[3] = np.inf        # POI 3 only from another POI now
    model.__post_init__()
    tour = Tour(model, [3, 0, 1, 2])
    assert tour.finish() == 200         # hovering short of POI 3: it never finishes
    tour.shorten()
    assert tour.order[0] != 3 and tour.score()[0] == 4 and tour.finish() < 200


@settings(max_examples=30, deadline=None)
@given(market_cases)
def test_after_a_rebalancing_session_every_uav_flies_its_shortest_order(case):
    n_uavs, n_pois, horizon, seed, k = case
    redundancy = [min(k, n_uavs)] * n_pois
    agents = make_market(n_uavs, n_pois, redundancy, horizon, seed, MarketConfig())
    assert run_session(agents, 0)
    for a in agents:
        tour = a.valuer.tour
        shortest = Tour(tour.model, tour.order)
        shortest.shorten()
        assert shortest.order == tour.order
        assert sorted(tour.order) == sorted(a.wallet.contracts.values())


@settings(max_examples=40, deadline=None)
@given(market_cases, st.integers(0, 2**32 - 1))
def test_any_delivery_order_gives_the_same_outcome(case, order_seed):
    """Topics do not keep causal order between them: deliver in a random order."""
    n_uavs, n_pois, horizon, seed, k = case
    redundancy = [min(k, n_uavs)] * n_pois
    fifo = make_market(n_uavs, n_pois, redundancy, horizon, seed)
    run_session(fifo, 0)
    shuffled = make_market(n_uavs, n_pois, redundancy, horizon, seed)
    bus = shuffled[0].bus
    rng = np.random.default_rng(order_seed)
    for agent in shuffled:
        agent.begin(0, range(n_uavs), 0.0)
    inboxes = {a.uav: [] for a in shuffled}
    while bus.queue or any(inboxes.values()):
        while bus.queue:
            message = bus.queue.popleft()
            for a in shuffled:
                if a.uav != message.sender:
                    inboxes[a.uav].append(message)
        ready = [u for u, box in inboxes.items() if box]
        if not ready:
            break
        u = ready[rng.integers(len(ready))]
        box = inboxes[u]
        message = box.pop(rng.integers(len(box)))
        shuffled[u].on_message(message, 0.0)
    assert [(a.wallet.contracts, a.wallet.capital) for a in shuffled] == \
        [(a.wallet.contracts, a.wallet.capital) for a in fifo]
    assert all(a.session.converged for a in shuffled)


@settings(max_examples=40, deadline=None)
@given(market_cases, st.integers(0, 4))
def test_a_roll_call_re_places_what_a_lost_uav_held_with_exactly_one_live_holder(case, pick):
    n_uavs, n_pois, horizon, seed, k = case
    if n_uavs < 2:
        return
    redundancy = [min(k, n_uavs - 1)] * n_pois
    agents = make_market(n_uavs, n_pois, redundancy, horizon, seed)
    victim = agents[pick % n_uavs]
    live = [a for a in agents if a is not victim]
    capital = sum(a.wallet.capital for a in live)
    live[0].bus.agents = live
    members = [a.uav for a in live]
    for a in sorted(live, key=lambda a: a.uav):
        a.begin(1, members, 0.0, redundancy, roll=True)
    live[0].bus.drain()
    assert all(not a.active for a in live)
    owners = holders(live, with_trust=True)
    assert sorted(owners) == list(range(sum(redundancy)))
    assert all(len(h) == 1 for h in owners.values())
    assert_nothing_placeable_in_trust(live)
    assert sum(a.wallet.capital for a in live) == pytest.approx(capital)
    assert all(len(set(a.wallet.contracts.values())) == len(a.wallet.contracts) for a in live)


def chain_market(makespan_price, buyer_xy=(25, 12), rebalance_price=0.0):
    """UAV 0 at the origin holds a chain of five POIs eastwards; UAV 1, idle, is off its end."""
    poi_xy = np.array([[5, 0], [10, 0], [15, 0], [20, 0], [25, 0]])
    bus = LocalBus()
    return [make_agent(u, 2, xy, poi_xy, held, 100, bus, [1] * 5,
                       replace(TOUR_ONLY, makespan_price=makespan_price,
                               rebalance_price=rebalance_price))
            for u, (xy, held) in enumerate([((0, 0), {c: c for c in range(5)}),
                                            (buyer_xy, {})])]


def test_pricing_the_mission_time_breaks_up_a_chain_the_tour_alone_keeps():
    # Valued by the tour alone, handing the far end of the chain to UAV 1 costs the pair
    # more steps than it saves: no trade, and UAV 0 finishes at step 25.
    alone = chain_market(0.0)
    assert run_session(alone, 0)
    assert sum(a.trades for a in alone) == 0
    assert max(a.valuer.tour.finish() for a in alone) == 25
    # With the mission's time priced, the seller's announced finish steps let UAV 1 see
    # that taking the end of the chain brings the pair's finish forward.
    timed = chain_market(5.0)
    assert run_session(timed, 0)
    assert 4 in timed[1].wallet.contracts.values()
    assert max(a.valuer.tour.finish() for a in timed) < 25
    assert sum(a.wallet.capital for a in timed) == pytest.approx(2000.0)


def test_once_trading_converges_a_second_stage_moves_work_off_the_later_finisher():
    # The trading stage values the tour alone, as above: no trade. The rebalancing stage
    # offers every contract again with the pair's finish priced, and the chain breaks up.
    agents = chain_market(0.0, rebalance_price=MarketConfig().rebalance_price)
    bus = agents[0].bus
    announced = []
    publish = bus.publish
    bus.publish = lambda m: (announced.append(m), publish(m))
    assert run_session(agents, 0)
    stages = [m.stage for m in announced if isinstance(m, Announce)]
    assert stages[0] == 0 and stages[-1] == 1 and stages == sorted(stages)
    assert sum(a.trades for a in agents) >= 1
    assert max(a.valuer.tour.finish() for a in agents) < 25
    assert sum(a.wallet.capital for a in agents) == pytest.approx(2000.0)


def crossed_market(config):
    """UAV 0 at (26, 13) holds the POI at (8, 7), 18 steps away; UAV 1 at (11, 17) holds
    the one at (24, 27), 13 steps away: each holds the POI near the other."""
    poi_xy = np.array([[24, 27], [8, 7]])
    bus = LocalBus()
    return [make_agent(u, 2, xy, poi_xy, held, 100, bus, [1, 1], config)
            for u, (xy, held) in enumerate([((26, 13), {1: 1}), ((11, 17), {0: 0})])]


def test_a_swap_brings_both_finishes_forward_where_no_sale_would():
    # Neither buys the other's contract outright: it would have to fly to both POIs.
    alone = crossed_market(TOUR_ONLY)
    assert run_session(alone, 0)
    assert sum(a.trades for a in alone) == 0
    agents = crossed_market(MarketConfig())
    acks = []
    publish = agents[0].bus.publish
    agents[0].bus.publish = lambda m: (acks.append(m) if isinstance(m, Ack) else None,
                                       publish(m))
    assert run_session(agents, 0)
    assert [a.wallet.contracts for a in agents] == [{0: 0}, {1: 1}]
    assert [a.valuer.tour.finish() for a in agents] == [14, 10]
    # Both auction their contract in the same round and each offers its own in exchange:
    # the matching makes one swap (UAV 0's, the lower seller of a tie), and UAV 0 refuses
    # the award of the other.
    assert sorted((m.winner, m.contract, m.swap, m.accepted) for m in acks) == \
        [(0, 0, 1, False), (1, 1, 0, True)]
    # The seller counts both contracts as moved once (what bounds the session's trades).
    assert (agents[0].session.moves[0], agents[0].session.moves[1]) == (1, 1)
    assert sum(a.wallet.capital for a in agents) == pytest.approx(2000.0)
    assert_holdings_sound(agents, 2, 2000.0)


def test_no_bid_on_what_the_bidder_cannot_reach_however_much_time_it_would_save():
    agents = chain_market(50.0)   # a bonus far above what the seller loses by selling
    agents[1].valuer.tour.model.lead.steps[:] = np.inf   # UAV 1's table reaches no POI
    agents[1].valuer.tour.model.__post_init__()
    assert run_session(agents, 0)
    assert agents[1].wallet.contracts == {}


@settings(max_examples=40, deadline=None)
@given(market_cases)
@example((4, 6, 57, 720, 2))   # cycled to the turn cap before a contract's moves were capped
def test_market_invariants_with_the_mission_time_priced(case):
    n_uavs, n_pois, horizon, seed, k = case
    redundancy = [min(k, n_uavs)] * n_pois
    runs = []
    for _ in range(2):
        agents = make_market(n_uavs, n_pois, redundancy, horizon, seed, MarketConfig())
        assert run_session(agents, 0)
        assert_holdings_sound(agents, sum(redundancy), n_uavs * MarketConfig().capital)
        runs.append([(dict(a.wallet.contracts), a.valuer.tour.order) for a in agents])
    assert runs[0] == runs[1]


class FaultyBus:
    """A simulated broadcast with losses, duplicates, held-back copies and a kill: the
    world's part is played by telling the live agents of the loss ``lost_after`` later."""

    POLL = 0.25

    def __init__(self, faults: FaultModel, seed: int, latency=0.001):
        self.agents = []
        self.injector = FaultInjector(faults, seed)
        self.latency = latency
        self.queue = []
        self.order = 0
        self.now = 0.0
        self.dead = set()
        self.deliveries = 0

    def attach(self, agent):
        self.agents.append(agent)

    def publish(self, message):
        if message.sender in self.dead:
            return
        for agent in self.agents:
            if agent.uav != message.sender:
                for delay in self.injector.fate():
                    self.order += 1
                    heapq.heappush(self.queue, (self.now + self.latency + delay, self.order,
                                                agent.uav, message))

    def live(self):
        return [a for a in self.agents if a.uav not in self.dead]

    def run(self, session, remaining, check, kill=None, roll=False, lost_after=0.3,
            limit=3600.0):
        """One session; ``kill``: (delivery number, uav). Returns the simulated time."""
        members = [a.uav for a in self.live()]
        for agent in self.live():
            agent.begin(session, members, self.now, remaining, roll)
        killed_at, told = None, False
        next_poll = self.now
        start = self.now
        while any(a.active for a in self.live()):
            assert self.now - start < limit, 'the session did not end'
            if self.queue and self.queue[0][0] <= next_poll:
                self.now, _, uav, message = heapq.heappop(self.queue)
                if uav in self.dead:
                    continue
                self.agents[uav].on_message(message, self.now)
                self.deliveries += 1
                check(self)
                if kill is not None and killed_at is None and self.deliveries >= kill[0]:
                    self.dead.add(kill[1])
                    killed_at = self.now
                continue
            self.now = next_poll
            next_poll += self.POLL
            if killed_at is not None and not told and self.now - killed_at >= lost_after:
                told = True
                for agent in self.live():
                    agent.lose([kill[1]], self.now)
            for agent in self.live():
                agent.tick(self.now)
            check(self)
        return self.now - start


def sound(bus, capital):
    problems = double_holdings(bus.live()) + money_problems(bus.agents, capital) \
        + two_trades_in_a_round(bus.agents) + (stale_implied(bus.agents) if not bus.dead else [])
    assert not problems, problems


fault_cases = st.tuples(st.sampled_from([0.0, 0.05, 0.2, 0.4]), st.sampled_from([0.0, 0.1, 0.3]),
                        st.sampled_from([0.0, 0.2, 0.5]), st.integers(0, 2**31 - 1))


CONFIGS = {'tour only': TOUR_ONLY, 'default': MarketConfig()}
"""Markets without and with the finish priced, the rebalancing stage and its swaps."""
configs = st.sampled_from(sorted(CONFIGS))


@settings(max_examples=100, deadline=None)
@given(market_cases, fault_cases, st.integers(0, 400), st.integers(0, 4), configs)
@example((3, 8, 80, 5, 1), (0.2, 0.1, 0.2, 1), 25, 1, 'tour only')
@example((3, 2, 15, 0, 1), (0.4, 0.0, 0.0, 0), 0, 0, 'tour only')  # a roll after a timeout
@example((4, 4, 15, 0, 2), (0.2, 0.0, 0.0, 56), 16, 0, 'tour only')  # a lost seller's award
@example((5, 6, 102, 738, 2), (0.4, 0.1, 0.2, 53594), 292, 0, 'tour only')  # to a lost winner
@example((4, 10, 15, 0, 3), (0.4, 0.0, 0.0, 0), 0, 0, 'tour only')  # slow: 40% loss
def test_invariants_hold_after_every_delivery_under_faults_and_kills(case, faults, kill_at,
                                                                     pick, config):
    """Random markets, random losses, duplicates and reorderings, and a UAV killed at a
    random delivery: after every delivery no contract has two live holders and money is
    conserved; every session ends; a roll call then leaves every contract with exactly one
    live holder."""
    n_uavs, n_pois, horizon, seed, k = case
    loss, duplicate, reorder, fault_seed = faults
    redundancy = [min(k, max(n_uavs - 1, 1))] * n_pois
    bus = FaultyBus(FaultModel(loss, duplicate, reorder), fault_seed)
    agents = make_market(n_uavs, n_pois, redundancy, horizon, seed, CONFIGS[config], bus)
    capital = MarketConfig().capital

    def check(b):
        sound(b, capital)
    victim = pick % n_uavs if n_uavs > 1 else None
    bus.run(0, redundancy, check, kill=None if victim is None else (kill_at, victim))
    survivors = bus.live()
    bus.run(1, redundancy, check, roll=True)
    owners = holders(survivors, with_trust=True)
    assert sorted(owners) == list(range(sum(redundancy)))
    assert all(len(h) == 1 for h in owners.values())
    assert_nothing_placeable_in_trust(survivors)
    for a in survivors:
        assert len(set(a.wallet.contracts.values())) == len(a.wallet.contracts)
        assert sorted(a.valuer.tour.order) == sorted(a.wallet.contracts.values())


@settings(max_examples=30, deadline=None)
@given(market_cases, fault_cases, configs)
# A seller gave up on a member stuck re-sending an earlier turn (offer_timeout counted from
# the announcement, not from the member's silence).
@example((4, 11, 106, 4824, 2), (0.4, 0.1, 0.2, 719), 'tour only')
def test_losses_duplicates_and_reordering_do_not_change_the_outcome(case, faults, config):
    """Without kills, what a session settles on does not depend on the faults."""
    n_uavs, n_pois, horizon, seed, k = case
    redundancy = [min(k, n_uavs)] * n_pois
    outcomes = []
    for model in (FaultModel(), FaultModel(*faults[:3])):
        bus = FaultyBus(model, faults[3])
        agents = make_market(n_uavs, n_pois, redundancy, horizon, seed, CONFIGS[config],
                             bus)
        bus.run(0, redundancy, lambda b: None)
        outcomes.append([(a.wallet.contracts, round(a.wallet.capital, 6)) for a in agents])
        assert all(a.session.converged for a in agents)
        owners = holders(agents, with_trust=True)    # none lost on the way, none twice
        assert sorted(owners) == list(range(sum(redundancy)))
        assert all(len(h) == 1 for h in owners.values())
    assert outcomes[0] == outcomes[1]


def costly(agent, reward):
    model = agent.valuer.tour.model
    agent.valuer.tour = Tour(CostModel(model.lead, model.legs, model.now, model.horizon,
                                       reward), agent.valuer.tour.order)


def test_a_contract_its_holder_cannot_reach_goes_to_a_uav_that_can_even_at_a_loss():
    poi_xy = np.array([[5, 0], [29, 29]])
    bus = LocalBus()
    holder = make_agent(0, 2, (0, 0), poi_xy, {0: 0, 1: 1}, 100, bus, [1, 1])
    other = make_agent(1, 2, (29, 0), poi_xy, {}, 100, bus, [1, 1])
    blind_to(holder, 1)
    # Flying there costs the other UAV more than the visit pays: it would never buy it.
    costly(other, RewardConfig(step_cost=5.0))
    assert other.valuer.marginal(1) < 0
    assert run_session([holder, other], 0, remaining=(1, 1))
    assert holder.wallet.contracts == {0: 0} and holder.trust == {}
    assert other.wallet.contracts == {1: 1} and other.valuer.tour.order == [1]
    assert holder.wallet.capital + other.wallet.capital == 2 * MarketConfig().capital
    assert_holdings_sound([holder, other], 2, 2 * MarketConfig().capital)


def test_two_pois_the_holder_only_flies_between_do_not_vouch_for_each_other():
    """The holder's table flies from POI 1 to POI 2 and back, but reaches neither from
    where it is nor from the POI it can reach: it would hover with both. Both go to the
    UAV that can fly there, even at a loss."""
    poi_xy = np.array([[5, 0], [29, 29], [27, 29]])
    bus = LocalBus()
    holder = make_agent(0, 3, (0, 0), poi_xy, {0: 0, 1: 1, 2: 2}, 100, bus, [1, 1, 1])
    other = make_agent(1, 3, (29, 0), poi_xy, {}, 100, bus, [1, 1, 1])
    model = holder.valuer.tour.model
    lead = Legs(model.lead.steps.copy(), model.lead.distance.copy())
    legs = Legs(model.legs.steps.copy(), model.legs.distance.copy())
    lead.steps[[1, 2]] = np.inf
    legs.steps[0, [1, 2]] = np.inf
    holder.valuer.tour = Tour(CostModel(lead, legs, model.now, model.horizon, REWARD),
                              holder.valuer.tour.order)
    costly(other, RewardConfig(step_cost=5.0))    # it would never buy them
    assert other.valuer.marginal(1) < 0 and other.valuer.marginal(2) < 0
    assert run_session([holder, other], 0, remaining=(1, 1, 1))
    assert holder.wallet.contracts == {0: 0} and holder.trust == {}
    assert other.wallet.contracts == {1: 1, 2: 2}
    assert_holdings_sound([holder, other], 3, 2 * MarketConfig().capital)


def test_a_contract_no_uav_can_reach_stays_in_trust_and_is_reported():
    poi_xy = np.array([[5, 0], [29, 29]])
    bus = LocalBus()
    holder = make_agent(0, 2, (0, 0), poi_xy, {0: 0, 1: 1}, 100, bus, [1, 1])
    other = make_agent(1, 2, (29, 0), poi_xy, {}, 100, bus, [1, 1])
    for agent in (holder, other):
        blind_to(agent, 1)
    assert run_session([holder, other], 0, remaining=(1, 1))
    assert holder.trust == {1: 1} and 1 not in other.wallet.contracts
    assert any(level == 'warning' and 'contract 1 (POI 1)' in text
               for level, text in holder.events)
    assert_holdings_sound([holder, other], 2, 2 * MarketConfig().capital)


def test_a_negative_offer_counts_only_in_a_trust_auction():
    """A sale is paid: an offer below nothing is refused. A contract in trust goes for
    nothing to whoever values it most, losses included."""
    poi_xy = np.array([[5, 0], [29, 29]])
    for trust in (False, True):
        bus = LocalBus()
        seller = make_agent(0, 2, (0, 0), poi_xy, {} if trust else {0: 0}, 100, bus, [1, 1])
        make_agent(1, 2, (29, 0), poi_xy, {}, 100, bus, [1, 1])
        if trust:       # in trust with a seller that cannot fly there itself
            seller.holdings.adopt({0: 0})
            blind_to(seller, 0)
        seller.begin(0, [0, 1], 0.0, remaining=(1, 1))
        sale, = [m for m in bus.queue if isinstance(m, Announce)]
        assert [lot.contract for lot in sale.lots] == [0] and sale.trust == trust
        seller.on_message(Announce('0:1', 0, 1, 1), 0.0)
        seller.on_message(Bids('0:1', 1, (Offer(0, 0, -5.0),)), 0.0)
        refused = seller.dropped['price beyond all the money there is']
        award = seller.journal.get(('0:0', Award))
        if trust:
            assert refused == 0 and award.winner == 1
        else:       # the offer is refused, so none could clear: no award at all
            assert refused == 1 and award is None and not seller.escrow


def test_an_answer_addressed_to_another_uav_than_the_seller_is_dropped():
    seller, bidder, sale, sheet = seller_and_bidder()
    seller.on_message(sheet, 0.0)
    award, = [m for m in seller.bus.queue if isinstance(m, Award)]
    seller.on_message(Ack('0:1', 1, 0, award.contract, award.price, True), 0.0)  # UAV 1's
    assert seller.dropped['answer addressed to a UAV that is not the seller'] == 1
    assert seller.escrow


def forged_sheet(seller, bidder, sale, sheet):
    """Two offers for one lot: the seller drops the sheet, and the real one still counts."""
    offer = sheet.offers[0]
    return seller, Bids(sheet.auction, 1, (offer, offer))


def offer_for_no_lot(seller, bidder, sale, sheet):
    return seller, Bids(sheet.auction, 1, (Offer(0, 5, 10.0),))


def lot_without_reserve(seller, bidder, sale, sheet):
    bidder.begin(1, [0, 1], now=0.0)
    return bidder, Announce('1:0', 1, 0, 0, (replace(sale.lots[0], reserve=None),))


def late_roll_call(seller, bidder, sale, sheet):
    bidder.begin(1, [0, 1], now=0.0)
    return bidder, Announce('1:0', 1, 0, 0, roll=True)


def award_out_of_trust(seller, bidder, sale, sheet):
    return bidder, Award(sale.auction, 0, 0, 1, 0.0, trust=True)


def claim_of_no_contract(seller, bidder, sale, sheet):
    seller.begin(1, [0, 1], now=0.0, remaining=(1, 1), roll=True)   # UAV 0 calls the roll
    return seller, Claim('1:0', 1, 0, (99,))


@pytest.mark.parametrize('make, reason', [
    (forged_sheet, 'bid sheet with two offers for one lot'),
    (offer_for_no_lot, 'offer for a lot never announced'),
    (lot_without_reserve, 'lot without its reserve'),
    (late_roll_call, 'roll call outside the first round'),
    (award_out_of_trust, 'award that contradicts the auction'),
    (claim_of_no_contract, 'claim of a contract that does not exist'),
])
def test_a_message_that_makes_no_sense_is_dropped_for_its_reason(make, reason):
    seller, bidder, sale, sheet = seller_and_bidder()
    receiver, message = make(seller, bidder, sale, sheet)
    held = (dict(receiver.wallet.contracts), dict(receiver.escrow), receiver.wallet.capital)
    receiver.on_message(message, 0.0)
    assert receiver.dropped[reason] == 1
    assert (receiver.wallet.contracts, receiver.escrow, receiver.wallet.capital) == held


def test_a_message_from_outside_the_session_is_dropped():
    agents = make_market(3, 3, [1] * 3, 80, 2)
    agents[0].begin(0, [0, 1], now=0.0)       # UAV 2 is not in the session
    agents[0].on_message(Announce('0:2', 0, 2, 2), 0.0)
    assert agents[0].dropped['not a member of the session'] == 1
    assert 2 not in agents[0].session.round.announces


def test_a_dropped_sheet_leaves_room_for_the_real_one():
    seller, bidder, sale, sheet = seller_and_bidder()
    seller.on_message(forged_sheet(seller, bidder, sale, sheet)[1], 0.0)
    seller.on_message(sheet, 0.0)
    award, = [m for m in seller.bus.queue if isinstance(m, Award)]
    assert award.winner == 1 and seller.escrow == {0: 0}


class RecordingBus(LocalBus):
    """A :class:`LocalBus` that keeps every message published."""

    def __init__(self):
        super().__init__()
        self.published = []

    def publish(self, message):
        self.published.append(message)
        super().publish(message)


@pytest.mark.parametrize('config', sorted(CONFIGS))
def test_only_the_members_of_a_trade_announce_again_and_a_nudge_gets_the_rest(config):
    """After the first round of a stage a member announces only if the last round's
    matching gave it a trade; the others' lots are implied (and equal to what they would
    have sent). A peer that asks anyway gets the implied announcement from the journal."""
    n = 6
    bus = RecordingBus()
    agents = make_market(n, 14, [1] * 14, 90, 3, CONFIGS[config], bus)
    assert run_session(agents, 0)
    assert stale_implied(agents) == []
    announcers, awards = defaultdict(set), defaultdict(list)
    for m in bus.published:
        if isinstance(m, Announce):
            announcers[m.turn // n].add(m.seller)
        elif isinstance(m, Award):
            awards[parse_auction(m.auction)[1] // n].append(m)
    rounds = agents[0].session.round.index + 1
    assert announcers[0] == set(range(n))
    for index in range(1, rounds):
        traded = {u for a in match(awards[index - 1]).values() for u in (a.seller, a.winner)}
        assert announcers[index] == set(range(n)) or announcers[index] <= traded, index
    quiet = [(i, u) for i in range(1, rounds) for u in range(n) if u not in announcers[i]]
    assert len(quiet) > n       # implied, not sent
    index, uav = quiet[-1]
    kept = agents[uav].journal[(f'0:{index * n + uav}', Announce)]
    assert kept.seller == uav and not kept.trust
    agents[uav].on_message(Nudge(kept.auction, (uav + 1) % n, uav), 1e6)
    assert bus.published[-1] == kept


class SteppedBus(LocalBus):
    """A :class:`LocalBus` that delivers one message at a time, for a test to stop in a
    state it wants."""

    def deliver_until(self, condition, now=0.0):
        while self.queue:
            self.deliver(self.queue.popleft(), now)
            if condition():
                return True
        return False


def stopped_at_an_implied_announcement():
    """Six UAVs in a session, stopped where UAV 0 is in an announcement phase holding an
    announcement it implied for another member: (agents, bus, that member)."""
    bus = SteppedBus()
    agents = make_market(6, 14, [1] * 14, 90, 3, TOUR_ONLY, bus)
    for a in agents:
        a.begin(0, range(6), 0.0)

    def implied_at_0():
        r = agents[0].session.round
        return r.phase == 'announce' and r.index > 0 and any(
            u != 0 and u in r.announces for u in range(6))
    assert bus.deliver_until(implied_at_0)
    r = agents[0].session.round
    return agents, bus, min(u for u in r.announces if u != 0)


def test_an_announcement_other_than_the_one_implied_is_dropped_and_the_implied_stands():
    agents, bus, member = stopped_at_an_implied_announcement()
    r = agents[0].session.round
    implied = r.announces[member]
    forged = replace(implied, lots=(Lot(0, agents[0].contract_pois[0], 1.0, 1.0, 0.0),))
    agents[0].on_message(forged, 0.0)
    assert agents[0].dropped['announcement other than the one implied or heard'] == 1
    assert r.announces[member] is implied
    agents[0].on_message(implied, 0.0)               # the same again: nothing to drop
    assert agents[0].dropped['announcement other than the one implied or heard'] == 1


def test_a_member_behind_answers_a_nudge_about_a_later_round_with_its_own_round():
    """A peer that went on waits for this UAV's part of a round it has not reached: it
    sends again what it sent in its own round, so that the peer hears it is alive."""
    agents, bus, _ = stopped_at_an_implied_announcement()
    behind = agents[0]
    r = behind.session.round
    own = behind.journal.about(behind.rounds.auction(r.index))
    assert own                                   # it sent (or keeps) its announcement
    bus.queue.clear()
    later = behind.rounds.auction(r.index + 1)
    behind.on_message(Nudge(later, 1, 0), 10.0)
    assert list(bus.queue) == own


def test_nudges_about_rounds_to_come_make_a_member_send_at_most_once_a_retry_interval():
    """A member with a key nudges a peer whose session is over about round after round
    to come: the peer passes them (an honest member behind needs that), but sends new
    messages at most once per ``market.retry_interval`` for each nudging peer."""
    agents = make_market(2, 3, [1] * 3, 80, 2)
    assert run_session(agents, 0)
    done, bus = agents[0], agents[0].bus
    bus.queue.clear()
    base = done.session.round.index + 1
    for k in range(500):                     # 500 nudges within 5 retry intervals
        done.on_message(Nudge(f'0:{(base + k) * 2}', 1, 0), k * 0.01)
    assert 0 < len(bus.queue) <= 2 * 5
