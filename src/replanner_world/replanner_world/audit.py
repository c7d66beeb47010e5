"""What the world sees of the market: message counts, sessions, trades, and holdings.

The world only listens. It counts every market message it hears once (a re-sent or
duplicated message is the same message; an announcement the members tell from the last
round's matching is never sent, so not counted), tells converged sessions (the last round
it heard of a session named no winner: nothing was left to trade) from cut-off ones, and
audits the holdings every UAV settles on with its action
report: a contract held by two live UAVs, or a POI needing more visits than the live UAVs
hold contracts for, is a breach. The in-process engine feeds it the same messages, so both
report alike.
"""
from __future__ import annotations

from collections import Counter, defaultdict

from replanner_msgs_py.messages import (Ack, Announce, Award, Bids, Claim, Evidence,
                                        message_dict, parse_auction)

COUNTED = {Bids: 'bid_sheets', Award: 'awards', Claim: 'claims'}
KEYS = ('auctions', 'lots', 'bid_sheets', 'offers', 'claims', 'awards', 'acks', 'turn_passes',
        'roll_calls', 'trades', 'swaps')


class MarketAudit:
    def __init__(self, n_uavs: int):
        self.n_uavs = n_uavs
        """Round r of a session holds the turns r * n_uavs ... r * n_uavs + n_uavs - 1."""
        self.counts: Counter = Counter()
        self._heard: set = set()
        self._last: dict[int, list] = {}
        """session -> [the last round heard of it, an award of that round named a winner]."""
        self._rounds: dict[tuple[int, int], list] = {}
        """(session, round) -> the messages heard of it, for the latest two sessions: the
        evidence against a member the UAVs caught."""
        self.caught: dict[tuple, dict] = {}
        """(uav, offence, auction) -> what the UAVs reported, with the evidence."""

    def hear(self, message) -> None:
        kind = type(message)
        if kind is Evidence:
            self._keep(message)     # relayed signed messages: kept as evidence, not counted
            return
        if kind not in COUNTED and kind not in (Announce, Ack):
            return
        key = (kind, message.auction, message.sender)
        if key in self._heard:
            return
        self._heard.add(key)
        self._follow(message)
        self._keep(message)
        if kind is Announce:
            name = 'roll_calls' if message.roll else \
                'auctions' if message.lots else 'turn_passes'
            self.counts[name] += 1
            self.counts['lots'] += len(message.lots)
        elif kind is Ack:
            self.counts['acks'] += 1
            self.counts['trades'] += message.accepted
            self.counts['swaps'] += message.accepted and message.swap is not None
        else:
            self.counts[COUNTED[kind]] += 1
            if kind is Bids:
                self.counts['offers'] += len(message.offers)

    def _follow(self, message) -> None:
        """Keep the latest round of the message's session, and whether it had a trade."""
        session, turn = parse_auction(message.auction)
        last = self._last.setdefault(session, [-1, False])
        if turn // self.n_uavs > last[0]:
            last[:] = [turn // self.n_uavs, False]
        if turn // self.n_uavs == last[0] and isinstance(message, Award) \
                and message.winner is not None:
            last[1] = True

    def _keep(self, message) -> None:
        session, turn = parse_auction(message.auction)
        self._rounds.setdefault((session, turn // self.n_uavs), []).append(message)
        for old in [k for k in self._rounds if k[0] < session - 1]:
            del self._rounds[old]

    def report_caught(self, reporter: int, caught) -> None:
        """A UAV's heartbeat names members it caught breaking the rules: list each, with
        who reported it and the messages the world heard of that auction's round from the
        member and of the auction itself, and the relays of that round (the other
        members' signed messages: two versions of one slot show an equivocation), kept
        from the first report."""
        for c in caught:
            key = (c.uav, c.offence, c.auction)
            entry = self.caught.get(key)
            if entry is None:
                session, turn = parse_auction(c.auction)
                heard = self._rounds.get((session, turn // self.n_uavs), [])
                entry = self.caught[key] = {
                    'uav': c.uav, 'offence': c.offence, 'auction': c.auction,
                    'reported_by': [],
                    'evidence': [message_dict(m) for m in heard
                                 if m.auction == c.auction or m.sender == c.uav
                                 or isinstance(m, Evidence)]}
            if reporter not in entry['reported_by']:
                entry['reported_by'] = sorted(entry['reported_by'] + [reporter])

    def excluded(self) -> list[dict]:
        return [self.caught[k] for k in sorted(self.caught)]

    def summary(self) -> dict:
        summary = {key: int(self.counts[key]) for key in KEYS}
        summary.update(sessions=len(self._last),
                       converged_sessions=sum(not traded for _, traded in self._last.values()))
        return summary

    @staticmethod
    def breaches(holdings: dict[int, tuple[int, ...]], remaining, contract_pois) -> list[str]:
        """Breaches of the holdings the live UAVs settled on (UAV -> contracts): a contract
        held twice, or a POI needing more visits than the live UAVs hold contracts for."""
        twice, short = MarketAudit.findings(holdings, remaining, contract_pois)
        return twice + short

    @staticmethod
    def findings(holdings: dict[int, tuple[int, ...]], remaining,
                 contract_pois) -> tuple[list[str], list[str]]:
        """:meth:`breaches` apart: contracts held twice, and POIs held short."""
        owners: dict[int, list[int]] = defaultdict(list)
        for uav, contracts in sorted(holdings.items()):
            for contract in contracts:
                owners[contract].append(uav)
        twice = [f'contract {c} held by UAVs {u}' for c, u in sorted(owners.items())
                 if len(u) > 1]
        held = Counter(contract_pois[c] for c in owners if 0 <= c < len(contract_pois))
        short = [f'POI {j} needs {r} more visits but live UAVs hold {held[j]} contracts'
                 for j, r in enumerate(remaining) if r > held[j]]
        return twice, short
