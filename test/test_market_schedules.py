"""Schedules that broke market rules 15, as regression tests (docs/market.md, sections 1,
7 and 8): members that learn of a loss at different times, a claim and an ack that come
late. Each runs real agents on a bus the test drives, with every invariant checked after
every delivery."""
from collections import defaultdict

import pytest

from replanner_msgs_py.messages import Ack, Award, Claim
from replanner_uav.adversary import TOUR_ONLY, ScriptedBus, make_market, roll_call, settle
from replanner_uav.config import MarketConfig
from replanner_uav.invariants import (double_holdings, money_problems, stale_implied,
                                      two_trades_in_a_round)
from replanner_uav.market import match


def sound(agents, live, capital):
    found = double_holdings(live) + money_problems(agents, capital) \
        + two_trades_in_a_round(agents) + stale_implied(agents)
    assert not found, found


def held_once(agents, contracts):
    owners = defaultdict(list)
    for agent in agents:
        for contract in {*agent.wallet.contracts, *agent.trust}:
            owners[contract].append(agent.uav)
    assert sorted(owners) == list(range(contracts)) and all(
        len(h) == 1 for h in owners.values()), dict(owners)


def two_awards_to_one_winner(n, pois, seed):
    """The first round of a fault-free session in which two sellers award the same winner:
    (round, L the seller the matching picks, W the winner, S the other seller)."""
    bus, awards = ScriptedBus(), defaultdict(list)
    publish = bus.publish
    bus.publish = lambda m: (awards[int(m.auction.split(':')[1]) // n].append(m)
                             if isinstance(m, Award) else None, publish(m))
    agents = make_market(n, pois, [1] * pois, 60, seed, TOUR_ONLY, bus)
    for agent in agents:
        agent.begin(0, range(n), 0.0)
    bus.flush()
    for index, round_awards in sorted(awards.items()):
        for seller, award in sorted(match(round_awards).items()):
            rivals = [a.seller for a in round_awards if a.winner == award.winner
                      and a.seller != seller]
            if rivals:
                return index, seller, award.winner, rivals[0]
    raise AssertionError('no round with two awards to one winner')


# (UAVs, POIs, seed): markets where the schedule below exists (found by the function
# above: 46 of seeds 0-19) and that rules 15 failed: these 22, each with a stale implied
# announcement (the step before the crash); 5 of them went on to a KeyError, a contract
# held twice or a session that never ended.
CRASH_CASES = [(3, 6, 0), (5, 10, 0), (3, 6, 3), (4, 8, 3), (5, 10, 3), (3, 6, 4),
               (5, 10, 4), (5, 10, 5), (3, 6, 6), (5, 10, 6), (5, 10, 7), (4, 8, 10),
               (3, 6, 11), (3, 6, 12), (5, 10, 13), (3, 6, 15), (5, 10, 15), (5, 10, 16),
               (3, 6, 18), (5, 10, 18), (4, 8, 19), (5, 10, 19)]


@pytest.mark.parametrize('n, pois, seed', CRASH_CASES)
def test_a_seller_dies_after_an_award_its_winner_never_got_and_the_winner_hears_first(
        n, pois, seed):
    """Seller L awards winner W and dies just after; its award to W is lost. W hears of
    the loss first, S (another seller that awarded W in that round) only once W's answer
    to it has arrived. Under rules 15, W matched again without L and accepted S's award,
    S (whose matching still had L winning W) closed the sale, then re-offered the contract
    it had just sold and crashed on it (KeyError). Now W never matches a round in a
    membership other than the round's own: it refuses, and every invariant holds."""
    index, lost, winner, rival = two_awards_to_one_winner(n, pois, seed)
    bus = ScriptedBus()
    agents = make_market(n, pois, [1] * pois, 60, seed, TOUR_ONLY, bus)
    capital = TOUR_ONLY.capital
    publish, state = bus.publish, {'crashed': False, 'rival heard': False}

    def publish_then_die(m):
        publish(m)
        if isinstance(m, Award) and m.seller == lost and \
                int(m.auction.split(':')[1]) // n == index:
            bus.inflight = [(r, x) for r, x in bus.inflight if not (x is m and r == winner)]
            bus.crashed.add(lost)
            state['crashed'] = True
    bus.publish = publish_then_die
    for agent in agents:
        agent.begin(0, range(n), 0.0)
    live = [a for a in agents if a.uav != lost]
    told = set()
    for _ in range(100_000):
        if not any(a.active for a in live):
            break
        if state['crashed'] and winner not in told:
            told.add(winner)
            agents[winner].lose([lost], bus.now)         # W hears of the loss first
        if state['rival heard'] and len(told) < len(live):
            for agent in live:
                if agent.uav not in told:
                    told.add(agent.uav)
                    agent.lose([lost], bus.now)
        if bus.inflight:
            receiver, message = bus.inflight[0]
            bus.deliver(0)
            if receiver == rival and isinstance(message, Ack) and message.winner == winner \
                    and int(message.auction.split(':')[1]) // n == index:
                state['rival heard'] = state['crashed']
        else:
            state['rival heard'] = state['crashed']   # nothing in flight: the world's notice
            bus.now += 1.0
            for agent in live:
                agent.tick(bus.now)
        sound(agents, live, capital)
    assert state['crashed'] and not any(a.active for a in live)
    roll_call(live, [1] * pois, bus, view=1)
    held_once(live, pois)
    sound(agents, live, capital)


def test_a_claim_that_comes_late_is_waited_for_and_never_replaced():
    """A roll call whose claim from a live member is lost again and again, for far longer
    than any timeout, while the rest of its traffic flows: the caller waits (rules 15 went
    on without it after a turn timeout and re-issued its contracts: held twice). When a
    claim gets through, the roll call ends with every contract held once."""
    config = MarketConfig(offer_timeout=5.0, retry_interval=1.0)
    bus = ScriptedBus()
    agents = make_market(3, 6, [1] * 6, 60, 5, config, bus)
    late, lost = 2, []
    publish = bus.publish
    bus.publish = lambda m: lost.append(m) if isinstance(m, Claim) and m.uav == late \
        and bus.now < 200 else publish(m)
    for agent in agents:
        agent.begin(1, range(3), 0.0, [1] * 6, roll=True)
    caller = agents[0]
    for _ in range(200):                       # 200 s of the claim lost, one way
        bus.flush()
        bus.now += 1.0
        for agent in agents:
            agent.tick(bus.now)
        sound(agents, agents, config.capital)
        assert caller.session.round.phase == 'roll' and not caller.trust
    assert len(lost) > 10
    for _ in range(200):                       # the link heals
        if not any(a.active for a in agents):
            break
        bus.flush()
        bus.now += 1.0
        for agent in agents:
            agent.tick(bus.now)
        sound(agents, agents, config.capital)
    assert not any(a.active for a in agents)
    held_once(agents, 6)


def test_a_message_of_a_newer_view_waits_and_one_of_an_older_view_is_dropped():
    """Section 1: a member that heard of a loss first restarts in the new view (rounds
    numbered from view * max_rounds); its messages wait at a member that has not heard
    yet, and are taken once the world's notice reaches it; what the slow member sent in
    the old view is dropped, counted, by the one that moved on."""
    bus = ScriptedBus()
    agents = make_market(3, 4, [1] * 4, 60, 3, TOUR_ONLY, bus)
    for agent in agents:
        agent.begin(0, range(3), 0.0)
    fast, slow = agents[1], agents[2]
    bus.crashed.add(0)
    fast.lose([0], 0.0, view=1)
    assert fast.session.view == 1 and fast.session.round.index == TOUR_ONLY.max_rounds
    bus.flush({slow.uav})                 # the fast member's new-view announcement too
    assert slow.session.view == 0 and any(m.view == 1 for m in slow.pending)
    bus.flush({fast.uav})                 # the slow member's old-view messages
    assert fast.dropped['older view'] >= 1
    slow.lose([0], 1.0, view=1)
    assert slow.session.view == 1 and not any(m.view == 1 for m in slow.pending)
    settle([fast, slow], bus)
    assert fast.session.converged and slow.session.converged
    roll_call([fast, slow], [1] * 4, bus, view=1)
    held_once([fast, slow], 4)


def test_a_member_that_abandoned_a_round_answers_an_award_of_it_again():
    """Its refusal of an award it held when a view change came is lost: the seller sends
    the award again, and gets the refusal again (the seller waits for it, whatever
    the time)."""
    for seed in range(40):
        bus = ScriptedBus()
        agents = make_market(4, 8, [1] * 8, 60, seed, TOUR_ONLY, bus)
        for agent in agents:
            agent.begin(0, range(4), 0.0)

        def holding_an_award():
            for a in agents:
                r = a.session.round
                if r.phase == 'awards' and any(w.winner == a.uav for w in r.awards.values()):
                    return a, next(w for w in r.awards.values() if w.winner == a.uav)
            return None
        found = None
        while bus.inflight and found is None:
            bus.deliver(0)
            found = holding_an_award()
        if found is None:
            continue
        member, award = found
        gone = next(u for u in range(4) if u not in (member.uav, award.seller))
        member.lose([gone], bus.now, view=1)
        assert member.session.round.phase == 'abandoned'
        refusals = [m for _, m in bus.inflight if isinstance(m, Ack) and m.winner == member.uav]
        assert refusals and not refusals[0].accepted
        bus.inflight = [(r, m) for r, m in bus.inflight if not isinstance(m, Ack)]   # lost
        bus.now += 10.0
        member.on_message(award, bus.now)
        # Acks are broadcast: one copy per receiver, all the same message.
        assert {m for _, m in bus.inflight if isinstance(m, Ack)} == {refusals[0]}
        return
    raise AssertionError('no market stopped with an award held in the awards phase')


def test_a_late_award_naming_a_contract_that_does_not_exist_is_dropped_not_answered():
    """The codec cannot know the scenario's contracts: the agent checks an award's before
    anything else, so a late one (answered without its round) cannot make it raise."""
    bus = ScriptedBus()
    agents = make_market(2, 3, [1] * 3, 60, 2, TOUR_ONLY, bus)
    for agent in agents:
        agent.begin(0, range(2), 0.0)
    settle(agents, bus)
    late = Award('0:0', 0, 999, 1, 5.0)          # round 0 is over: it would be refused
    agents[1].on_message(late, bus.now)
    assert agents[1].dropped['award that contradicts the auction'] == 1
    assert not [m for _, m in bus.inflight if isinstance(m, Ack)]


def test_an_award_whose_answer_a_member_missed_before_its_seller_was_lost_stays_open():
    """Found by ``bench adversary --liars`` (2026-12-22, a schedule with no liar; shrunk by
    hand to these moves): UAV 1 heard seller 3's award of contract 3 to UAV 2 but, cut
    off from UAV 2, never its acceptance; then the world counted 3 lost. Its ledger took
    contract 3 for nobody's, and when UAV 2 sold it in the next view UAV 1 refused the
    award as one its record did not back (an honest seller refused: never without a
    liar). An award whose answer a member has not heard, a party of it lost, now leaves
    every outcome open: the winner may hold the contract, or nobody."""
    from replanner_uav.adversary import MarketMachine
    state = MarketMachine()
    state.start(n_uavs=4, n_pois=5, told_first=set(), blind=set(), priced=True, seed=473,
                k=1, roll=True, capital=None, liar=None, lost_first=None)
    for move, kwargs in [
            ('deliver', dict(picks=[10223])), ('drop', dict(i=2100)),
            ('deliver', dict(picks=[301, 29651, 38, 1849, 436, 14205, 633994, 17487, 242613])),
            ('flow', dict(n=3)), ('flow', dict(n=10)), ('flow', dict(n=30)),
            ('flow', dict(n=30)), ('cut_or_heal_one_way', dict(a=2, b=1)),
            ('wait', dict(dt=250.0, who=1)), ('wait', dict(dt=0.3, who=3)),
            ('drop', dict(i=0)), ('deliver', dict(picks=[0])), ('flow', dict(n=10)),
            ('count_lost_while_alive', dict(u=3))]:
        getattr(state, move)(**kwargs)
        state.market_invariants()
    state.teardown()
    refused = sum(a.dropped['award refused: the record does not give the seller the contract']
                  for a in state.agents)
    assert refused == 0


@pytest.mark.parametrize('heard_first', ['award', 'loss'])
def test_an_unanswered_award_of_a_lost_party_leaves_every_outcome_open(heard_first):
    """The ledger's side of the schedule above, whichever comes first, the award or the
    world's notice of its seller's loss (a late copy of the award): the contract may be
    the winner's or nobody's, the swap may be the winner's or nobody's, and the winner's
    money is unknown; an answer heard later settles it."""
    from replanner_uav.market.ledger import NOBODY, Ledger
    ledger = Ledger(3, [0, 1, 2], 100.0)
    ledger.deal({0: {0: 0}, 1: {1: 1}, 2: {2: 2}})
    ledger.begin({0, 1, 2}, {0, 1, 2}, (), ())
    award = Award('0:0', 0, 0, 1, 30.0, swap=1)
    if heard_first == 'award':
        ledger.hear(award)
        ledger.lose([0])
    else:
        ledger.lose([0])
        ledger.hear(award)
    assert ledger.holders[0] == {1, NOBODY} and ledger.holders[1] == {1, NOBODY}
    assert ledger.may_hold(1, 0) and ledger.can_pay(1, 1e9)
    assert ledger.holders[2] == {2}
    ledger.hear(Ack('0:0', 1, 0, 0, 30.0, True, swap=1))
    assert ledger.holders[0] == {1} and ledger.holders[1] == {NOBODY}


@pytest.mark.parametrize('k', [10, 29, 33])
def test_a_callers_adoptions_a_view_change_kept_from_a_member_convict_nobody(k):
    """Found by an independent tester (2026-12-22, no liar, 8 of 150 such schedules): a
    UAV is counted lost while alive, each member told at its own time, and the caller of
    the new view's roll call adopts its orphans; a second UAV then crashes, and a member
    moved to the next view before the first trading round's sheets noted the adoptions.
    In that view the caller offered an adopted contract it had placed with itself, and
    the member, its record giving the contract to nobody, convicted it. A member that a
    view change may have kept from the adoptions now takes the caller for a possible
    holder of every contract that may be nobody's, as after a view it did not follow."""
    import random
    from replanner_uav.adversary import MarketMachine
    rng = random.Random(k)
    n = rng.randint(5, 8)
    state = MarketMachine()
    state.start(n_uavs=n, n_pois=rng.randint(3, 2 * n), seed=k, k=2, priced=True, roll=True,
                lost_first=None, told_first=set(), blind=set(),
                capital=rng.choice([None, 3.1415926535]), liar=None)
    first, second = rng.sample(range(1, n), 2)
    state.count_lost_while_alive(u=first)
    for who in rng.sample(range(n), n):
        state.tell(who=who, jump=False)
        state.flow(n=rng.choice([0, 3, 10, 30]))
    state.flow(n=rng.choice([10, 30, 100]))
    state.crash(u=second)
    for who in rng.sample(range(n), n):
        if state.bus.inflight:
            state.deliver(picks=[rng.randrange(10**6) for _ in range(rng.choice([1, 5, 20]))])
        state.tell(who=who, jump=True)
    state.market_invariants()
    state.teardown()
