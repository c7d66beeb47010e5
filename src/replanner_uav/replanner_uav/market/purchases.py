"""Confirming purchases (docs/market.md, section 7): a trade's third step.

A seller with a key can sign two awards of one lot and send each to another member; each
winner's own matching then gives it the lot, and both accept. Neither can tell from what
it heard. So a purchase is *unconfirmed* until the next round whose every bid sheet the
buyer has seen: every sheet names its sender's unconfirmed purchases, as their sellers
signed them, and a buyer that sees another version of one of its own voids it (so does a
buyer that holds two signed versions, however they came); otherwise it is confirmed.

Why no two honest members keep one lot: a sheet of a later round is sent only after its
sender answered every award of the rounds before, and a round's sheets are in only when
every member's is. Of two members that accepted two versions, take the first to confirm:
the sheets it confirmed at include the other's, sent after the other accepted; unless
the other had voided already, that sheet names its purchase, and the first would have
voided. Nothing moves before the confirmation: it comes at the sheets, before the round's
awards, and the UAVs fly only when the session is over.

A member trades once a round, so a winner with a key that signs two acceptances of one
round, or one in the round it sold in, may have given one contract twice (to two sellers'
swaps, or to a swap and its own buyer). A swap a seller takes is unconfirmed too, and
shown in its sheets while it holds the contract: at the sheets, a swap whose winner
signed another acceptance of the round is void, and so is a purchase whose seller signed
one (docs/market.md, section 7, step 5).
"""
from __future__ import annotations

from collections import Counter

from replanner_msgs_py.messages import Ack, Award, Bids, parse_auction, slot

from .checks import Terms
from .conduct import Judge
from .holdings import Holdings
from .ledger import Ledger

VOIDED = 'voided'
"""What a refusal names for the matching when the swap it offered gives a contract whose
purchase this UAV voided since, or when it voided a swap it took at the round's sheets
(its offers were made before it knew)."""


class Purchases:
    """This UAV's unconfirmed purchases: what its sheets name, and when each is confirmed
    or voided."""

    def __init__(self, terms: Terms, holdings: Holdings, judge: Judge, ledger: Ledger,
                 dropped: Counter, where=lambda: None):
        self.terms = terms
        self.holdings = holdings
        self.judge = judge
        self.ledger = ledger
        self.dropped = dropped
        self.voided: set[int] = set()
        """Contracts whose purchase this UAV voided (a swap of one it offered is refused,
        naming why)."""
        self.where = where
        """(session, round) this UAV is in (None: none)."""
        self.short: tuple[int, int] | None = None
        """(session, round) at whose sheets this UAV last voided a swap it took: its offers
        of that round were made with the swap's contract and the price, which it no
        longer has (it refuses the round's awards to it, naming why)."""

    def named(self) -> tuple[str, ...]:
        """What this UAV's bid sheet names: its unconfirmed purchases, as signed."""
        return tuple(wire for _, (_, wire) in sorted(self.holdings.unconfirmed.items()))

    def sheets_in(self, sheets: dict[int, Bids]) -> None:
        """Every bid sheet of a round is in: another member's purchase of a lot this UAV
        bought in a version of its own award voids this UAV's."""
        own = self.holdings.unconfirmed
        for bidder, sheet in sorted(sheets.items()):
            if bidder == self.terms.uav:
                continue
            for award, text in self._named_by(sheet):
                self.judge.note(award, text)
                self.ledger.hear(award)
                mine = own.get(award.auction)
                if mine is not None and mine[0] != award:
                    self._void(award.auction, (text,))
        self.proven()

    def proven(self, sheets: dict[int, Bids] | None = None) -> None:
        """Void every unconfirmed trade of this UAV's that the signed messages it holds
        (heard, relayed, or shown in ``sheets``) undo: a purchase whose seller signed
        another award of the lot naming another winner (that one may have bought it;
        versions naming this UAV or nobody leave it the only buyer: it answers an auction
        once), or an acceptance of a swap of the round that gives the contract it sold (an
        honest member trades once a round); a swap it took whose winner signed an
        acceptance of an earlier auction of the round giving the same contract (of the
        swaps that gave one contract, the first stands). Done as soon as the messages are
        in hand, so that a roll call's claims go by it too; the next sheets make sure they
        are (section 7)."""
        sheets = sheets or {}
        for auction, (award, _) in sorted(self.holdings.unconfirmed.items()):
            named = self.judge.equivocated.get(slot(award), set())
            if named - {self.terms.uav, award.seller, None}:
                self._void(auction, self.judge.versions.get(slot(award), ()))
            elif others := self._gave_too(award.seller, auction, award.contract, sheets):
                self._void(auction, tuple(others.values()),
                           'gave contract {} in a swap in the round it sold it in')
        for auction, (award, _) in sorted(self.holdings.intakes.items()):
            others = self._gave_too(award.winner, auction, award.swap, sheets)
            if any(parse_auction(a)[1] < parse_auction(auction)[1] for a in others):
                self.holdings.void_intake(auction, self.terms.contract_pois[award.contract],
                                          tuple(others.values()))
                self.voided.add(award.swap)
                self.short = self.where()
                self.judge.events.append(('warning', f'UAV {award.winner} gave contract '
                                                     f'{award.swap} in two swaps of one round '
                                                     f'(auction {auction}); the swap this UAV '
                                                     'took is void'))

    def confirm(self, sheets: dict[int, Bids]) -> None:
        """Every bid sheet of a round is in, and checked (their acceptances noted): the
        trades of this UAV's that the messages it now holds undo are void
        (:meth:`proven`); the others are confirmed."""
        self.proven(sheets)
        self.holdings.unconfirmed.clear()
        self.holdings.intakes.clear()

    def _gave_too(self, uav: int, auction: str, contract: int,
                  sheets: dict[int, Bids]) -> dict[str, str]:
        """Auction -> the acceptance, as signed, of each other swap in which ``uav`` gave
        ``contract`` in the round of ``auction`` to another seller (of its own award, this
        UAV took or refused it itself): those this UAV's judge keeps, and those the sheets
        show of a session it no longer keeps."""
        kept = self.judge.acceptances
        found = {m.auction: self.judge.text_of(m) for m, _ in kept.others(uav, auction)
                 if m.swap == contract and m.auctioneer != self.terms.uav}
        if parse_auction(auction)[0] >= self.judge.since:
            return found
        its_round = kept.round_of(uav, auction)
        for m, text in (shown for sheet in sheets.values()
                        for shown in self.judge.shown(sheet, 'received')):
            if isinstance(m, Ack) and m.accepted and m.auction != auction \
                    and m.swap == contract and m.auctioneer != self.terms.uav \
                    and kept.round_of(m.winner, m.auction) == its_round:
                found.setdefault(m.auction, text)
        return found

    def cannot_honour(self, award: Award, s) -> bool:
        """An award to this UAV it refuses naming why (``VOIDED``): of a swap of a contract
        it voided since it offered it, or of a round at whose sheets it voided a swap it
        took (either since the others may not know yet)."""
        return award.swap in self.voided or self.short == (s.id, s.round.index)

    def _named_by(self, sheet: Bids) -> list[tuple[Award, str]]:
        """The purchases a sheet names, with their texts: awards to its sender by another
        member, signed by their seller, of this mission (the others dropped and
        counted)."""
        found = []
        for text in sheet.bought:
            award = self.judge.unwrap(text, self.dropped, 'purchase named in a bid sheet')
            if award is None:
                continue
            if not isinstance(award, Award) or award.winner != sheet.bidder \
                    or award.seller == sheet.bidder:
                self.dropped['purchase named in a bid sheet that is not its sender\'s'] += 1
                continue
            found.append((award, text))
        return found

    def _void(self, auction: str, versions, why: str = 'awarded contract {} twice') -> None:
        award = self.holdings.unconfirmed[auction][0]
        swap_poi = None if award.swap is None else self.terms.contract_pois[award.swap]
        self.holdings.void(auction, swap_poi, versions)
        self.voided.add(award.contract)
        self.judge.events.append(('warning', f'UAV {award.seller} {why.format(award.contract)} '
                                             f'(auction {auction}); this UAV\'s purchase of it '
                                             'is void'))
