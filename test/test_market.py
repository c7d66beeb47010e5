"""The market's invariants, on tours costed from random geometry (no tables involved)."""
import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from replanner_msgs_py.messages import Announce, Award
from replanner_uav.config import MarketConfig
from replanner_uav.market import LocalBus, MarketAgent, Wallet, initial_deal, run_session
from replanner_uav.qtable import Legs
from replanner_uav.tour import CostModel, Tour, TourValuer, utility
from replanner_world.reward import RewardConfig

REWARD = RewardConfig()


def geometry_model(uav_xy, poi_xy, horizon):
    """King-move steps and straight-line distance between points: a stand-in for a table."""
    def legs(a, b):
        delta = np.abs(a[:, None, :] - b[None, :, :])
        return Legs(delta.max(axis=2).astype(float), np.hypot(delta[..., 0], delta[..., 1]))
    lead = legs(uav_xy[None], poi_xy)
    return CostModel(Legs(lead.steps[0], lead.distance[0]), legs(poi_xy, poi_xy), 0, horizon,
                     REWARD)


def make_market(n_uavs, n_pois, redundancy, horizon, seed, config=MarketConfig()):
    rng = np.random.default_rng(seed)
    uav_xy = rng.integers(0, 30, size=(n_uavs, 2))
    poi_xy = rng.integers(0, 30, size=(n_pois, 2))
    bus = LocalBus()
    agents = []
    held = initial_deal(redundancy, range(n_uavs), seed)
    for u in range(n_uavs):
        valuer = TourValuer(Tour(geometry_model(uav_xy[u], poi_xy, horizon)))
        wallet = Wallet(capital=config.capital)
        for contract, poi in held[u].items():
            wallet.contracts[contract] = poi
            valuer.gain(poi)
        agent = MarketAgent(u, wallet, valuer, config, bus)
        bus.attach(agent)
        agents.append(agent)
    return agents


def total_utility(agents):
    return sum(a.valuer.tour.value() for a in agents)


def holders(agents):
    owners = {}
    for a in agents:
        for contract in a.wallet.contracts:
            owners.setdefault(contract, []).append(a.uav)
    return owners


def assert_holdings_sound(agents, contracts, capital):
    """Every contract has exactly one holder, nobody holds two contracts of one POI, tours
    match wallets, and capital only moves (it is conserved)."""
    owners = holders(agents)
    assert sorted(owners) == list(range(contracts))
    assert all(len(h) == 1 for h in owners.values())
    for a in agents:
        assert len(set(a.wallet.contracts.values())) == len(a.wallet.contracts)
        assert sorted(a.valuer.tour.order) == sorted(a.wallet.contracts.values())
        assert a.wallet.capital >= 0
    assert sum(a.wallet.capital for a in agents) == pytest.approx(capital)


market_cases = st.tuples(st.integers(1, 5), st.integers(1, 12), st.integers(15, 120),
                         st.integers(0, 10_000), st.integers(1, 3))


@settings(max_examples=60, deadline=None)
@given(market_cases)
def test_market_invariants(case):
    n_uavs, n_pois, horizon, seed, k = case
    redundancy = [min(k, n_uavs)] * n_pois
    agents = make_market(n_uavs, n_pois, redundancy, horizon, seed)
    contracts = sum(redundancy)
    capital = sum(a.wallet.capital for a in agents)
    before = total_utility(agents)
    converged = run_session(agents, 0)
    assert_holdings_sound(agents, contracts, capital)
    # The session converged, within the bound every trade's gain implies.
    trades = sum(a.trades for a in agents)
    gain = total_utility(agents) - before
    assert converged
    assert gain >= trades * MarketConfig().min_gain - 1e-6
    turns = agents[0].session.turn
    bound = (trades + 1) * (contracts + n_uavs) + n_uavs
    assert turns <= bound
    # Every agent saw the same session.
    assert len({a.session.turn for a in agents}) == 1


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


def test_a_far_contract_goes_to_the_uav_near_it_and_the_seller_is_paid():
    # UAV 0 at the origin holds a POI next to UAV 1, far away; UAV 1 holds nothing.
    poi_xy = np.array([[28, 28], [1, 1]])
    bus = LocalBus()
    agents = []
    for u, (xy, pois) in enumerate([((0, 0), {0: 0, 1: 1}), ((29, 29), {})]):
        valuer = TourValuer(Tour(geometry_model(np.array(xy), poi_xy, 100)))
        wallet = Wallet(dict(pois), 1000.0)
        for poi in pois.values():
            valuer.gain(poi)
        agents.append(MarketAgent(u, wallet, valuer, MarketConfig(), bus))
        bus.attach(agents[-1])
    run_session(agents, 0)
    assert agents[0].wallet.contracts == {1: 1}
    assert agents[1].wallet.contracts == {0: 0}
    assert agents[0].wallet.capital > 1000.0 > agents[1].wallet.capital
    assert agents[0].trades == 1


def test_no_trade_when_it_would_not_lower_the_pair_cost():
    # Each UAV already holds the POI next to it: every auction ends without a sale.
    poi_xy = np.array([[1, 1], [28, 28]])
    bus = LocalBus()
    agents = []
    for u, xy in enumerate([(0, 0), (29, 29)]):
        valuer = TourValuer(Tour(geometry_model(np.array(xy), poi_xy, 100)))
        agents.append(MarketAgent(u, Wallet({u: u}, 1000.0), valuer, MarketConfig(), bus))
        valuer.gain(u)
        bus.attach(agents[-1])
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


def test_a_silent_seller_turn_times_out_and_the_session_goes_on():
    config = MarketConfig()
    agents = make_market(3, 4, [1] * 4, 80, 1, config)
    bus = agents[0].bus
    for a in agents[1:]:                      # UAV 0 is gone: never starts, never speaks
        a.begin(0, [0, 1, 2], now=0.0)
    bus.queue.clear()
    for a in agents[1:]:
        a.tick(config.turn_timeout + 0.1)
    assert all(a.session.turn >= 1 for a in agents[1:])


def test_stale_and_foreign_messages_are_ignored():
    agents = make_market(2, 3, [1] * 3, 80, 2)
    agent = agents[1]
    agent.begin(0, [0, 1], now=0.0)
    turn = agent.session.turn
    agent.on_message(Announce('9:9', 9, 9, 0, 0, 0, 1.0), 0.0)
    agent.on_message(Award('0:0', 1, 0, 1, 5.0), 0.0)   # claims to be from the wrong seller
    assert agent.session.turn == turn and agent.wallet.contracts == agents[1].wallet.contracts


def test_tour_utility_prices_time_like_the_reward():
    model = geometry_model(np.array([0, 0]), np.array([[3, 0], [6, 0]]), 50)
    value = utility(model, [0, 1])
    expected = sum(REWARD.poi_value(t, 50) for t in (3, 6)) - 6 * REWARD.step_cost \
        - 6 * REWARD.move_cost
    assert value == pytest.approx(expected)
    assert utility(model, [1, 0]) < value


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
def test_orphans_of_a_lost_uav_find_exactly_one_new_holder(case, victim_pick):
    n_uavs, n_pois, horizon, seed, k = case
    if n_uavs < 2:
        return
    redundancy = [min(k, n_uavs - 1)] * n_pois
    agents = make_market(n_uavs, n_pois, redundancy, horizon, seed)
    victim = agents[victim_pick % n_uavs]
    orphans = dict(victim.wallet.contracts)
    live = [a for a in agents if a is not victim]
    live[0].take_orphans(orphans)                      # the lowest live id auctions them
    capital = sum(a.wallet.capital for a in live)
    for a in live:
        a.bus.agents = live
    assert run_session(live, 1)
    owners = holders(live)
    for contract in orphans:
        assert len(owners.get(contract, [])) <= 1
    placed = [c for c in orphans if c in owners]
    assert len(placed) + len(live[0].orphans) == len(orphans)
    # An orphan stays in the auctioneer's trust only if it cannot hold it itself (it holds
    # the POI) and no other UAV valued it.
    for c in live[0].orphans:
        assert live[0].wallet.holds_poi(orphans[c])
    assert sum(a.wallet.capital for a in live) == pytest.approx(capital)
    assert all(len(set(a.wallet.contracts.values())) == len(a.wallet.contracts) for a in live)


def chain_market(makespan_price, buyer_xy=(25, 12)):
    """UAV 0 at the origin holds a chain of five POIs eastwards; UAV 1, idle, is off its end."""
    poi_xy = np.array([[5, 0], [10, 0], [15, 0], [20, 0], [25, 0]])
    bus = LocalBus()
    agents = []
    for u, (xy, pois) in enumerate([((0, 0), {c: c for c in range(5)}), (buyer_xy, {})]):
        valuer = TourValuer(Tour(geometry_model(np.array(xy), poi_xy, 100)),
                            makespan_price=makespan_price)
        wallet = Wallet(dict(pois), 1000.0)
        for poi in pois.values():
            valuer.gain(poi)
        agents.append(MarketAgent(u, wallet, valuer, MarketConfig(), bus))
        bus.attach(agents[-1])
    return agents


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
        agents = make_market(n_uavs, n_pois, redundancy, horizon, seed)
        for a in agents:
            a.valuer.makespan_price = 5.0
        assert run_session(agents, 0)
        assert_holdings_sound(agents, sum(redundancy), n_uavs * MarketConfig().capital)
        runs.append([(dict(a.wallet.contracts), a.valuer.tour.order) for a in agents])
    assert runs[0] == runs[1]
