"""The trades a member's ledger enters (docs/market.md, section 13): the awards and answers
it heard, sent, was shown or had relayed, of the latest sessions. A trade is entered once
both halves are in, in whatever order, however late; what signed messages leave open (a
seller that signed two awards of one lot, a winner that signed two answers to one award or
accepted two awards in one round), the ledger keeps open."""
from __future__ import annotations

from typing import TYPE_CHECKING

from replanner_msgs_py.messages import Ack, Award, parse_auction

from .handshake import answers

if TYPE_CHECKING:
    from .ledger import Ledger


class Trades:
    def __init__(self, ledger: Ledger):
        self.ledger = ledger
        self.awards: dict[str, list[Award]] = {}
        self.acks: dict[str, list[Ack]] = {}
        """The awards and answers heard in the latest sessions, by auction (every version
        a seller signed)."""
        self.traded: dict[str, list[Award]] = {}
        """The trades entered for each auction of the latest sessions (two: a seller
        signed two awards of one lot, and both winners accepted)."""
        self.rounds: dict[tuple[int, int, int], list[Award]] = {}
        """(member, session, round) -> the trades entered it was a party to (two that move
        one contract: it gave that contract twice in one round, which an honest member,
        trading once a round, never does)."""
        self.since = 0
        """The oldest session whose awards and answers the ledger keeps: one of an older
        session it entered then, or never will (a replay of an old trade would enter it
        again)."""

    def hear(self, message: Award | Ack) -> None:
        """An award or an answer: the trade is entered once both are in. Never one a
        member makes with itself (any trade but that needs the winner's signed consent,
        which an honest winner gives only to the award its matching gives it). A seller
        that signed two awards of one lot may have sold it twice; each winner pays once
        for an auction, however many versions it answers."""
        if parse_auction(message.auction)[0] < self.since:
            return
        kept = (self.awards if isinstance(message, Award) else self.acks).setdefault(
            message.auction, [])
        if message in kept:
            return
        kept.append(message)
        if isinstance(message, Award):
            self._two_awards(message.auction)
            if not self.acks.get(message.auction) and self._party_gone(message):
                self.ledger.open_unanswered(message)    # its answer may never come
        for award in self.awards.get(message.auction, ()):
            for ack in self.acks.get(message.auction, ()):
                if ack.accepted and answers(ack, award) and award.winner != award.seller:
                    self._enter(award)
        answers_given = {(a.winner, a.accepted) for a in self.acks.get(message.auction, ())}
        if any((winner, not accepted) in answers_given for winner, accepted in answers_given):
            self._either(message.auction)

    def entered(self) -> frozenset:
        """(auction, winner) of every trade entered so far (a snapshot of the ledger keeps
        them: a sale heard since is one that record missed)."""
        return frozenset((auction, a.winner) for auction, entered in self.traded.items()
                         for a in entered)

    def unanswered(self) -> list[Award]:
        """The awards to another member heard whose answer is not, one of whose parties is
        lost (or no longer live)."""
        return [a for auction, versions in sorted(self.awards.items()) for a in versions
                if not self.acks.get(auction) and self._party_gone(a)]

    def _party_gone(self, award: Award) -> bool:
        return award.winner not in (None, award.seller) and (
            self.ledger.gone(award.seller) or self.ledger.gone(award.winner))

    def _two_awards(self, auction: str) -> None:
        """A seller signed two awards of one lot to other members: each winner may have
        bought it and may have voided its purchase since (docs/market.md, section 7), so
        the lot may be any party's or nobody's, and each party's money is unknown."""
        versions = [a for a in self.awards[auction] if a.winner not in (None, a.seller)]
        if len({a.winner for a in versions}) < 2:
            return      # a winner answers an auction once, whatever the versions
        self.ledger.open(versions, winners=True, orphans=True, contested=True)

    def _either(self, auction: str) -> None:
        """A winner signed both an acceptance and a refusal of one award: the seller may
        have taken the contract back (it heard the refusal) or not, so the money of both
        is unknown too."""
        for award in self.awards.get(auction, ()):
            if award.winner is not None:
                self.ledger.open([award], winners=True, contested=True)

    def _enter(self, award: Award) -> None:
        """An accepted award: its trade, once per winner. A second accepted version (its
        seller signed two awards of one lot): each winner took the contract and paid. A
        second trade of one party in the round that moves a contract the first moved: the
        other parties void theirs where they can tell (section 7), so every party may hold
        what they moved."""
        entered = self.traded.setdefault(award.auction, [])
        if any(a.winner == award.winner for a in entered):
            return
        entered.append(award)
        session, turn = parse_auction(award.auction)
        twice = []
        for party in (award.winner, award.seller):
            in_round = self.rounds.setdefault((party, session, turn // self.ledger.n_uavs), [])
            twice += [a for a in in_round if _moved(a) & _moved(award)]
            in_round.append(award)
        if twice:
            self.ledger.open(list(dict.fromkeys([*twice, award])), winners=True,
                             contested=True)
        elif len(entered) == 1:
            self.ledger.trade(award)
        else:
            self.ledger.open(entered, contested=True)
            if not award.trust:
                self.ledger.pay(award.winner, -award.price)

    def forget_before(self, session: int) -> None:
        self.since = max(self.since, session)
        for kept in (self.awards, self.acks, self.traded):
            for auction in [a for a in kept if parse_auction(a)[0] < session]:
                del kept[auction]
        self.rounds = {key: kept for key, kept in self.rounds.items() if key[1] >= session}


def _moved(award: Award) -> set[int]:
    return {c for c in (award.contract, award.swap) if c is not None}
