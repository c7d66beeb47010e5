"""The public ledger (docs/market.md, section 13): who holds which contract and how much
money each member has, as every member can tell from public facts alone (the initial deal,
the configured capital, the world's signed ticks, and the market's announcements, awards
and acks, which every member hears).

Where the public facts leave a holding open (a UAV that joined late knows nothing of the
past; a radio group does not hear the other groups; a winner lost before its answer was
heard may or may not have taken the contract), the ledger keeps every possible holder,
or forgets a capital: it never accuses on what it cannot tell.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

from replanner_msgs_py.messages import Ack, Award, Message

from .trades import Trades

NOBODY = -1
"""A possible "holder" of a contract that may be held by no live UAV (an orphan)."""
EPSILON = 1e-6
"""Prices are rounded to 6 decimals: an honest bid capped at its capital is within this."""


@dataclass(frozen=True)
class Breach:
    """A member caught breaking the rules, with the signed messages that show it."""

    uav: int
    offence: str
    auction: str
    evidence: tuple[Message, ...]


class Ledger:
    def __init__(self, n_uavs: int, contract_pois, capital: float):
        self.n_uavs = n_uavs
        self.contract_pois = tuple(contract_pois)
        self.start_capital = float(capital)
        everyone = frozenset(range(n_uavs)) | {NOBODY}
        self.holders: dict[int, frozenset] = dict.fromkeys(range(len(self.contract_pois)),
                                                           everyone)
        """Contract -> its possible holders (one: the ledger knows)."""
        self.adopted: dict[int, int] = {}
        """Contract -> the roll call's caller that adopted it as an orphan, as its
        announcement in trust said (every member of the view hears it): where records
        differ, that excuses the caller's offers of it (the claims it adopted by may
        contradict a record that missed a trade)."""
        self.trusted: set[int] = set()
        """Contracts known to be held in trust (a visit by their holder does not fulfil
        them)."""
        self.contested: set[int] = set()
        """Contracts whose holding a member's conflicting signed messages left open (two
        awards of one lot, two answers to one award, two trades of one round that move
        one contract): each possible holder may believe it holds it, until a trade of it
        is entered."""
        self.capital: dict[int, float | None] = dict.fromkeys(range(n_uavs))
        """Each UAV's money (None: the ledger cannot tell)."""
        self.live: set[int] | None = None
        """The live UAVs of the last session (None: none yet)."""
        self.seen: set[int] = set()
        """The UAVs live at some session since the deal."""
        self.sold: dict[int, Award] = {}
        """The trades of the current session, by each contract they moved: a loss of a
        party may leave the contract with nobody (see :meth:`_unsure`)."""
        self.lost: set[int] = set()
        """UAVs the world counted lost during the current session."""
        self.trades = Trades(self)
        """The awards and answers heard, entered here once both halves are in."""
        self.breaches: dict[int, Breach] = {}
        """The members caught, with the first breach found (they are out for the mission)."""

    # -- public facts --------------------------------------------------------------------

    def deal(self, shares: dict[int, dict[int, int]]) -> None:
        """The initial deal: every UAV's share, and the configured capital, are known."""
        self.holders = dict.fromkeys(self.holders, frozenset({NOBODY}))
        self.contested.clear()
        for uav, held in shares.items():
            for contract in held:
                self.holders[contract] = frozenset({uav})
            self.capital[uav] = self.start_capital
        self.live = set(shares)
        self.seen = set(shares)

    def begin(self, members, live, remaining, visited) -> None:
        """A session opens (the world's tick): UAVs that joined hold nothing; the UAVs out
        of this radio group may have traded among themselves; fulfilled contracts go."""
        live = set(live)
        if self.live is not None:
            for uav in live - self.live:
                self._forget(uav)           # joined since: it holds nothing
                # A newcomer has the configured capital; one back after it was counted
                # lost kept its money, or restarted with the capital: at most the more.
                old = self.capital[uav]
                self.capital[uav] = self.start_capital if uav not in self.seen else \
                    None if old is None else max(old, self.start_capital)
            self.seen = self.seen | live
        for uav in set(range(self.n_uavs)) - live:
            self._forget(uav)
        self.live = live
        outside = live - set(members)
        if outside:
            for contract, held in self.holders.items():
                if held & (outside | {NOBODY}):
                    self.holders[contract] = held | outside
            self.capital.update(dict.fromkeys(outside))
        self._drop(remaining, visited)
        self.sold.clear()
        self.lost.clear()

    def _drop(self, remaining, visited) -> None:
        for contract, poi in enumerate(self.contract_pois):
            held = self.holders[contract]
            if remaining and remaining[poi] <= 0:
                self.holders[contract] = frozenset({NOBODY})
                self.trusted.discard(contract)
            elif visited and contract not in self.trusted \
                    and any(u != NOBODY and poi in visited[u] for u in held):
                # A visit fulfils the visitor's own contract (it drops it).
                self.holders[contract] = held - {u for u in held if u != NOBODY
                                                 and poi in visited[u]} | {NOBODY}

    def lose(self, uavs) -> None:
        """The world counts ``uavs`` lost: what they held is nobody's, and so, perhaps, is
        a contract a trade of this session with one of them moved (now, or when the
        answer is heard), or an award to or from one of them whose answer this member
        never heard."""
        self.lost |= set(uavs)
        for award in self.trades.unanswered():
            self.open_unanswered(award)
        for uav in uavs:
            self._forget(uav)
        for contract in self.sold:
            self._unsure(contract)

    def open_unanswered(self, award: Award) -> None:
        """An award whose answer this member has not heard, a party of it now lost: its
        winner may have accepted it (the contract is then the winner's, the swap the
        seller's) or not, and each party's money is unknown; a lost party's part is
        nobody's. (A member in the round's settle phase at the notice, say, hears the
        answer only if it was sent before the loss and reaches it.)"""
        self.open([award], winners=True, orphans=True)
        for uav in (award.seller, award.winner):
            if self.gone(uav):
                self._forget(uav)

    def _unsure(self, contract: int) -> None:
        """A trade whose answer was accepting, one party now lost. The winner took the
        contract (and gave its swap) when it accepted; the seller gave the contract up,
        took the swap and was paid when it heard the answer, unless the world's notice of
        the winner's loss reached it first (it then took the contract back). So with the
        seller lost the contract is the winner's; with the winner lost, the contract and
        the swap may be the seller's, or nobody's, and so may the seller's money. A party
        no longer live when the answer is heard (a session late) counts as lost."""
        award = self.sold[contract]
        if self.gone(award.winner):
            if self.gone(award.seller):
                self.holders[contract] = frozenset({NOBODY})
            else:
                self.holders[contract] = frozenset({award.seller, NOBODY})
                self.capital[award.seller] = None
        elif self.gone(award.seller):
            self.holders[contract] = frozenset(
                {award.winner} if contract == award.contract else {NOBODY})

    def gone(self, uav: int) -> bool:
        """Lost in this session, or not live at all (an answer heard a session late)."""
        return uav in self.lost or (self.live is not None and uav not in self.live)

    def _forget(self, uav: int) -> None:
        for contract, held in self.holders.items():
            if uav in held:
                self.holders[contract] = (held - {uav}) | {NOBODY}

    # -- the market's public messages ----------------------------------------------------

    def snapshot(self) -> Ledger:
        """The ledger as it stands (a round's checks go by the ledger at its start: the
        trades of the round itself may be heard before this member has checked it)."""
        copy = Ledger.__new__(Ledger)
        copy.__dict__.update(self.__dict__)
        copy.holders, copy.capital = dict(self.holders), dict(self.capital)
        copy.trusted, copy.adopted = set(self.trusted), dict(self.adopted)
        copy.contested = set(self.contested)
        copy.entered = self.trades.entered()
        return copy

    def tradable(self, contract: int) -> bool:
        """Not ``contested``: a member gives or takes in a trade of its choice no contract
        that a member's conflicting signed messages left open (section 13), so that no two
        of its possible holders give it in one round."""
        return contract not in self.contested

    def may_hold(self, uav: int, contract: int, adopting: bool = False) -> bool:
        """``uav`` may hold ``contract``; the caller of a roll call (``adopting``) may also
        take one that may be nobody's."""
        held = self.holders[contract]
        return uav in held or (adopting and NOBODY in held)

    def offered(self, uav: int, contract: int, trust: bool, adopting: bool) -> None:
        """``uav`` announced ``contract`` and nobody caught it. An announcement settles no
        open holding (a liar may offer a contract the ledger cannot place, and then its
        holder would look the liar): only the caller of a roll call that adopts one that
        may be nobody's becomes one of its possible holders. In trust, it is known so."""
        held = self.holders[contract]
        if adopting:
            self.adopted[contract] = uav
        if adopting and NOBODY in held:
            self.holders[contract] = (held - {NOBODY}) | {uav}
        if trust:
            self.trusted.add(contract)

    def hear(self, message: Award | Ack) -> None:
        """An award or an answer (heard, sent, shown or relayed): see :class:`Trades`."""
        self.trades.hear(message)

    def forget_before(self, session: int) -> None:
        self.trades.forget_before(session)

    def open(self, awards: list[Award], winners: bool = False, orphans: bool = False,
             contested: bool = False) -> None:
        """Every party to ``awards`` may hold each contract they move (what a seller took
        back, kept or was paid, it alone knows), and so may nobody, with ``orphans``; the
        sellers' money, and with ``winners`` the winners', is unknown. A party's loss then
        only makes nobody a possible holder too (no trade of them narrows it). With
        ``contested``, a member's conflicting signed messages left them so."""
        parties = {u for a in awards for u in (a.winner, a.seller)} | \
            ({NOBODY} if orphans else set())
        for contract in {c for a in awards for c in (a.contract, a.swap) if c is not None}:
            self.holders[contract] = self.holders[contract] | parties
            self.sold.pop(contract, None)
            if contested:
                self.contested.add(contract)
        for award in awards:
            self.capital[award.seller] = None
            if winners:
                self.capital[award.winner] = None

    def trade(self, award: Award) -> None:
        """An accepted award moves the contract (and the swap's) and the price."""
        self.holders[award.contract] = frozenset({award.winner})
        self.trusted.discard(award.contract)
        self.contested.discard(award.contract)
        self.sold[award.contract] = award
        if award.swap is not None:
            self.holders[award.swap] = frozenset({award.seller})
            self.contested.discard(award.swap)
            self.sold[award.swap] = award
        if not award.trust:
            self.pay(award.winner, -award.price)
            self.pay(award.seller, award.price)
        for contract in (award.contract, award.swap):
            if contract is not None:
                self._unsure(contract)

    def placed(self, traded) -> None:
        """The trades of a round: a seller that placed a contract in trust with itself (the
        matching says so) holds it as its own."""
        for award in traded:
            if award.winner == award.seller:
                self.trusted.discard(award.contract)

    def abandoned(self, sellers) -> None:
        """This member abandoned a round at a view change: members that matched it before
        the notice reached them may still trade in it, by answers this member may never
        hear, so what those ``sellers`` were paid it cannot tell (a record that missed a
        receipt must not take the seller's next bid for money it does not have)."""
        self.capital.update(dict.fromkeys(sellers))

    def unfollowed(self, members, caller: int) -> None:
        """A view of a session this member had finished: it passes the view's rounds, so
        it takes in none of their announcements and hears their trades only as they come
        (nobody sends it a lost answer again). Each contract that may be nobody's may now
        be the view's caller's, which adopts the orphans (section 8), and what the view's
        sellers were paid it cannot tell."""
        self.orphans_may_be(caller)
        self.capital.update(dict.fromkeys(members))

    def orphans_may_be(self, caller: int) -> None:
        """Each contract that may be nobody's may be ``caller``'s: a roll call's caller
        whose adoptions this member did not note (section 8)."""
        for contract, held in self.holders.items():
            if NOBODY in held:
                self.holders[contract] = held | {caller}

    def pay(self, uav: int, amount: float) -> None:
        if self.capital[uav] is not None:
            self.capital[uav] += amount

    def can_pay(self, uav: int, price: float) -> bool:
        capital = self.capital[uav]
        return capital is None or price <= capital + EPSILON

    def certain(self) -> dict[int, int]:
        """Contract -> holder, for the contracts whose holder the ledger knows."""
        return {c: next(iter(h)) for c, h in self.holders.items()
                if len(h) == 1 and NOBODY not in h}

    def digest(self) -> str:
        """What two members compare to tell their ledgers agree."""
        state = (sorted((c, sorted(h)) for c, h in self.holders.items()), sorted(self.trusted),
                 sorted((u, None if v is None else round(v, 6))
                        for u, v in self.capital.items()))
        return hashlib.blake2b(repr(state).encode(), digest_size=8).hexdigest()
