"""A member with valid keys that breaks the rules (docs/market.md, section 13): every honest
member catches it on the public record (or on two versions of one message it signed),
stops trading with it, and loses nothing; once all caught it the world leaves it out, and
the session ends within a bound no member's behaviour can raise."""
from dataclasses import replace

import pytest

from replanner_uav.adversary import (ACCEPTS_FOR_THE_SELLER, EQUIVOCATES, ESCAPES, LIES, NOT_CAUGHT,
                                     SPLITS_A_TRADE, SWAPS_TWICE, TOUR_ONLY, WITHHOLDS,
                                     WITHHOLDS_ANNOUNCEMENTS, ScriptedBus, make_market, offence)
from replanner_uav.invariants import honest_convicted, money_problems
from replanner_uav.config import MarketConfig
from replanner_uav.market.acceptances import TWICE
from replanner_uav.market.seller import OPEN_SWAP
from replanner_uav.invariants import double_holdings, two_trades_in_a_round

PRICED = MarketConfig(offer_timeout=5.0, retry_interval=1.0)
LIMIT = 200_000


SWAPPING = replace(PRICED, capital=3.14)
"""Contracts rebalanced with capitals too small for a sale to clear: swaps do."""
LIE_CONFIGS = {'offered a contract again before a trade': PRICED}
"""The lies that show only where prices are set."""
BEHAVIOURS = {lie: how for lie, how in LIES.items()
              if not lie.startswith(ACCEPTS_FOR_THE_SELLER) and lie != TWICE}
"""The lies every honest member catches alike (same breach, same evidence); the seller
of an award whose acceptance only it got catches that liar otherwise than the rest, and a
winner that accepts two awards of a round in what it signs, and neither in its own state,
is caught for that or for what it then offers, whichever shows first."""


def run_with_liar(behaviour, n, pois, seed, config, limit=LIMIT, lies=LIES, liar=None,
                  put_out=True, order=None):
    """The liar among honest members on a bus that delivers everything, oldest first. Once
    every honest member caught it (and told the world), the world counts it lost: its
    signed notice reaches one honest member per step, the lowest first (each learns at
    its own time), as the world's ticks would (never, unless ``put_out``). Nothing else
    puts it out: a liar that left the honest members waiting for it without being caught
    would stall them here for good. The liar is UAV ``liar``, by default ``seed % n``;
    ``order`` (a :class:`random.Random`) delivers a copy in flight at random instead."""
    bus = ScriptedBus()
    agents = make_market(n, pois, [1] * pois, 60, seed, config, bus)
    liar = agents[seed % n if liar is None else liar]
    forge = lies[behaviour](liar, agents)
    bus.forger = None if forge is None else (liar.uav, forge)
    for agent in agents:
        agent.begin(0, range(n), 0.0, [1] * pois)
    honest = [a for a in agents if a is not liar]
    told: list = []
    for _ in range(limit):
        if not any(a.active for a in honest):
            break
        if put_out and len(told) < len(honest) and all(liar.uav in a.breaches for a in honest):
            agent = honest[len(told)]
            agent.lose([liar.uav], bus.now, view=1)
            told.append(agent.uav)
        elif bus.inflight:
            bus.deliver(0 if order is None else order.randrange(len(bus.inflight)))
        else:
            bus.now += 1.0
            for agent in agents:
                agent.tick(bus.now)
        assert double_holdings(honest) == [] and two_trades_in_a_round(honest) == []
    return agents, liar, honest


CASES = [(n, pois, seed) for n in (3, 4) for pois in (4, 6) for seed in range(4)]


def test_two_versions_of_a_liars_announcements_cost_the_honest_nothing():
    """A member that sends one member its announcements without their first lot: whatever
    the honest members then do, after every delivery no contract is held twice among
    them, none trades twice in a round, money is conserved and nobody honest is
    convicted (the handshake moves a contract only on its winner's answer)."""
    for n, pois, seed in CASES:
        agents, liar, honest = run_with_liar(EQUIVOCATES, n, pois, seed, TOUR_ONLY,
                                             limit=5_000)
        assert money_problems(agents, TOUR_ONLY.capital) == []
        assert honest_convicted(honest, {liar.uav}) == []


def test_two_versions_of_a_liars_announcements_are_caught_with_both_signed():
    """The members' bid sheets name different announcements, so each relays its copies:
    every honest member then holds both versions, signed by the liar (the evidence), and
    the session ends once the world leaves the liar out."""
    for n, pois, seed in CASES:
        agents, liar, honest = run_with_liar(EQUIVOCATES, n, pois, seed, TOUR_ONLY,
                                             limit=5_000)
        assert not any(a.active for a in honest), (n, pois, seed)
        verdicts = [a.breaches.get(liar.uav) for a in honest]
        if any(verdicts):
            first, second = verdicts[0].evidence
            assert first.sender == second.sender == liar.uav and first != second
            assert first.auction == second.auction and type(first) is type(second)


def test_a_lot_awarded_twice_is_not_sold_twice():
    """A seller signs two awards of one lot: the lowest other member's names it the winner
    at the price it offered. Each winner accepts what its own matching gives it, and its
    next bid sheet names the purchase as signed: after every delivery no contract is held
    twice among the honest (two unconfirmed purchases of one award are one holding), and
    once the session is over nobody holds one unconfirmed and no contract is held twice;
    money is conserved, every honest member caught the seller, nobody honest was."""
    from replanner_uav.adversary import sells_twice
    voided = 0
    for n, pois, seed in CASES:
        bus = ScriptedBus()
        agents = make_market(n, pois, [1] * pois, 60, seed, TOUR_ONLY, bus)
        liar = agents[seed % n]
        bus.forger = (liar.uav, sells_twice(liar, agents))
        for agent in agents:
            agent.begin(0, range(n), 0.0, [1] * pois)
        honest = [a for a in agents if a is not liar]
        while bus.inflight:
            bus.deliver(0)
            assert double_holdings(honest) == [], (n, pois, seed)
            assert money_problems(agents, TOUR_ONLY.capital, {liar.uav}) == [], \
                (n, pois, seed)
        held = [c for a in honest for c in {*a.wallet.contracts, *a.trust}]
        assert len(held) == len(set(held)), (n, pois, seed)
        assert not any(a.wallet.unconfirmed for a in honest if not a.active), (n, pois, seed)
        assert honest_convicted(honest, {liar.uav}) == []
        if any(a.rounds.purchases.voided for a in honest):
            voided += 1
            assert all(liar.uav in a.breaches for a in honest), (n, pois, seed)
    # The lie bites where the lowest member bid for a lot the liar awards another: both
    # winners then accepted, and the sheets voided what they bought.
    assert voided >= len(CASES) // 4, voided


def _three_with_a_seller():
    """Three members: a buyer, a seller holding a contract, and another."""
    agents = make_market(3, 2, [1, 1], 60, 0, TOUR_ONLY)
    seller = next(a for a in agents if a.wallet.contracts)
    buyer, other = (a for a in agents if a is not seller)
    return buyer, seller, other


@pytest.mark.parametrize('noted', [True, False])
def test_a_purchase_is_confirmed_by_the_next_sheets_and_voided_by_another_version(noted):
    """The third step of a trade, directly: a winner's purchase is unconfirmed until the
    next round's sheets; a sheet naming another version of that award (signed by the
    seller) voids it: the contract goes and the price comes back. It does so whether or
    not the buyer still holds the seller's award among the slots it keeps (``noted``: a
    flood of a liar's slots may have pushed it out); holding both convicts the seller."""
    from replanner_msgs_py.messages import Award, Bids
    buyer, seller, other = _three_with_a_seller()
    contract = next(iter(seller.wallet.contracts))
    poi = seller.contract_pois[contract]
    capital = buyer.wallet.capital
    mine = Award(f'0:{3 + seller.uav}', seller.uav, contract, buyer.uav, 1.5)
    theirs = replace(mine, winner=other.uav, price=2.0)
    purchases = buyer.rounds.purchases

    def sheet(*bought):
        return Bids(f'0:{3 + other.uav}', other.uav, (), bought=bought)

    def buy():
        if noted:
            buyer.rounds.judge.note(mine)       # heard from the seller
        text = buyer.rounds.judge.text_of(mine)
        buyer.wallet.buy(mine, poi, None, bid=True, wire=text)
        assert purchases.named() == (text,) and contract in buyer.wallet.contracts
    buy()
    purchases.sheets_in({other.uav: sheet()})
    purchases.confirm({other.uav: sheet()})
    assert buyer.wallet.unconfirmed == {} and contract in buyer.wallet.contracts
    assert buyer.wallet.capital == capital - 1.5 and not purchases.voided
    buyer.wallet.contracts.pop(contract)
    buyer.wallet.capital = capital
    buy()
    purchases.sheets_in({other.uav: sheet(other.rounds.judge.text_of(theirs))})
    purchases.confirm({})
    assert contract not in buyer.wallet.contracts and buyer.wallet.capital == capital
    assert buyer.wallet.unconfirmed == {} and purchases.voided == {contract}
    assert (seller.uav in buyer.breaches) == noted


def test_a_sheet_naming_a_purchase_that_is_not_its_senders_voids_nothing():
    """A member cannot void another's purchase by naming an award to someone else, or a
    text that does not decode: both are dropped and counted, and the purchase stands."""
    from replanner_msgs_py.messages import Award, Bids
    buyer, seller, other = _three_with_a_seller()
    contract = next(iter(seller.wallet.contracts))
    mine = Award(f'0:{3 + seller.uav}', seller.uav, contract, buyer.uav, 1.5)
    buyer.wallet.buy(mine, seller.contract_pois[contract], None, bid=True)
    forged = other.rounds.judge.text_of(replace(mine, price=0.5))    # names the buyer
    sheet = Bids(f'0:{3 + other.uav}', other.uav, (), bought=(forged, 'not a message'))
    buyer.rounds.purchases.sheets_in({other.uav: sheet})
    assert contract in buyer.wallet.contracts and not buyer.rounds.purchases.voided
    assert buyer.dropped['purchase named in a bid sheet that is not its sender\'s'] == 1
    assert buyer.dropped['purchase named in a bid sheet message that does not decode or '
                         'verify'] == 1


def nothing_lost_for_the_honest(honest, pois, certain=True):
    """Every contract not the liar's is held once by the honest members, and every ledger
    names its holder; it is the only one a ledger names (with ``certain``: what the liar
    signed leaves none open), unless the world left the liar out mid-trade (a seller whose
    winner is lost may have taken the contract back before it heard the answer: the ledger
    keeps both possible). Money moves only between honest
    members once the liar is out, and the session's rounds are within the bound a stage's
    trades imply, whatever the liar."""
    held = [(c, a.uav) for a in honest for c in {*a.wallet.contracts, *a.trust, *a.escrow}]
    holder = dict(held)
    assert len(holder) == len(held)
    assert all(holder[c] in a.ledger.holders[c] for a in honest for c in holder)
    if certain and all(a.session.view == 0 for a in honest):
        assert all(len(a.ledger.holders[c]) == 1 for a in honest for c in holder)
    assert not any(a.escrow for a in honest)
    assert all(a.wallet.capital >= 0 for a in honest)
    trades = sum(a.trades + a.placements for a in honest)
    contracts = pois
    rounds = max(a.rounds.played for a in honest)
    assert rounds <= 2 * (trades + 1) * (contracts + 1), (rounds, trades)


@pytest.mark.parametrize('behaviour', sorted(BEHAVIOURS))
def test_every_honest_member_catches_the_liar_and_loses_nothing(behaviour):
    caught = 0
    for n, pois, seed in CASES:
        config = LIE_CONFIGS.get(behaviour, TOUR_ONLY)
        agents, liar, honest = run_with_liar(behaviour, n, pois, seed, config)
        assert not any(a.active for a in honest), [a.progress for a in honest]
        verdicts = {a.uav: a.breaches.get(liar.uav) for a in honest}
        # No honest member is ever convicted; the liar is caught by all or, if its lie never
        # showed (it had nothing to lie about), by none.
        assert all(set(a.breaches) <= {liar.uav} for a in honest), verdicts
        found = {b.offence for b in verdicts.values() if b is not None}
        if found:
            caught += 1
            assert all(b is not None for b in verdicts.values()), verdicts
            assert found == {offence(behaviour)}
            evidence = {b.evidence for b in verdicts.values()}
            assert len(evidence) == 1 and all(m.sender == liar.uav or m.sender in verdicts
                                              for m in next(iter(evidence)))
        nothing_lost_for_the_honest(honest, pois)
    if behaviour in NOT_CAUGHT | ESCAPES:
        return
    assert caught >= len(CASES) // 2, caught


@pytest.mark.parametrize('lie', [SWAPS_TWICE, TWICE, SPLITS_A_TRADE])
def test_a_contract_a_liar_gives_twice_in_one_round_stays_with_one_holder(lie):
    """Found by an independent tester (2026-12-22, seeds 1, 3 and 8 of 3 UAVs and 4 POIs,
    capital 3.14): a liar offers one contract of its own as a swap to two sellers of a
    round and signs each an acceptance (the seller alone, or everyone), so both honest
    sellers took it; or (found since) it signs a seller alone an acceptance of a swap and
    sells the contract it gave to another member in the same round. A swap taken is shown
    in its seller's bid sheets while it holds the contract (``Bids.received``); at the next
    sheets, a seller whose winner signed another acceptance of the round voids its swap, a
    buyer whose seller signed one voids its purchase, and every member catches a winner
    that signed two. After every delivery no contract is held twice among the honest; the
    liar is caught by every honest member or by none (once the relays of the last round
    are in), and the honest lose nothing (the ledgers keep open what the liar's answers
    leave open)."""
    voids = caught = 0
    for (n, pois, seed), config in [((3, 4, s), SWAPPING) for s in range(10)] + \
            [(case, config) for case in CASES for config in (SWAPPING, PRICED)]:
        agents, liar, honest = run_with_liar(lie, n, pois, seed, config)
        assert not any(a.active for a in honest), [a.progress for a in honest]
        while liar.bus.inflight:        # the relays of the last round
            liar.bus.deliver(0)
        assert all(set(a.breaches) <= {liar.uav} for a in honest)
        found = [a.breaches.get(liar.uav) for a in honest]
        assert all(found) or not any(found), found
        caught += all(found)
        voids += sum(e.endswith(' is void') for a in honest for _, e in a.events)
        nothing_lost_for_the_honest(honest, pois, certain=False)
    assert voids >= 5 and caught >= 10, (voids, caught)


@pytest.mark.parametrize('lie', [SWAPS_TWICE, TWICE, WITHHOLDS], ids=['two swaps', 'twice', 'withholds'])
def test_a_liar_whose_state_parted_from_the_others_does_not_stall_them(lie):
    """Found by an independent tester (2026-12-22, 3 UAVs, 4 POIs, seed 3, liar UAV 2): a
    liar that signs its answers two ways matches later rounds otherwise than the honest
    members (its own state goes by what it did, theirs by what it signed), ended its
    session on announcements they heard otherwise, and never sent the sheet they waited
    for; or, lying on purpose, it withholds its sheets. 40 of 4,788 such runs stalled with
    some honest member not having caught it, so the world never left it out. Now a member
    whose session is over passes its last round with an empty sheet when nudged for one,
    and a member compares each sheet's digests as it comes (not once every sheet is in):
    every honest member catches the liar from the relays alone, and the session ends with
    nothing but catching to put the liar out. Every liar position, both configs."""
    stalled = []
    for n, pois, seed in [(3, 4, s) for s in range(6)] + [(3, 6, s) for s in range(2)]:
        for config in (SWAPPING, PRICED):
            for uav in range(n):
                agents, liar, honest = run_with_liar(lie, n, pois, seed, config, liar=uav,
                                                     limit=5_000)
                if any(a.active for a in honest):
                    stalled.append((n, pois, seed, uav, [sorted(a.breaches) for a in honest]))
                assert all(set(a.breaches) <= {liar.uav} for a in honest)
                nothing_lost_for_the_honest(honest, pois, certain=False)
    assert stalled == []


def test_a_liar_one_member_alone_caught_is_caught_by_every_member():
    """Found by an independent tester (2026-12-22): a liar signs its seller alone an
    acceptance of an award it refuses, then withholds its announcements. The seller
    catches it at once, but its evidence reached the others only through the next round's
    bid sheets, which wait for the liar's announcement: 14 of 84 such runs stalled. A
    member now relays what the caught member signed of the evidence as it convicts, so
    the others hold both versions and catch it too."""
    stalled = []
    for n, pois, seed in [(n, p, s) for n in (3, 4) for p in (4, 6) for s in range(3)]:
        for config in (SWAPPING, PRICED):
            for uav in range(n):
                agents, liar, honest = run_with_liar(WITHHOLDS_ANNOUNCEMENTS, n, pois, seed,
                                                     config, liar=uav, limit=5_000)
                found = [liar.uav in a.breaches for a in honest]
                if any(a.active for a in honest) or any(found) and not all(found):
                    stalled.append((n, pois, seed, uav, found))
                assert all(set(a.breaches) <= {liar.uav} for a in honest)
    assert stalled == []


@pytest.mark.parametrize('lie', [SWAPS_TWICE, WITHHOLDS], ids=['two swaps', 'withholds'])
def test_a_swap_voided_after_its_contract_was_announced_still_shows_why(lie):
    """Found by an independent tester (2026-12-22, 4 UAVs, 6 POIs, seed 1, liar UAV 0,
    copies delivered at random): an honest member announced a contract it had taken in
    the liar's swap, then voided that swap (the liar gave the contract twice) before it
    sent its sheet, which then showed nothing for the lot: a member whose record differed
    convicted it of offering what it does not hold. A void keeps the proof of how the
    member came by the contract, as a voided purchase does, so its sheet shows why it
    offered it."""
    import random
    agents, liar, honest = run_with_liar(lie, 4, 6, 1, PRICED, liar=0, order=random.Random(7))
    assert honest_convicted(honest, {liar.uav}) == []
    assert not any(a.active for a in honest)


@pytest.mark.parametrize('n, pois, seed, uav', [(6, 6, 0, 2), (6, 6, 3, 0), (6, 10, 1, 2)])
def test_a_contract_a_void_gave_back_is_not_given_again_by_the_liar(n, pois, seed, uav):
    """Found by an independent tester (2026-12-22, in-order delivery, 3 of 176 runs of 5
    and 6 UAVs, all of 6): the liar sold contract c to an honest buyer for a swap of d,
    and gave c in a swap of the same round too, so the buyer voided its purchase and has
    d back; the record keeps d open (the liar may hold it). Rounds later the liar gives d
    in a swap to an honest seller while the buyer sells d to another member: two honest
    members held d. A member now gives or takes in a trade of its choice only contracts
    the round's record gives their giver alone: it bids for no lot whose holding is open,
    offers none such in a swap, and takes no swap of one. The run checks after every
    delivery that no contract is held twice among the honest members."""
    agents, liar, honest = run_with_liar(TWICE, n, pois, seed, SWAPPING, liar=uav)
    assert not any(a.active for a in honest)
    assert sum(a.dropped[OPEN_SWAP] for a in honest) > 0     # the liar's swap, not taken


def test_an_honest_bid_of_all_its_capital_is_one_it_can_pay():
    """Prices travel rounded to 6 decimals. A bidder capped at a capital such as
    635.5384779999999 used to offer 635.538478, then refuse the award it won (it could not
    pay) and, with a public ledger, be convicted of refusing a win: a 3-UAV evaluation
    map stalled so. Its offer now never exceeds its capital."""
    agent = make_market(2, 2, [1, 1], 60, 0, TOUR_ONLY)[0]
    for capital in (635.5384779999999, 0.1 + 0.2, 1e-7, 4000.0):
        agent.holdings.capital = capital
        price = agent.rounds.bidder._affordable(10_000.0)
        assert price <= capital and capital - price < 2e-6 and round(price, 6) == price


def test_a_mission_lists_the_member_caught_with_the_evidence(small_scenario, small_tables,
                                                             monkeypatch):
    """Flown in-process with the world: one UAV refuses every award it wins. The others
    catch it, tell the world in their heartbeats, and the result lists it, who reported
    it, and the signed messages the world heard that show it; the mission still ends."""
    from conftest import small_settings
    from replanner_uav.market.handshake import Handshake
    from replanner_uav.mission import fly
    liar = 0
    answer = Handshake.answer

    def refuse(self, m, offer_and_quote, matched, can_serve, matching='', wire='', sold=''):
        if self.terms.uav == liar:
            return answer(self, m, offer_and_quote, matched, lambda poi: False, matching, wire)
        return answer(self, m, offer_and_quote, matched, can_serve, matching, wire)
    monkeypatch.setattr(Handshake, 'answer', refuse)
    result = fly(small_scenario, small_tables['economic'], 'economic', small_settings())
    excluded = result['market_excluded']
    assert [e['uav'] for e in excluded] == [liar], excluded
    entry = excluded[0]
    assert entry['offence'] == 'refused an award it won'
    assert entry['reported_by'] == [u for u in range(small_scenario.n_uavs) if u != liar]
    kinds = {(m['type'], m.get('winner')) for m in entry['evidence']}
    assert ('award', liar) in kinds and ('ack', liar) in kinds, kinds
    # Every other UAV caught it: the world counted it lost, its contracts were re-placed,
    # and the mission ended with every POI served and no audit breach.
    assert result['market_breaches'] == [] and result['unserved'] == []
    assert result['gc'] == 100.0


def test_one_members_word_excludes_nobody(small_scenario, small_tables, monkeypatch):
    """A liar's heartbeat accuses an honest UAV, at once as a UAV tells a catch: the
    result lists the accusation with its one reporter, and the world takes nobody out for
    it (it needs every other UAV's word), so the mission is flown as without it."""
    from conftest import small_settings
    from replanner_msgs_py.messages import Caught
    from replanner_uav.agent import UavAgent
    from replanner_uav.mission import fly
    from replanner_uav.uav import UavBrain
    honest = fly(small_scenario, small_tables['economic'], 'economic', small_settings())
    heartbeat, tell = UavBrain.heartbeat, UavAgent._tell_caught

    def accuse(self, step, trading):
        beat = heartbeat(self, step, trading)
        if self.uav != 0:
            return beat
        return replace(beat, caught=(Caught(1, 'offered a contract it does not hold', '0:1'),))

    def tell_at_once(self, now):
        if self.uav == 0 and self.flying and not self.told_caught:
            self.told_caught = 1
            self.heartbeat(now)
        tell(self, now)
    monkeypatch.setattr(UavBrain, 'heartbeat', accuse)
    monkeypatch.setattr(UavAgent, '_tell_caught', tell_at_once)
    result = fly(small_scenario, small_tables['economic'], 'economic', small_settings())
    assert [(e['uav'], e['reported_by']) for e in result['market_excluded']] == [(1, [0])]
    assert {k: v for k, v in result.items() if k != 'market_excluded'} == \
        {k: v for k, v in honest.items() if k != 'market_excluded'}


def test_a_relayed_pair_signed_by_the_liar_convicts_it_and_a_forged_one_nobody(tmp_path):
    """Over a signed swarm a relay carries the wire texts as their senders signed them:
    UAV 0 holds UAV 2's announcement as it heard it; a relay by UAV 1 of another version
    signed by UAV 2 convicts UAV 2 of signing two, with both as the evidence. A version
    that UAV 1 signed itself in UAV 2's name is dropped and counted, and convicts
    nobody: no member can frame another."""
    from replanner_msgs_py.auth import Roster, Signer, make_keys
    from replanner_msgs_py.messages import Announce, Envelope, Evidence, Lot, decode, encode
    roster = Roster.load(make_keys(tmp_path, 3, 'relay'))
    sign = {u: Signer.load(tmp_path / f'uav_{u}.key').sign for u in range(3)}
    agents = make_market(3, 2, [1, 1], 60, 0)
    member = agents[0]
    member.verify = roster.verify
    member.begin(0, range(3), 0.0, [1, 1])
    heard = Announce('0:2', 0, 2, 2, (Lot(1, 1, 10.0, 5.0, 1.0),))
    other = replace(heard, lots=())
    text = encode(Envelope(1, 1, heard), sign[2])
    member.on_message(decode(text, roster.verify).message, 0.0, text)
    framed = encode(Envelope(1, 2, other), sign[1])
    member.on_message(Evidence('0:1', 1, (framed,)), 0.0)
    assert member.dropped['relayed message that does not decode or verify'] == 1
    assert member.breaches == {}
    signed = encode(Envelope(1, 2, other), sign[2])
    member.on_message(Evidence('0:1', 1, (signed,)), 0.0)
    breach = member.breaches[2]
    assert breach.offence == EQUIVOCATES and set(breach.evidence) == {heard, other}
    # It relays both, as UAV 2 signed them, so that every member can tell.
    relays = [m for m in member.bus.queue if isinstance(m, Evidence)]
    assert relays and {text, signed} <= set(relays[-1].messages)


def test_a_trade_nobody_could_make_moves_nothing_in_the_ledger():
    """Found by an independent tester: a liar that signed an award of another member's
    contract to itself, and its own acceptance, made every ledger give it the contract
    (and then convict the true holder for offering it); one that signed one award again
    with another gain made the ledger charge the winner once per version."""
    from replanner_msgs_py.messages import Ack, Award
    from replanner_uav.market.ledger import Ledger
    ledger = Ledger(3, [0, 1, 2], 1000.0)
    ledger.deal({0: {0: 0}, 1: {1: 1}, 2: {2: 2}})
    ledger.hear(Award('9:0', 0, 2, 0, 0.0))
    ledger.hear(Ack('9:0', 0, 0, 2, 0.0, True))
    assert ledger.holders[2] == {2} and ledger.may_hold(2, 2)
    ledger.hear(Award('0:0', 0, 0, 1, 100.0, gain=1.0))
    ledger.hear(Ack('0:0', 1, 0, 0, 100.0, True))
    for gain in range(2, 12):
        ledger.hear(Award('0:0', 0, 0, 1, 100.0, gain=float(gain)))
    assert ledger.capital[1] == 900.0 and ledger.holders[0] == {1}


def test_a_flood_of_auctions_to_come_does_not_hide_two_versions():
    """Found by an independent tester: a liar that first sent each member a flood of bid
    sheets for sessions to come filled the slots a member keeps, and then signed two
    versions of its announcements unseen. Each member's slots are its own share, and a
    flood's farthest give way to nearer ones."""
    from replanner_msgs_py.messages import Bids, auction_id
    from replanner_uav.market.conduct import MAX_HEARD
    n, pois, seed = 3, 4, 1
    bus = ScriptedBus()
    agents = make_market(n, pois, [1] * pois, 60, seed, TOUR_ONLY, bus)
    liar = agents[seed % n]
    bus.forger = (liar.uav, LIES[EQUIVOCATES](liar, agents))
    for agent in agents:
        agent.begin(0, range(n), 0.0, [1] * pois)
    honest = [a for a in agents if a is not liar]
    for agent in honest:
        for k in range(MAX_HEARD // n + 100):
            agent.on_message(Bids(auction_id(10**6 + k, liar.uav), liar.uav, (), 0), 0.0)
    while bus.inflight and not all(liar.uav in a.breaches for a in honest):
        bus.deliver(0)
    assert all(getattr(a.breaches.get(liar.uav), 'offence', None) == EQUIVOCATES
               for a in honest), [a.breaches for a in honest]
    assert all(len(a.rounds.judge.heard) <= MAX_HEARD for a in honest)


def test_a_signed_message_of_another_mission_relayed_convicts_nobody(tmp_path):
    """Found by an independent tester: a liar that relayed an honest member's signed
    announcement of an earlier mission (the same keys, the same auction id, other lots)
    had it convicted of signing two versions. A relayed text of another mission's epoch is
    dropped and counted."""
    from replanner_msgs_py.auth import Roster, Signer, make_keys
    from replanner_msgs_py.messages import Announce, Envelope, Evidence, Lot, decode, encode
    roster = Roster.load(make_keys(tmp_path, 3, 'epochs'))
    sign = {u: Signer.load(tmp_path / f'uav_{u}.key').sign for u in range(3)}
    member = make_market(3, 2, [1, 1], 60, 0)[0]
    member.verify, member.epoch = roster.verify, 1
    member.begin(0, range(3), 0.0, [1, 1])
    now = Announce('0:2', 0, 2, 2, (Lot(1, 1, 10.0, 5.0, 1.0),))
    text = encode(Envelope(1, 5, now), sign[2])
    member.on_message(decode(text, roster.verify).message, 0.0, text)
    old = encode(Envelope(0, 5, replace(now, lots=())), sign[2])
    member.on_message(Evidence('0:1', 1, (old,)), 0.0)
    assert member.breaches == {}
    assert member.dropped['relayed message of another mission'] == 1


def test_two_answers_to_one_award_leave_no_contract_held_twice():
    """Found by an independent tester: a winner that signs a refusal for the seller and an
    acceptance for the others left the seller taking the contract back while the others'
    ledgers gave it to the liar, which then sold it to an honest member: a contract held
    twice. Each sheet now names the answers its sender heard of the last round, so the
    members relay them and hold both versions before the next awards (the ledger then
    keeps both parties possible holders). After every delivery no contract is held twice
    among the honest; nobody honest is convicted, money is conserved, the liar is caught
    (for refusing a win, or for the two answers), and every session ends."""
    from replanner_msgs_py.messages import Ack

    def answers_twice(liar, agents):
        def lie(m, receiver):
            if isinstance(m, Ack) and m.accepted and receiver == m.auctioneer:
                return replace(m, accepted=False)
            return m
        return lie
    caught = 0
    for n, pois, seed in CASES:
        agents, liar, honest = run_with_liar('answers twice', n, pois, seed, TOUR_ONLY,
                                             lies={'answers twice': answers_twice})
        assert not any(a.active for a in honest), (n, pois, seed)
        assert honest_convicted(honest, {liar.uav}) == []
        assert money_problems(agents, TOUR_ONLY.capital) == []
        caught += any(liar.uav in a.breaches for a in honest)
    assert caught >= len(CASES) // 2, caught


def test_a_relayed_message_gets_the_checks_any_message_gets():
    """A relay is no way round the checks on the way in: a relayed award of a contract
    that does not exist, or from a sender that is not a UAV, is dropped and counted, and
    changes neither the ledger nor anyone's record (without the checks the ledger raised
    on it)."""
    from replanner_msgs_py.messages import Ack, Award, Envelope, Evidence, encode
    member = make_market(3, 2, [1, 1], 60, 0)[0]
    member.begin(0, range(3), 0.0, [1, 1])
    before = member.ledger.digest()
    texts = tuple(encode(Envelope(0, 1, m)) for m in (
        Award('0:2', 2, 99, 1, 1.0), Ack('0:2', 1, 2, 99, 1.0, True),
        Award('0:7', 7, 0, 1, 1.0)))
    member.on_message(Evidence('0:1', 1, texts), 0.0)
    assert member.dropped['relayed award that contradicts the auction'] == 1
    assert member.dropped['relayed sender that is not a UAV'] == 1
    assert member.ledger.digest() == before and member.breaches == {}


def test_an_award_its_winner_both_accepted_and_refused_leaves_both_parties_possible():
    """A winner's two answers to one award (a refusal for the seller, an acceptance for
    the others): the seller may have taken the contract back or not, so the ledger keeps
    both as possible holders and forgets both capitals (it never accuses on what it
    cannot tell)."""
    from replanner_msgs_py.messages import Ack, Award
    from replanner_uav.market.ledger import Ledger
    ledger = Ledger(3, [0, 1, 2], 1000.0)
    ledger.deal({0: {0: 0}, 1: {1: 1}, 2: {2: 2}})
    ledger.hear(Award('0:0', 0, 0, 1, 100.0))
    ledger.hear(Ack('0:0', 1, 0, 0, 100.0, True))
    assert ledger.holders[0] == {1}
    ledger.hear(Ack('0:0', 1, 0, 0, 100.0, False))
    assert ledger.holders[0] == {0, 1} and ledger.may_hold(0, 0)
    assert ledger.capital[0] is None and ledger.capital[1] is None


def test_a_winner_that_caught_the_seller_since_it_bid_refuses_it_and_nobody_convicts_it():
    """Members catch a liar at their own times (a relay reaches each when it does). A
    winner that caught the seller after it bid refuses its award, naming why; a member
    that has not caught the seller does not count that as refusing a win."""
    from replanner_uav.market.conduct import CAUGHT_SELLER
    from replanner_uav.market.ledger import Breach
    checked = 0
    for n, pois, seed in CASES:
        bus = ScriptedBus()
        agents = make_market(n, pois, [1] * pois, 60, seed, TOUR_ONLY, bus)
        winner = agents[1]
        sheets_in = winner.rounds.judge.digests.sheets_in

        def catch_every_seller(s, r, sheets_in=sheets_in, judge=winner.rounds.judge):
            sheets_in(s, r)         # as if relays showed every other seller lying
            for u in r.announces:
                if u != judge.terms.uav:
                    judge.caught.setdefault(u, Breach(u, 'test', r.announces[u].auction, ()))
        winner.rounds.judge.digests.sheets_in = catch_every_seller
        for agent in agents:
            agent.begin(0, range(n), 0.0, [1] * pois)
        while bus.inflight:
            bus.deliver(0)
        refusals = [m for m in bus.history if getattr(m, 'winner', None) == 1
                    and getattr(m, 'matching', None) == CAUGHT_SELLER]
        checked += bool(refusals)
        assert all(not a.breaches for a in agents if a is not winner), (n, pois, seed)
        assert all(not m.accepted for m in refusals)
    assert checked >= 3, checked


def test_the_world_leaves_out_a_member_every_other_caught_for_whatever_breach(
        small_scenario):
    """Members may catch one liar for different breaches in different rounds: the world
    counts the reporters of the member, not of one breach. Two UAVs' words against the
    third put it out; one UAV's word puts out nobody."""
    from replanner_msgs_py.messages import Caught, Envelope, Heartbeat
    from replanner_world.controller import WorldController, WorldParams
    from conftest import small_settings
    settings = small_settings()
    world = WorldController(small_scenario, settings.reward, settings.learning.gamma,
                            WorldParams(planner='economic'))
    for uav in range(small_scenario.n_uavs):       # every UAV there before the start
        world.receive(Envelope(world.epoch, 0, Heartbeat(uav, -1, (), 1000.0, False)), 0.0)
    world.start(0.0)

    def beat(uav, seq, offence, auction):
        return Envelope(world.epoch, seq, Heartbeat(uav, 0, (), 1000.0, True,
                                                    (Caught(0, offence, auction),)))
    world.receive(beat(1, 1, 'offered more money than it has', '0:3'), 0.1)
    assert world.alive[0] and not world.banned
    world.receive(beat(2, 1, 'refused an award it won', '0:6'), 0.2)
    assert not world.alive[0] and world.banned == {0}


def test_a_member_whose_session_is_over_passes_a_round_naming_its_unconfirmed_purchase():
    """A member whose session is over passes a later round a peer nudges it about with an
    empty sheet: it names its unconfirmed purchase like any sheet, or the peer's sheets
    would confirm the peer's own purchase of another version of that award."""
    from replanner_msgs_py.messages import Award, Bids, Nudge, auction_id
    bus = ScriptedBus()
    agents = make_market(3, 2, [1, 1], 60, 0, TOUR_ONLY, bus)
    for agent in agents:
        agent.begin(0, range(3), 0.0, [1, 1])
    bus.flush()
    member, peer = agents[0], agents[1]
    assert not member.active
    seller = next(a for a in agents if a.wallet.contracts and a is not member)
    contract = next(iter(seller.wallet.contracts))
    award = Award(auction_id(0, 3 + seller.uav), seller.uav, contract, member.uav, 1.0)
    member.rounds.judge.note(award)
    member.wallet.buy(award, seller.contract_pois[contract], None, bid=True,
                      wire=member.rounds.judge.text_of(award))
    later = member.session.round.index + 5
    member.on_message(Nudge(auction_id(0, later * 3 + member.uav), peer.uav, member.uav, 0,
                            'bids', ''), 100.0)
    passed = [m for _, m in bus.inflight if isinstance(m, Bids) and m.bidder == member.uav]
    assert passed and all(m.bought == (member.rounds.judge.text_of(award),) for m in passed)


def test_the_ledger_accuses_neither_winner_of_a_lot_awarded_twice():
    """A seller signed two awards of one lot to two winners, and both accepted: each may
    have voided its purchase since (taking its money back), so the ledger forgets both
    winners' money and keeps every party, or nobody, as the lot's possible holder; a
    voided winner that bids all its capital again, or offers what it kept, is caught of
    nothing, and the caller of a roll call may adopt the lot."""
    from replanner_msgs_py.messages import Ack, Award
    from replanner_uav.market.ledger import NOBODY, Ledger
    ledger = Ledger(3, [0, 1, 2], 100.0)
    ledger.deal({0: {0: 0}, 1: {1: 1}, 2: {2: 2}})
    for winner, price in ((1, 60.0), (2, 50.0)):
        ledger.hear(Award('0:0', 0, 0, winner, price))
        ledger.hear(Ack('0:0', winner, 0, 0, price, True))
    assert ledger.can_pay(1, 100.0) and ledger.can_pay(2, 100.0)
    assert {0, 1, 2, NOBODY} <= ledger.holders[0]
    assert ledger.may_hold(1, 1) and ledger.may_hold(2, 2)


def test_a_swap_of_a_voided_purchase_is_refused_naming_why():
    """A member offered a swap of a contract it had bought, then voided that purchase at
    the round's sheets (its seller had signed two awards): it cannot honour the swap, and
    its refusal names why (``voided``), so that no member that has not seen the void yet
    counts it as refusing a win."""
    from replanner_msgs_py.messages import Ack, Award
    from replanner_uav.market.purchases import VOIDED
    bus = ScriptedBus()
    agents = make_market(3, 3, [1, 1, 1], 60, 0, TOUR_ONLY, bus)
    for agent in agents:
        agent.begin(0, range(3), 0.0, [1, 1, 1])
    buyer = agents[0]
    seller = next(a for a in agents if a.wallet.contracts and a is not buyer)
    contract = next(iter(seller.wallet.contracts))
    voided = next(c for c in range(3) if c != contract)
    buyer.rounds.purchases.voided.add(voided)
    swap = Award(buyer.rounds.auction(1, seller.uav), seller.uav, contract, buyer.uav, 0.0,
                 voided)
    buyer.rounds._answer(swap, matched=True)
    acks = [m for _, m in bus.inflight if isinstance(m, Ack) and m.winner == buyer.uav]
    assert acks and all(not a.accepted and a.matching == VOIDED for a in acks)


def test_a_voided_swap_gives_the_buyer_its_own_contract_back():
    """Voiding a swap undoes it whole: the contract bought goes, the one handed over in
    exchange comes back into the buyer's contracts and tour."""
    from replanner_msgs_py.messages import Award
    agents = make_market(2, 2, [1, 1], 60, 0, TOUR_ONLY)
    buyer = next(a for a in agents if a.wallet.contracts)
    seller = next(a for a in agents if a is not buyer)
    own = next(iter(buyer.wallet.contracts))
    bought = next(c for c in range(2) if c != own)
    swap = Award('0:1', seller.uav, bought, buyer.uav, 0.0, own)
    buyer.wallet.buy(swap, buyer.contract_pois[bought], None, bid=False)
    assert own not in buyer.wallet.contracts and bought in buyer.wallet.contracts
    buyer.wallet.void('0:1', buyer.contract_pois[own])
    assert buyer.wallet.contracts == {own: buyer.contract_pois[own]}
    assert set(buyer.valuer.tour.order) == {buyer.contract_pois[own]}


def test_two_versions_of_an_award_to_the_same_winner_leave_its_purchase_standing():
    """Found by an independent tester: a liar that relays another version of its award
    naming the same winner (another gain) or nobody made the buyer void its purchase,
    while every other ledger still gave it the contract and charged it, and the buyer's
    next honest bid got it convicted. Such versions leave the buyer the only one that
    could have bought the lot (it answers an auction once): the seller is caught, the
    purchase stands and is confirmed."""
    from replanner_msgs_py.messages import Award, Bids
    buyer, seller, other = _three_with_a_seller()
    contract = next(iter(seller.wallet.contracts))
    mine = Award(f'0:{3 + seller.uav}', seller.uav, contract, buyer.uav, 1.5, gain=1.0)
    judge = buyer.rounds.judge
    judge.note(mine)
    buyer.wallet.buy(mine, seller.contract_pois[contract], None, bid=True,
                     wire=judge.text_of(mine))
    for version in (replace(mine, gain=2.0), replace(mine, winner=None)):
        judge.note(version)
        buyer.rounds.purchases.proven()
    assert seller.uav in buyer.breaches and not buyer.rounds.purchases.voided
    sheets = {other.uav: Bids(f'0:{3 + other.uav}', other.uav, ())}
    buyer.rounds.purchases.sheets_in(sheets)
    buyer.rounds.purchases.confirm(sheets)
    assert contract in buyer.wallet.contracts and buyer.wallet.unconfirmed == {}


def test_a_replayed_trade_of_an_older_session_moves_nothing_in_the_ledger():
    """Found by an independent tester: a liar relayed, sessions later, the genuine signed
    award and acceptance of an old trade; every ledger entered it again (charging the
    winner twice, handing back a contract that had moved on) and convicted honest
    members on it. The ledger takes in only the sessions it keeps."""
    from replanner_msgs_py.messages import Ack, Award
    from replanner_uav.market.ledger import Ledger
    ledger = Ledger(3, [0, 1, 2], 100.0)
    ledger.deal({0: {0: 0}, 1: {1: 1}, 2: {2: 2}})
    old = (Award('0:0', 0, 0, 1, 30.0), Ack('0:0', 1, 0, 0, 30.0, True))
    resold = (Award('20:1', 1, 0, 2, 40.0), Ack('20:1', 2, 1, 0, 40.0, True))
    for message in (*old, *resold):
        if message.auction.startswith('20:'):
            ledger.forget_before(20)
        ledger.hear(message)
    before = (dict(ledger.capital), dict(ledger.holders))
    ledger.forget_before(39)
    for message in old:
        ledger.hear(message)
    assert (ledger.capital, ledger.holders) == before
    assert ledger.holders[0] == {2} and ledger.capital[1] == 110.0


def test_many_versions_of_one_message_make_one_relay_each():
    """Found by an independent tester: every new version a liar signed for one slot made
    each honest member send its relay of the round again, grown by that version (400
    small messages from the liar became 43 MB of relays). Two versions are the proof:
    each member relays a slot's first two, once."""
    from replanner_msgs_py.messages import Announce, Evidence, Lot, auction_id
    bus = ScriptedBus()
    agents = make_market(3, 4, [1] * 4, 60, 0, TOUR_ONLY, bus)
    for agent in agents:
        agent.begin(0, range(3), 0.0, [1] * 4)
    liar, honest = agents[0], agents[1:]
    contract = next(iter(liar.wallet.contracts))
    poi = liar.contract_pois[contract]
    for k in range(50):
        version = Announce(auction_id(0, liar.uav), 0, liar.uav, liar.uav,
                           (Lot(contract, poi, 10.0, 5.0, float(k)),), view=0)
        for agent in honest:
            agent.on_message(version, 0.0)
    relays = [m for m in bus.history if isinstance(m, Evidence)]
    assert all(liar.uav in a.breaches for a in honest)
    assert len(relays) == len(honest) and all(len(m.messages) == 2 for m in relays)


def _made_up_record_liar(n, pois, seed, shows_old_trade):
    """A liar whose every sheet names a made-up record, which "holds" an honest member's
    contract too; ``shows_old_trade``: its sheets show an award of it to the liar (in a
    swarm that does not sign, as if from a trade long past)."""
    from replanner_msgs_py.messages import Award, Bids, Envelope, auction_id, encode
    from replanner_uav.adversary import settle
    bus = ScriptedBus()
    agents = make_market(n, pois, [1] * pois, 60, seed, TOUR_ONLY, bus)
    liar = agents[seed % n]
    honest = [a for a in agents if a is not liar]
    owner, theirs = next((a, c) for a in honest for c in sorted(a.wallet.contracts))
    liar.holdings._own(theirs, liar.contract_pois[theirs])
    if shows_old_trade:
        old = Award(auction_id(0, 450 * n + owner.uav), owner.uav, theirs, liar.uav, 1.0)
        liar.holdings.proofs[theirs] = (encode(Envelope(0, 0, old)),)
    bus.forger = (liar.uav, lambda m, r: replace(m, ledger='made up')
                  if isinstance(m, Bids) else m)
    for agent in agents:
        agent.begin(0, range(n), 0.0, [1] * pois)
    settle(agents, bus, stuck_on={liar.uav}, until=honest)
    assert double_holdings(honest) == [], (n, pois, seed)
    assert honest_convicted(honest, {liar.uav}) == []
    return liar, honest, bus


def test_a_liar_naming_a_made_up_record_is_caught_offering_what_it_does_not_hold():
    """Found by an independent tester: a liar whose every sheet names a made-up record
    kept each round from agreeing on the record, so nobody convicted it on the record.
    Where records differ, a member is still convicted for offering what the record does
    not give it, unless its sheet shows the signed trade it came by it in."""
    for n, pois, seed in CASES:
        liar, honest, _ = _made_up_record_liar(n, pois, seed, shows_old_trade=False)
        verdicts = [a.breaches.get(liar.uav) for a in honest]
        assert all(b is not None and b.offence == 'offered a contract it does not hold'
                   for b in verdicts), (n, pois, seed, verdicts)


def test_a_liar_showing_a_trade_its_record_has_moved_on_from_still_cannot_sell():
    """A shown trade only excuses: a liar that shows an old purchase of a contract the
    record has since given another is not convicted where records differ, but no winner
    accepts its award of it (it accepts only what the record it bid on lets the seller
    hold, and refuses the others naming why: nobody counts that a breach)."""
    from replanner_uav.market.conduct import NOT_THE_SELLERS
    refused = 0
    for n, pois, seed in CASES:
        liar, honest, bus = _made_up_record_liar(n, pois, seed, shows_old_trade=True)
        refused += any(getattr(m, 'matching', None) == NOT_THE_SELLERS
                       for m in bus.history if m.sender != liar.uav)
    assert refused, refused


def test_a_member_whose_purchase_a_record_missed_shows_it_and_is_not_convicted():
    """Records part when a member misses a trade (its award and answer reached the
    others only). Where they differ, the buyer's offers of what it bought are excused by
    the award its sheet shows, signed by its seller; without it the member that missed
    the trade would convict an honest buyer."""
    from replanner_msgs_py.messages import Ack, Announce, Award, auction_id
    from replanner_uav.adversary import settle
    offered = 0
    for n, pois, seed in CASES:
        bus = ScriptedBus()
        agents = make_market(n, pois, [1] * pois, 60, seed, TOUR_ONLY, bus)
        seller, buyer, missed = agents[0], agents[1], agents[2]
        contract = min(seller.wallet.contracts)
        poi = seller.contract_pois[contract]
        award = Award(auction_id(0, 450 * n + seller.uav), seller.uav, contract, buyer.uav,
                      0.0, gain=1.0)
        ack = Ack(award.auction, buyer.uav, seller.uav, contract, 0.0, True)
        if buyer.holdings.holds_poi(poi):
            continue
        seller.holdings.to_escrow(contract, False)
        seller.holdings.settle_sale(award, None)
        buyer.rounds.judge.note(award)
        buyer.holdings.buy(award, poi, None, bid=True, wire=buyer.rounds.judge.text_of(award))
        buyer.holdings.unconfirmed.clear()          # confirmed long ago
        for agent in agents:
            if agent is not missed:
                agent.ledger.hear(award)
                agent.ledger.hear(ack)
            agent.begin(0, range(n), 0.0, [1] * pois)
        settle(agents, bus)
        assert honest_convicted(agents, set()) == [], (n, pois, seed)
        offered += any(isinstance(m, Announce) and m.seller == buyer.uav and
                       any(lot.contract == contract for lot in m.lots) for m in bus.history)
    assert offered, offered


def test_what_a_sheet_shows_excuses_exactly_the_holdings_its_messages_give():
    """Where records differ, a member offering what the checker's record does not give it
    is excused only by a signed message of another member showing how it came by it or
    kept it: an award of it to the member not heard refused, an acceptance of a swap
    giving it, a refusal of the member's own award of it, or (a purchase it voided) two
    versions of a swap award naming two winners. Nothing else excuses."""
    from replanner_msgs_py.messages import Ack, Award, Bids
    from replanner_uav.market.conduct import shown_in
    from replanner_uav.market.rounds import Round
    checker, member, seller = make_market(3, 4, [1] * 4, 60, 0, TOUR_ONLY)
    judge = checker.rounds.judge

    def shows(contract, *messages):
        held = tuple(m if isinstance(m, str) else seller.rounds.judge._text(m, '')
                     for m in messages)
        r = Round(3, 0, frozenset(range(3)))
        r.sheets = {member.uav: Bids('0:10', member.uav, (), held=held)}
        return shown_in(judge, r)(member.uav, contract)
    bought = Award('0:2', seller.uav, 1, member.uav, 2.0)
    assert shows(1, bought) and not shows(2, bought) and not shows(1, 'not a message')
    assert not shows(1, replace(bought, winner=checker.uav))
    assert shows(3, Ack(f'0:{3 + member.uav}', seller.uav, member.uav, 0, 1.0, True, swap=3))
    assert not shows(3, Ack(f'0:{3 + member.uav}', seller.uav, member.uav, 0, 1.0, False, swap=3))
    assert shows(0, Ack(f'0:{3 + member.uav}', seller.uav, member.uav, 0, 1.0, False))
    assert not shows(0, Ack(f'0:{3 + member.uav}', seller.uav, member.uav, 0, 1.0, True))
    swap = Award('0:8', seller.uav, 2, member.uav, 0.0, 3)
    assert not shows(3, swap)
    assert shows(3, swap, replace(swap, winner=checker.uav))
    again = replace(swap, auction='0:14')
    assert not shows(3, again, replace(again, price=1.0))     # the same winner: not void
    refused = Award('0:11', seller.uav, 1, member.uav, 2.0)
    judge.note(Ack('0:11', member.uav, seller.uav, 1, 2.0, False))
    assert not shows(1, refused)


def test_a_message_of_a_session_forgotten_fills_no_slot():
    """A relayed or shown signed message of a session a member has forgotten is not kept:
    a liar passing on an honest member's many old messages would otherwise crowd that
    member's slots of the sessions kept out of the bound (``MAX_HEARD``), and with them
    the first versions a second would be caught by."""
    from replanner_msgs_py.messages import Announce, slot
    judge = make_market(3, 2, [1, 1], 60, 0)[0].rounds.judge
    judge.forget_before(5)
    judge.note(Announce('4:2', 4, 2, 2))
    assert judge.heard == {}
    now = Announce('5:2', 5, 2, 2)
    judge.note(now)
    assert slot(now) in judge.heard


def test_an_answer_heard_a_session_after_its_winner_was_lost_leaves_the_seller_possible():
    """A winner accepted, and was counted lost before its answer reached anyone: its
    seller took the contract back on the world's notice. The answer, heard only in the
    next session, must not give the contract to the dead winner alone (the seller, who
    holds it, would then be taken for a liar offering it): the seller may hold it, or
    nobody, and its money is unknown."""
    from replanner_msgs_py.messages import Ack, Award
    from replanner_uav.market.ledger import NOBODY, Ledger
    ledger = Ledger(3, [0, 1, 2], 100.0)
    ledger.deal({0: {0: 0}, 1: {1: 1}, 2: {2: 2}})
    ledger.hear(Award('0:0', 0, 0, 1, 30.0))
    ledger.lose([1])
    ledger.begin([0, 2], [0, 2], [1, 1, 1], None)
    ledger.hear(Ack('0:0', 1, 0, 0, 30.0, True))
    assert ledger.holders[0] == {0, NOBODY} and ledger.may_hold(0, 0)
    assert ledger.capital[0] is None and ledger.capital[2] == 100.0


@pytest.mark.parametrize('variant', ['', ', naming another matching'])
def test_an_acceptance_signed_for_the_seller_only_frames_nobody(variant):
    """Found by an independent tester: a winner that refuses an award the matching does
    not give it, but signs its seller an acceptance (the others get the refusal). The
    seller took the sale; as the winner of another trade of the round it then refused
    that purchase, naming the matching, and the others (who heard the refusal) convicted
    it (31 of these 144 small cases), and a swap's contract could end held by two honest
    members. Now a seller takes an acceptance naming its own matching
    of an award that matching does not give as a refusal, and a member that refuses a
    purchase because it sold names why (``sold``) and shows the acceptance, as signed.
    After every delivery no contract is held twice among the honest; nobody honest is
    convicted, money is conserved (what the liar signed it paid, it owes), every session
    ends, and an honest member catches the liar whenever it lied (refused an award)."""
    from replanner_msgs_py.messages import Ack
    lied = 0
    cases = [(n, pois, seed) for n in (3, 4) for pois in (4, 6, 8) for seed in range(12)]
    for config in (TOUR_ONLY, PRICED):
        for n, pois, seed in cases:
            agents, liar, honest = run_with_liar(ACCEPTS_FOR_THE_SELLER + variant, n, pois,
                                                 seed, config)
            assert not any(a.active for a in honest), (n, pois, seed)
            assert honest_convicted(honest, {liar.uav}) == [], (n, pois, seed)
            assert money_problems(agents, config.capital, {liar.uav}) == [], (n, pois, seed)
            refused = any(isinstance(m, Ack) and not m.accepted
                          for m in liar.journal.sent.values())
            assert refused == any(liar.uav in a.breaches for a in honest), (n, pois, seed)
            lied += refused
    assert lied >= len(cases) // 2, lied


@pytest.mark.parametrize('named', ['mine', 'another'])
def test_a_seller_takes_an_acceptance_its_own_matching_denies_as_a_refusal(named):
    """An honest winner accepts only what its matching gives it; an acceptance naming the
    seller's own matching of an award that matching does not give is a lie, and the seller
    takes the contract back (counted). One naming another matching it settles: an honest
    winner that matched the round otherwise took the contract."""
    from replanner_msgs_py.messages import Ack, Award
    from replanner_uav.market.rounds import Round
    agents = make_market(3, 3, [1, 1, 1], 60, 0, TOUR_ONLY)
    seller = next(a for a in agents if a.wallet.contracts)
    winner = next(a for a in agents if a is not seller)
    contract = min(seller.wallet.contracts)
    award = Award(f'0:{3 + seller.uav}', seller.uav, contract, winner.uav, 1.0)
    seller.handshake.award(award)
    r = Round(1, 0, frozenset(range(3)))
    r.matched, r.matching = {}, 'the matching'
    ack = Ack(award.auction, winner.uav, seller.uav, contract, 1.0, True,
              matching='the matching' if named == 'mine' else 'another')
    assert seller.rounds.intake.settle(ack, r)
    lie = 'acceptance of an award its own matching does not give'
    assert (contract in seller.wallet.contracts) == (named == 'mine')
    assert seller.dropped[lie] == (named == 'mine')


def test_a_refusal_naming_a_sale_must_show_it():
    """A winner that refuses a trade of the matching because its own award of the round
    was accepted names ``sold`` and shows that acceptance; one that names ``sold`` and
    shows none is refusing what it won."""
    from replanner_msgs_py.messages import Ack, Award, Bids, Offer
    from replanner_uav.market.conduct import SOLD, answer_breaches
    from replanner_uav.market.rounds import Round
    award = Award('0:3', 0, 1, 2, 4.0)
    r = Round(1, 0, frozenset(range(3)))
    r.matched, r.matching = {0: award}, 'm'
    r.sheets = {2: Bids('0:5', 2, (Offer(0, 1, 4.0),))}
    r.acks = {0: Ack('0:3', 2, 0, 1, 4.0, False, matching=SOLD)}
    assert [b.offence for b in answer_breaches(r, [award], 'm', set())] == \
        ['refused an award it won']
    assert answer_breaches(r, [award], 'm', set(), lambda ack: True) == []


def test_a_lot_whose_purchase_was_voided_after_it_was_announced_is_shown():
    """Found by bench adversary --liars: a liar awarded one lot to two members and was then
    counted lost; one buyer announced the lot in the new view, then voided its purchase
    (a relay showed the other version) before it sent its sheet, and its sheet showed
    nothing for that lot: the other buyer, whose record differed, convicted it. A sheet
    shows why its sender offered each lot it announced, held or voided since."""
    from replanner_uav.adversary import MarketMachine
    state = MarketMachine()
    state.start(n_uavs=3, n_pois=2, seed=0, k=1, priced=False, roll=False, lost_first=None,
                told_first=set(), blind=set(), capital=None,
                liar=(0, 'signed two awards of one lot to two winners'))
    state.flow(n=30)
    state.count_lost_while_alive(u=0)
    state.count_lost_while_alive(u=0)
    state.market_invariants()
    state.teardown()
    assert all(a.rounds.purchases.voided for a in state.agents[1:])


def test_where_records_differ_a_callers_adoptions_are_excused():
    """Found by bench faults (9 UAVs, 20% loss, a UAV killed): a roll call's caller adopts
    the orphans the members' claims leave, and a member whose record missed a trade
    gives some of them to a live member (itself, here): it convicted the honest caller.
    Where records differ, the caller's adoptions are excused, in the view's first trading
    round and after (every member notes them); where they agree, they are not."""
    from replanner_msgs_py.messages import Announce, Bids, Lot
    from replanner_uav.market.conduct import offer_breaches
    from replanner_uav.market.ledger import Ledger
    from replanner_uav.market.rounds import Round, Session
    ledger = Ledger(3, [0, 1, 2], 100.0)
    ledger.deal({0: {0: 0}, 1: {1: 1}, 2: {2: 2}})
    s = Session(0, set(range(3)), (1, 1, 1))
    r = Round(1, 0, frozenset(range(3)))
    r.announces = {0: Announce('0:3', 0, 3, 0, (Lot(2, 2),), trust=True)}
    r.sheets = {u: Bids(f'0:{3 + u}', u, ()) for u in range(3)}
    never = lambda uav, contract: False       # noqa: E731
    assert offer_breaches(ledger, s, r, 0, never) == []
    assert [b.uav for b in offer_breaches(ledger, s, r, 0)] == [0]
    assert [b.uav for b in offer_breaches(ledger, s, r, None, never)] == [0]
    ledger.offered(0, 2, True, adopting=True)
    assert offer_breaches(ledger, s, r, None, never) == []


@pytest.mark.parametrize('agreed', [False, True])
def test_where_records_differ_a_winner_takes_what_the_caller_adopted(agreed):
    """Found by bench faults (9 UAVs, 20% loss, a UAV killed; GC 80 since market rules
    19): a winner whose record missed a trade refused the caller's placement of an orphan
    it had adopted by the claims, and a POI went unserved. Where records differ, a winner
    takes the caller's adopted contracts; where they agree, only what the record gives."""
    from replanner_msgs_py.messages import Award
    from replanner_uav.market.rounds import Round, Session
    agents = make_market(3, 3, [1, 1, 1], 60, 0, TOUR_ONLY)
    judge = agents[2].rounds.judge
    contract = next(c for c, held in judge.ledger.holders.items() if 0 not in held)
    s = Session(0, set(range(3)), (1, 1, 1), roll=True)
    r = Round(1, 0, frozenset(range(3)))           # the caller, 0, adopts in round 1
    r.record, r.agreed = judge.ledger.snapshot(), agreed
    award = Award('0:3', 0, contract, 2, 0.0, trust=True)
    assert judge.may_sell(s, r, award) == (not agreed)
    later = Round(2, 0, frozenset(range(3)))
    judge.ledger.offered(0, contract, True, adopting=True)
    later.record, later.agreed = judge.ledger.snapshot(), agreed
    assert judge.may_sell(s, later, replace(award, auction='0:6')) == (not agreed)


def test_a_member_that_had_finished_its_session_takes_the_callers_adoptions_for_possible():
    """Found by bench adversary --liars (an honest schedule): UAV 1 is counted lost while
    alive after UAV 2 had finished the session. UAV 2 passes the new view's rounds, so it
    never heard the caller adopt UAV 1's contracts and place one with itself; in the next
    session its record said that contract was nobody's, and it convicted the honest caller
    of offering it. A member that had finished takes every contract that may be nobody's
    for possibly the new view's caller's, and forgets the members' money (it hears the
    view's trades only as they come)."""
    from replanner_uav.adversary import MarketMachine
    state = MarketMachine()
    state.start(n_uavs=3, n_pois=2, seed=2, k=1, priced=True, roll=True, lost_first=None,
                told_first=set(), blind={(0, 0)}, capital=3.1415926535, liar=None)
    state.flow(n=30)
    state.copy_comes_back(i=12850, j=1)
    state.flow(n=10)
    state.deliver(picks=[0])
    state.count_lost_while_alive(u=1)
    state.deliver(picks=[0])
    state.market_invariants()
    state.teardown()
    finished = state.agents[2]
    assert finished.ledger.may_hold(0, 1) and not finished.breaches


def test_where_records_differ_a_bid_of_more_money_than_the_record_gives_convicts():
    """A liar whose sheets name a made-up record still cannot bid money it does not have
    (found by an independent tester): money is checked whatever the records. A record
    whose member abandoned a round forgets the money of the sellers whose answers it did
    not hear, and then convicts nobody on money."""
    from replanner_msgs_py.messages import Bids, Offer
    from replanner_uav.market.conduct import offer_breaches
    from replanner_uav.market.ledger import Ledger
    from replanner_uav.market.rounds import Round, Session
    ledger = Ledger(3, [0, 1, 2], 100.0)
    ledger.deal({0: {0: 0}, 1: {1: 1}, 2: {2: 2}})
    s = Session(0, set(range(3)), (1, 1, 1))
    r = Round(1, 0, frozenset(range(3)))
    r.sheets = {u: Bids(f'0:{3 + u}', u, ()) for u in range(3)}
    r.sheets[1] = Bids('0:4', 1, (Offer(0, 0, 150.0),), ledger='made up')
    never = lambda uav, contract: False       # noqa: E731
    assert [(b.uav, b.offence) for b in offer_breaches(ledger, s, r, None, never)] == \
        [(1, 'offered more money than it has')]
    ledger.abandoned({0, 1})
    assert offer_breaches(ledger, s, r, None, never) == []


def test_a_uav_back_after_it_was_counted_lost_is_not_convicted_on_money():
    """A UAV counted lost while alive keeps its money (a sale's proceeds, here) and may
    come back, or restart with the configured capital: the ledger gives it the more of the
    two (it used to assume the capital, and a bid of its proceeds would have convicted
    it); a UAV never seen before has the configured capital."""
    from replanner_msgs_py.messages import Ack, Award
    from replanner_uav.market.ledger import Ledger
    ledger = Ledger(4, [0, 1, 2], 100.0)
    ledger.deal({0: {0: 0}, 1: {1: 1}, 2: {2: 2}})
    ledger.begin([0, 1, 2], [0, 1, 2], (1, 1, 1), None)
    ledger.hear(Award('0:4', 1, 1, 0, 30.0))
    ledger.hear(Ack('0:4', 0, 1, 1, 30.0, True))                 # 0 bought from 1
    ledger.begin([0, 2], [0, 2], (1, 1, 1), None)                # 1 counted lost
    ledger.begin([0, 1, 2, 3], [0, 1, 2, 3], (1, 1, 1), None)    # 1 back, 3 new
    assert ledger.can_pay(1, 130.0) and not ledger.can_pay(1, 131.0)
    assert ledger.can_pay(3, 100.0) and not ledger.can_pay(3, 101.0)
    assert not ledger.can_pay(0, 71.0)


def _seller_alone_told_of_its_sale(n, pois, seed, config):
    """A winner that accepts its award in the copy it sends the seller alone and sends
    every other member a refusal naming an excuse nobody checks (``caught``), every
    delivery in order (then the relays of the last round)."""
    from replanner_msgs_py.messages import Ack
    from replanner_uav.market.conduct import CAUGHT_SELLER

    def forge(m, receiver):
        if isinstance(m, Ack) and m.accepted and receiver != m.auctioneer:
            return replace(m, accepted=False, matching=CAUGHT_SELLER)
        return m
    lie = 'accepted for the seller alone, refusing as if it had caught it'
    agents, liar, honest = run_with_liar(lie, n, pois, seed, config,
                                         lies={lie: lambda liar, agents: forge})
    while liar.bus.inflight:        # the relays of the last round
        liar.bus.deliver(0)
    assert not honest_convicted(honest, {liar.uav}), honest_convicted(honest, {liar.uav})
    return liar, honest


def test_a_seller_paid_by_an_acceptance_only_it_got_is_not_convicted_for_spending_it():
    """Found by an independent tester, once money was checked where records differ: the
    seller alone got the winner's acceptance, the others a refusal, so their records gave
    the seller less money than it had, and its next bid of its proceeds convicted it (4 of
    144 small cases). A bid sheet shows its sender's sales since its last sheet, as their
    winners signed them: the others excuse that money, and catch the winner for signing
    two answers."""
    for n, pois, seed in [(3, 6, 0), (3, 8, 6), (3, 8, 7)]:
        liar, honest = _seller_alone_told_of_its_sale(
            n, pois, seed, replace(TOUR_ONLY, capital=47.000000049))
        assert all(liar.uav in a.breaches for a in honest), (n, pois, seed)


@pytest.mark.parametrize('pois, seed', [(3, 4), (2, 3)])
def test_a_liar_that_signs_its_only_honest_seller_an_acceptance_leaves_one_holder(pois, seed):
    """Found by bench adversary --liars (2026-12-22): UAV 0 is lost at once, and the liar,
    signing the seller alone an acceptance it refuses to everyone else, leaves the only
    honest member nobody to hear the refusal from. It is never caught, and by its own
    state a contract ended with nobody (the honest seller gave it) or with the liar and
    the honest member both (the liar kept its swap's contract). By what it signed, every
    contract has one holder: the final check reads a liar's holdings from its honest
    peers' ledgers (``MarketMachine.signed_holdings``), as it would a liar that buys and
    never flies."""
    from replanner_uav.adversary import SPLITS_A_TRADE, MarketMachine
    state = MarketMachine()
    state.start(n_uavs=3, n_pois=pois, seed=seed, k=1, priced=True, roll=False, lost_first=0,
                told_first=set(), blind=set(), capital=None, liar=(1, SPLITS_A_TRADE))
    state.market_invariants()
    state.teardown()


def _sessions(bus, agents, sessions, n, pois, before=lambda s: None):
    """Each session in turn, every delivery in order, clocks running while nothing flies."""
    from replanner_uav.adversary import settle
    for s in sessions:
        before(s)
        for agent in agents:
            agent.begin(s, range(n), bus.now, [1] * pois)
        settle(agents, bus)
        bus.flush()


def test_a_replayed_old_receipt_pays_for_nothing():
    """Found by an independent tester: from session 2 a liar shows in every sheet the
    genuine acceptances of its sales of session 0, which no member keeps any longer, and
    bids its money and most of those prices again: each round credited them anew, and it
    paid money it did not have, uncaught. Only acceptances of the sessions a member keeps
    count, each once: the liar is caught bidding more than it has."""
    from replanner_msgs_py.messages import Ack, Bids, Envelope, encode, parse_auction
    n, pois, seed = 3, 4, 3
    bus = ScriptedBus()
    agents = make_market(n, pois, [1] * pois, 60, seed, TOUR_ONLY, bus)
    liar = agents[seed % n]
    old: list = []

    def forge(m, receiver):
        if isinstance(m, Bids) and parse_auction(m.auction)[0] >= 2:
            return replace(m, received=m.received + tuple(encode(Envelope(0, 0, a)) for a in old))
        return m

    def before(session):
        if session == 1:
            old[:] = [m for m in bus.history if isinstance(m, Ack) and m.accepted
                      and m.auctioneer == liar.uav and m.winner != liar.uav and m.price > 0]
        if session == 2:
            extra, held = sum(a.price for a in old), liar.holdings
            held.can_take = lambda award, poi: not held.holds_poi(poi) \
                and (award.swap is None or award.swap in held.contracts)
            liar.rounds.bidder._affordable = lambda price: round(held.capital + 0.9 * extra, 6)
    bus.forger = (liar.uav, forge)
    _sessions(bus, agents, range(4), n, pois, before)
    honest = [a for a in agents if a is not liar]
    assert old and all(liar.uav in a.breaches for a in honest)
    assert {a.breaches[liar.uav].offence for a in honest} == {'offered more money than it has'}
    assert honest_convicted(honest, {liar.uav}) == []


@pytest.mark.parametrize('n, pois, seed', [(3, 4, 5), (4, 6, 0)])
def test_an_award_of_a_session_forgotten_gets_no_new_answer(n, pois, seed):
    """Found by an independent tester: a winner in session 2 had forgotten its session-0
    answers, and answered a late copy (or a replay) of a session-0 award it had accepted
    with a new refusal; a member a session behind still held the acceptance, and convicted
    the honest winner of signing two answers. Such an award now gets no answer."""
    from replanner_msgs_py.messages import Ack, Award, parse_auction
    bus = ScriptedBus()
    agents = make_market(n, pois, [1] * pois, 60, seed, TOUR_ONLY, bus)
    _sessions(bus, agents, (0, 1), n, pois)
    ack = next(m for m in bus.history if isinstance(m, Ack) and m.accepted
               and parse_auction(m.auction)[0] == 0 and m.winner != m.auctioneer)
    winner = agents[ack.winner]
    award = next(m for m in bus.history if isinstance(m, Award) and m.auction == ack.auction
                 and m.winner == winner.uav)
    lagging = [a for a in agents if a.uav != winner.uav][1:]
    for agent in agents:
        if agent not in lagging:
            agent.begin(2, range(n), bus.now, [1] * pois)
    winner.on_message(award, bus.now)
    answers = [m for _, m in bus.inflight if isinstance(m, Ack) and m.auction == ack.auction]
    while bus.inflight:
        bus.deliver(0)
    assert answers == [] and honest_convicted(agents, set()) == []
    assert winner.dropped['award of a session this UAV no longer keeps'] == 1


def test_a_round_abandoned_before_any_sheet_forgets_no_money():
    """Found by an independent tester: a loss told to every member while all were still
    announcing their first round (no sheet sent, so nobody could match that round) made
    each forget every member's money for the mission, and a liar then bid money it did
    not have, uncaught. A member forgets money at an abandoned round only once it sent
    its sheet: here the liar is caught."""
    from replanner_uav.adversary import PAYS_ANYWAY, MarketMachine
    state = MarketMachine()
    state.start(n_uavs=4, n_pois=6, seed=2, k=1, priced=False, roll=False, lost_first=None,
                told_first=set(), blind=set(), capital=47.000000049, liar=(0, PAYS_ANYWAY))
    state.crash(u=3)
    for uav in (0, 1, 2):
        state.tell(who=uav, jump=True)
    assert all(v is not None for a in state.agents[1:3] for v in a.ledger.capital.values())
    for _ in range(30):
        state.flow(n=300)
    state.market_invariants()
    assert all(a.breaches.get(0) and a.breaches[0].offence == 'offered more money than it has'
               for a in state.agents[1:3])


def test_an_implied_announcement_convicts_nobody():
    """Found while testing a winner that signs acceptances of awards its matching leaves
    out (naming another matching), to everyone: the seller settled the sale, and the
    announcement every member implied for it next (its full one: it was in no trade of
    the matching) still named the contract sold, which the record gave the winner; every
    member convicted that honest seller of offering what it does not hold. An implied
    announcement is signed by nobody: it is no evidence (its lots were checked when it was
    sent, and a lot its seller no longer holds gets no award)."""
    from replanner_msgs_py.messages import Announce, Bids, Lot
    from replanner_uav.market.conduct import offer_breaches
    from replanner_uav.market.ledger import Ledger
    from replanner_uav.market.rounds import Round, Session
    ledger = Ledger(3, [0, 1, 2], 100.0)
    ledger.deal({0: {0: 0}, 1: {1: 1}, 2: {2: 2}})
    s = Session(0, set(range(3)), (1, 1, 1))
    r = Round(1, 0, frozenset(range(3)))
    told = Announce('0:4', 0, 4, 1, (Lot(1, 1), Lot(2, 2)))        # 2 went to UAV 2
    r.announces = {1: told}
    r.sheets = {u: Bids(f'0:{3 + u}', u, ()) for u in range(3)}
    assert [b.uav for b in offer_breaches(ledger, s, r, None)] == [1]
    r.implied = {1: told}
    assert offer_breaches(ledger, s, r, None) == []


def test_a_swap_voided_after_a_roll_call_leaves_one_holder():
    """Found by bench adversary --liars (2026-12-22): a liar gives one contract in two swaps
    of a round (to everyone), the world leaves it out, and a roll call goes by the
    members' claims; one seller claimed before it held the liar's second acceptance, then
    voided its swap and took back the contract it sold, which the caller had adopted as
    the liar's orphan: held twice. A void now comes as soon as the signed messages are in
    hand, of two swaps giving one contract the first stands, and a void after a roll call
    takes back nothing the roll call went by without (section 7)."""
    from replanner_uav.adversary import MarketMachine
    state = MarketMachine()
    state.start(n_uavs=4, n_pois=3, seed=378, k=1, priced=True, roll=True, lost_first=3,
                told_first=set(), blind=set(), capital=None, liar=(0, TWICE))
    state.market_invariants()
    state.teardown()


def test_a_contract_had_back_by_a_void_is_offered_once_by_the_implied_lots():
    """Found by an independent tester (2026-12-22): a seller voided a swap a liar gave one
    contract in twice and had the contract it sold back; the round before, every member
    had implied its full announcement, with that contract in it, while the seller marked
    only its own lots offered, and so offered it again the next round: an honest member
    convicted, where the world never leaves the liar out. The implied lots are what every
    member goes by, the seller too: it offered them."""
    agents, liar, honest = run_with_liar(TWICE, 4, 4, 3, SWAPPING, liar=0, put_out=False)
    assert not any(set(a.breaches) - {liar.uav} for a in honest)


@pytest.mark.parametrize('heard', ['before', 'after'])
def test_a_receipt_heard_after_the_rounds_record_counts_as_missed_by_it(heard):
    """Found by an independent tester (2026-12-22, copies delivered at random): a member
    heard a winner's acceptance that paid a seller only after it had taken the round's
    record, so the record lacked the payment; the seller's sheet showed the receipt, but
    the check credited only receipts the member had never heard, and it convicted the
    honest seller of bidding more than it has. Which receipts a record missed is now its
    own trades' business: heard before the record, the price is in it already."""
    from replanner_msgs_py.messages import Ack, Award, Bids
    from replanner_uav.market.conduct import received_in
    from replanner_uav.market.rounds import Round
    agents = make_market(3, 3, [1, 1, 1], 60, 0, PRICED, ScriptedBus())
    checker = agents[0]
    seller = next(a for a in agents[1:] if a.wallet.contracts)
    winner = next(a for a in agents[1:] if a is not seller)
    contract = min(seller.wallet.contracts)
    award = Award('0:4', seller.uav, contract, winner.uav, 30.0)
    ack = Ack('0:4', winner.uav, seller.uav, contract, 30.0, True)
    r = Round(2, 0, frozenset(range(3)))
    if heard == 'after':
        r.record = checker.ledger.snapshot()
    for message in (award, ack):
        checker.rounds.judge.note(message)
        checker.ledger.hear(message)
    if heard == 'before':
        r.record = checker.ledger.snapshot()
    r.sheets = {seller.uav: Bids('0:7', seller.uav, (), received=(
        checker.rounds.judge.text_of(ack),))}
    paid = received_in(checker.rounds.judge, r)
    assert paid == ({seller.uav: 30.0} if heard == 'after' else {})
