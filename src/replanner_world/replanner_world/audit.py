"""What the world sees of the market: message counts, sessions, trades, and holdings.

The world only listens. It counts every market message it hears, tells converged sessions
(the last turns all passed) from cut-off ones, and audits the holdings the UAVs announce in
their heartbeats: a contract held by two UAVs, or held by nobody while still needed, is a
breach. The in-process engine feeds it the same messages, so both report alike.
"""
from __future__ import annotations

from collections import Counter, defaultdict

from replanner_msgs_py.messages import Ack, Announce, Award, Heartbeat, Offer, Pass

COUNTED = {Offer: 'offers', Pass: 'passes', Award: 'awards'}


class MarketAudit:
    def __init__(self):
        self.counts: Counter = Counter()
        self._turns: dict[int, list[bool]] = defaultdict(list)   # session -> turn passed?
        self._peers: dict[int, int] = {}
        self.holdings: dict[int, tuple[int, tuple[int, ...]]] = {}
        """UAV -> (step, contracts) of its last settled heartbeat."""

    def hear(self, message) -> None:
        kind = type(message)
        if kind is Announce:
            self.counts['auctions' if message.contract is not None else 'turn_passes'] += 1
            self._turns[message.session].append(message.contract is None)
        elif kind is Ack:
            self.counts['acks'] += 1
            self.counts['trades'] += message.accepted
        elif kind is Heartbeat:
            if not message.trading:
                self.holdings[message.uav] = (message.step, message.contracts)
        elif kind in COUNTED:
            self.counts[COUNTED[kind]] += 1

    def session_peers(self, session: int, peers: int) -> None:
        """How many UAVs took part in ``session`` (the world knows who was alive)."""
        self._peers[session] = peers

    def summary(self) -> dict:
        converged = sum(
            1 for session, passed in self._turns.items()
            if len(passed) >= self._peers.get(session, 1)
            and all(passed[-self._peers.get(session, 1):]))
        keys = ('auctions', 'offers', 'passes', 'awards', 'acks', 'turn_passes', 'trades')
        summary = {key: int(self.counts[key]) for key in keys}
        summary.update(sessions=len(self._turns), converged_sessions=converged)
        return summary

    def breaches(self, step: int, alive, remaining, contract_pois) -> list[str]:
        """Breaches by the settled heartbeats of ``step`` (empty if some live UAV has not
        sent one yet): a contract held twice, or a POI needing more visits than the live
        UAVs hold contracts for."""
        live = [u for u, a in enumerate(alive) if a]
        if any(self.holdings.get(u, (-1,))[0] != step for u in live):
            return []
        owners: dict[int, list[int]] = defaultdict(list)
        for uav in live:
            for contract in self.holdings[uav][1]:
                owners[contract].append(uav)
        found = [f'contract {c} held by UAVs {u}' for c, u in sorted(owners.items())
                 if len(u) > 1]
        held = Counter(contract_pois[c] for c in owners if 0 <= c < len(contract_pois))
        found += [f'POI {j} needs {r} more visits but live UAVs hold {held[j]} contracts'
                  for j, r in enumerate(remaining) if r > held[j]]
        return found
