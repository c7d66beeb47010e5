"""The market's invariants (docs/market.md, section 11), checked on the agents' own state
(not on what they report).

- a contract is never held by two live UAVs (in their wallets or in trust; a contract in
  a seller's escrow is on its way to the winner);
- no UAV buys or sells twice in one round of a session;
- an announcement a UAV did not send, because the others tell it from the last round's
  matching, is the one it would have sent (every member decides a round in one view, so
  the matchings never differ, losses or not);
- money is conserved: the capital of every UAV, dead or alive, plus the payments in flight
  (paid by a winner, not yet received by its seller) is what the UAVs started with, and
  no seller ever received other than what its winner paid (a credit made twice shows in
  the sum);
- (at every step of the world, after the step at which a loss was noticed) every POI that
  still needs visits has as many live holders of its contracts: the world's audit.
"""
from __future__ import annotations

import math
from collections import Counter, defaultdict

from replanner_msgs_py.messages import parse_auction


class InvariantBroken(AssertionError):
    pass


def live_markets(agents, dead, alive) -> list:
    return [a.market for a in agents if a.market is not None and a.uav not in dead
            and alive[a.uav] and a.flying]


def double_holdings(markets) -> list[str]:
    """Contracts two UAVs hold. What one member gave in one round, as a seller not yet
    confirmed or as the winner of a swap, is one holding: a liar that signed two awards of
    a lot, or accepted an award and sold the contract it gave, or gave one contract in two
    swaps, made two honest members take it, and the next bid sheets void every one of
    those trades but, at most, one (docs/market.md, section 7)."""
    owners = defaultdict(dict)
    for market in markets:
        def traded(auction, party):     # what ``party`` gave in a round
            session, turn = parse_auction(auction)
            return 'from', party, session, turn // market.n_uavs
        bought = {a.contract: traded(auction, a.seller)
                  for auction, (a, _) in market.wallet.unconfirmed.items()}
        bought.update({c: traded(a.auction, a.winner)
                       for c, (a, _) in market.wallet.taken.items() if a.swap == c})
        for contract in {*market.wallet.contracts, *market.trust}:
            holding = bought.get(contract, market.uav)
            owners[contract].setdefault(holding, []).append(market.uav)
    return [f'contract {c} held by UAVs {sorted(u for us in h.values() for u in us)}'
            for c, h in sorted(owners.items()) if len(h) > 1]


def unconfirmed_beyond_one(markets) -> list[str]:
    """UAVs holding more than one unconfirmed purchase: a UAV buys at most once a round,
    and the sheets of every round with an award confirm the purchases before them
    (docs/market.md, section 7)."""
    return [f'UAV {m.uav} holds {len(m.wallet.unconfirmed)} unconfirmed purchases'
            for m in markets if len(m.wallet.unconfirmed) > 1]


def money_problems(markets, capital_each: float, liars=()) -> list[str]:
    """``markets``: every UAV's market, dead ones included. A payment is in flight until
    its seller receives it. A liar that signed two awards of one lot books what each
    winner paid; a winner that voided its purchase took the money back (docs/market.md,
    section 7), so the liar never had it. What an honest seller received that no winner
    booked, a liar owes: it signed an acceptance (to that seller only) and kept the money."""
    paid = defaultdict(list)
    for m in markets:
        for auction, price in m.paid.items():
            paid[auction].append(price)
    received, taken_back, kept = {}, 0.0, 0.0
    for m in markets:
        for auction, price in m.received.items():
            if price in paid.get(auction, ()) or not liars:
                received[auction] = price
            elif m.uav in liars:
                taken_back += price
            else:
                kept += price       # a liar signed an acceptance and never paid
    problems = [f'auction {a}: received {r} but the winner paid {paid.get(a)}'
                for a, r in received.items() if r not in paid.get(a, ())]
    in_flight = sum(sum(p) - received.get(a, 0.0) for a, p in paid.items())
    total = sum(m.wallet.capital for m in markets) - taken_back - kept + in_flight
    expected = capital_each * len(markets)
    if not math.isclose(total, expected, rel_tol=0, abs_tol=1e-6 * max(expected, 1.0)):
        problems.append(f'capital plus payments in flight is {total}, not {expected}')
    return problems


def two_trades_in_a_round(markets) -> list[str]:
    """UAVs that bought or sold twice in one round of a session (the matching allows one
    trade per UAV and round: all its offers, and its lots, were priced on one tour)."""
    found = []
    for market in markets:
        rounds = Counter()
        for auction in (*market.paid, *market.received):
            session, turn = parse_auction(auction)
            rounds[(session, turn // market.n_uavs)] += 1
        found += [f'UAV {market.uav} traded {n} times in round {r} of session {s}'
                  for (s, r), n in sorted(rounds.items()) if n > 1]
    return found


def stale_implied(markets) -> list[str]:
    """UAVs whose lots the others told from the last round (and did not hear) differ from
    those the UAV itself would have announced."""
    return [f'UAV {m.uav}: {m.stale_implied} implied announcements differ from its own'
            for m in markets if m.stale_implied]


def honest_convicted(markets, liars=()) -> list[str]:
    """Members convicted of breaking the rules that did not (docs/market.md, section 13)."""
    return [f'UAV {m.uav} convicted UAV {u}: {b.offence} ({b.auction})'
            for m in markets for u, b in sorted(m.breaches.items()) if u not in set(liars)]


def check_network(network) -> None:
    """Raise :class:`InvariantBroken` if the agents of a
    :class:`~replanner_uav.network.SimNetwork` break an invariant."""
    agents = list(network.agents.values())
    markets = [a.market for a in agents if a.market is not None]
    if not markets:
        return
    found = double_holdings(live_markets(agents, network.dead, network.world.alive))
    found += money_problems(markets, agents[0].settings.market.capital)
    found += two_trades_in_a_round(markets) + stale_implied(markets)
    found += unconfirmed_beyond_one(markets)
    found += honest_convicted(markets)
    if found:
        raise InvariantBroken(f'after delivery {network.deliveries} (step '
                              f'{network.step}): ' + '; '.join(found))
