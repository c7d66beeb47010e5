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
    owners = defaultdict(list)
    for market in markets:
        for contract in {*market.wallet.contracts, *market.trust}:
            owners[contract].append(market.uav)
    return [f'contract {c} held by UAVs {sorted(u)}' for c, u in sorted(owners.items())
            if len(u) > 1]


def money_problems(markets, capital_each: float) -> list[str]:
    """``markets``: every UAV's market, dead ones included."""
    paid = {a: p for m in markets for a, p in m.paid.items()}
    received = {a: r for m in markets for a, r in m.received.items()}
    problems = [f'auction {a}: received {r} but the winner paid {paid.get(a)}'
                for a, r in received.items() if paid.get(a) != r]
    in_flight = sum(p for a, p in paid.items() if a not in received)
    total = sum(m.wallet.capital for m in markets) + in_flight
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
    found += honest_convicted(markets)
    if found:
        raise InvariantBroken(f'after delivery {network.deliveries} (step '
                              f'{network.step}): ' + '; '.join(found))
