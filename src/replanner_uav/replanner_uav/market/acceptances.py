"""The acceptances each member signed, round by round (docs/market.md, sections 7 and 13).

A member trades at most once a round, so an honest winner signs at most one acceptance a
round. Two, of two awards of one round, are a breach any member can check from the two
signed messages alone; and each swap they gave is void (section 7), since both may give
one contract to two sellers."""
from __future__ import annotations

from replanner_msgs_py.messages import Ack, parse_auction

from .ledger import Breach

TWICE = 'accepted two awards in one round'


class Acceptances:
    def __init__(self, n_uavs: int):
        self.n_uavs = n_uavs
        self.by_round: dict[tuple[int, int, int], dict[str, tuple[Ack, str]]] = {}
        """(winner, session, round) -> auction -> its acceptance, with its wire text, of
        the slots a member keeps."""

    def add(self, ack: Ack, wire: str) -> Breach | None:
        """An acceptance heard (directly, shown or relayed): the breach, the first time its
        winner is found to have signed another of the round."""
        kept = self.by_round.setdefault(self.round_of(ack.winner, ack.auction), {})
        if ack.auction in kept:
            return None     # two versions of one slot are another breach
        kept[ack.auction] = (ack, wire)
        if len(kept) != 2:
            return None
        pair = tuple(sorted((a for a, _ in kept.values()), key=repr))
        return Breach(ack.winner, TWICE, min(kept), pair)

    def others(self, winner: int, auction: str) -> list[tuple[Ack, str]]:
        """The acceptances ``winner`` signed of the round of ``auction``, but of that one."""
        kept = self.by_round.get(self.round_of(winner, auction), {})
        return [kept[a] for a in sorted(kept) if a != auction]

    def drop(self, key: tuple) -> None:
        """The slot ``key`` (type, auction, sender) is no longer kept."""
        kept = self.by_round.get(self.round_of(key[2], key[1]), {})
        kept.pop(key[1], None)

    def forget_before(self, session: int) -> None:
        self.by_round = {k: v for k, v in self.by_round.items() if k[1] >= session}

    def round_of(self, winner: int, auction: str) -> tuple[int, int, int]:
        """(winner, session, round) of an acceptance by ``winner`` of ``auction``."""
        session, turn = parse_auction(auction)
        return winner, session, turn // self.n_uavs
