"""Where two members' decisions of a round part (docs/market.md, section 13): the digests
a member's bid sheets, nudges and answers name of what it decided by, and the relays a
member sends when another's differ from its own (so every member holds what a liar signed
each way). Nothing here convicts: the relays do, through :class:`.conduct.Judge`."""
from __future__ import annotations

import hashlib

from replanner_msgs_py.messages import Ack, Announce, Award, Bids, parse_auction

from .checks import Terms
from .ledger import Ledger
from .rounds import Phase, Round, Session


class Digests:
    """What this UAV decided each round by, and the relays that differences call for."""

    def __init__(self, terms: Terms, relay_round):
        self.terms = terms
        self.relay_round = relay_round
        """``relay_round(session, index, kinds)``: the judge's relay of a round's messages."""
        self.matchings: dict[tuple[int, int], str] = {}
        """(session, round) -> the digest of this UAV's matching of it."""
        self.decided: dict[tuple[int, int, str], str] = {}
        """(session, round, 'bids' or 'award') -> the digest of the messages this UAV
        decided its bid sheet (the announcements) or who awards (the sheets) by."""

    def forget_before(self, session: int) -> None:
        for kept in (self.matchings, self.decided):
            for key in [k for k in kept if k[0] < session]:
                del kept[key]

    def announced(self, s: Session, r: Round) -> str:
        """Every announcement of the round is in: their digest, which this UAV's bid sheet
        names (kept for a member that nudges it for a sheet: :meth:`nudged`)."""
        self.decided[(s.id, r.index, 'bids')] = heard = heard_digest(r.announces)
        return heard

    def compare_sheets(self, s: Session, r: Round, sheets=None) -> None:
        """Bid sheets of the round (by default every one in so far), once this UAV's own
        is made: one that names other announcements than this UAV's makes it relay the
        round's announcements, one that names other answers to the last round's awards
        relays those awards and answers. At once, not once every sheet is in: a member
        whose sheet never comes (a liar whose state parted from the others') must not
        keep the evidence from the members that wait for it."""
        mine = r.sheets.get(self.terms.uav)
        if mine is None:
            return
        sheets = list(r.sheets.values() if sheets is None else sheets)
        if _differ(mine, sheets, 'heard'):
            self.relay_round(s.id, r.index, (Announce,))
        if _differ(mine, sheets, 'answered'):
            self.relay_round(s.id, r.index - 1, (Award, Ack))

    def sheets_in(self, s: Session, r: Round) -> None:
        """Every bid sheet of the round is in: keep their digest, for a member that nudges
        this UAV for an award."""
        self.decided[(s.id, r.index, 'award')] = heard_digest(r.sheets)

    def decided_by(self, s: Session, r: Round) -> tuple[str, str]:
        """What this UAV, waiting in the round's phase, waits for (a sheet or an award),
        and the digest of what it decided that by (the announcements, or the sheets), for
        its nudges to name ('', '' in the other phases)."""
        waiting = {Phase.COLLECT: 'bids', Phase.AWARDS: 'award'}.get(r.phase, '')
        return waiting, self.decided.get((s.id, r.index, waiting), '')

    def nudged(self, m, session: int, index: int) -> None:
        """A member waits for this UAV's sheet or award of a round, having decided it on
        messages whose digest it names: if this UAV decided that part otherwise, relay
        what it decided by (it waits for what this UAV will never send): the round's
        announcements and the last round's answers, or the round's sheets."""
        mine = self.decided.get((session, index, m.waiting))
        if mine is not None and mine != m.heard and m.waiting == 'bids':
            self.relay_round(session, index, (Announce,))
            # and the answers the implied announcements follow from (a winner may have
            # signed two: then the members tell two rounds with and without a trade)
            self.relay_round(session, index - 1, (Award, Ack))
        elif mine is not None and mine != m.heard:
            self.relay_round(session, index, (Bids,))

    def matched(self, s: Session, r: Round) -> None:
        """This UAV matched the round: the digest its answers name, kept to compare with
        every answer heard of the round, however late (:meth:`answer_heard`)."""
        r.matching = self.matchings[(s.id, r.index)] = matching_digest(r.matched)

    def answer_heard(self, ack: Ack) -> None:
        """An answer that names another matching of a round this UAV matched: relay the
        round's bid sheets and awards."""
        session, turn = parse_auction(ack.auction)
        index = turn // self.terms.n_uavs
        mine = self.matchings.get((session, index))
        if mine is not None and ack.matching not in ('', mine):
            self.relay_round(session, index, (Bids, Award))

    def implied_contradicted(self, s: Session, r: Round) -> None:
        """A member's signed announcement contradicts the one this UAV implied for it from
        the last round: they decided that round on different messages; relay them."""
        self.relay_round(s.id, r.index - 1, (Announce, Bids, Award))


def _differ(mine: Bids, sheets, digest: str) -> bool:
    """One of ``sheets`` names another ``digest`` than this UAV's sheet ``mine`` (''
    names none: a member whose session is over passes a round so)."""
    own = getattr(mine, digest)
    return bool(own) and any(getattr(sheet, digest) not in ('', own) for sheet in sheets)


def heard_digest(messages: dict) -> str:
    """What a member names of the messages of a round it decided by (sender -> message)."""
    return digest(sorted(messages.items()))


def answers_digest(previous: Round | None, r: Round) -> str:
    """The digest of the answers to the last round's awards, which a member's sheet names
    ('' in a view's first round)."""
    if previous is None or previous.view != r.view or previous.matched is None:
        return ''
    return heard_digest({u: a for u, a in previous.acks.items() if u in previous.awarding})


def digest(items) -> str:
    return hashlib.blake2b(repr(items).encode(), digest_size=8).hexdigest()


def record_digest(ledger: Ledger, s: Session) -> str:
    """What a bid sheet names of the public record its sender convicts on: the ledger,
    and what each member offered since the last trade (members whose matchings differed
    differ there, and then convict nobody)."""
    return digest((ledger.digest(), sorted((u, sorted(c)) for u, c in s.offered.items())))


def matching_digest(matched: dict) -> str:
    """What a winner's ack names of the matching it answered by."""
    return digest(sorted((seller, a.auction, a.contract, a.winner) for seller, a
                         in matched.items()))
