"""Catching a dishonest member (docs/market.md, section 13): the rules every member checks
of every other, on the round's public messages and the public ledger. Each function
returns the breaches found; every member that decides the round on the same messages and
the same ledger finds the same, at the same point of the round. :class:`Judge` applies
them for one member, and keeps whom it caught."""
from __future__ import annotations

import heapq

from replanner_msgs_py.messages import (TYPE_NAMES, Ack, Award, Bids, Envelope, Evidence,
                                        Message, auction_id, decode, encode, parse_auction,
                                        slot)
from replanner_msgs_py.schema import InputError

from .acceptances import Acceptances
from .checks import Terms, form_problem, message_problem
from .digests import Digests, record_digest
from .handshake import answers
from .journal import Journal
from .ledger import Breach, Ledger
from .rounds import Round, Session


EQUIVOCATED = 'signed two different messages for one slot'
CAUGHT_SELLER = 'caught'
"""What a refusal names for the matching when its winner caught the seller: members catch
a liar at their own times (a relay reaches each when it does), so one may refuse what
another still counts a win; a refusal is no trade, whatever it names."""
SOLD = 'sold'
"""What a refusal names for the matching when its winner's own award of the round was
accepted (a member trades once a round); the refusal shows that acceptance (``Ack.sold``),
since the others may hold another version of it."""
NOT_THE_SELLERS = 'not the seller\'s'
"""What a refusal names when the record its winner bid on does not give the seller the
contract awarded (see :meth:`Judge.may_sell`)."""
REFUSED_UNHELD = 'award refused: the record does not give the seller the contract'
"""Under which a member counts such refusals (``dropped``): none with no liar."""
MAX_HEARD = 50_000
"""Slots whose first signed message a member keeps at most (of the latest sessions), an
equal share for each member."""


class Judge:
    """This UAV's checks of the other members' conduct, round by round, and the members it
    caught. A member caught stays a member of the session (waited for, and matched) until
    the world's signed view leaves it out: a member that abandoned the round at a view
    change never checked it, and every member must go by one membership. This UAV only
    stops trading with it: no bid for its lots, no award to it, a refusal of its awards."""

    def __init__(self, terms: Terms, ledger: Ledger, journal: Journal, events: list,
                 dropped):
        self.terms = terms
        self.ledger = ledger
        self.journal = journal
        self.events = events
        self.dropped = dropped
        """Where this UAV counts what it drops (a shown trade that does not verify)."""
        self.heard: dict[tuple, tuple[Message, str]] = {}
        """slot -> the first signed message heard for it (directly or relayed), with its
        wire text ('' off the wire), of the latest sessions."""
        self.slots: dict[int, list] = {}
        """sender -> a heap of its slots in ``heard``, farthest ahead first."""
        self.relayed = 0
        """Relays this UAV sent (none unless someone signed two versions of a message)."""
        self.verify = None
        """Checks a passed-on message's signature (``verify(sender, bytes, sig)``; None in a
        swarm that does not sign)."""
        self.epoch: int | None = None
        """The mission a signed passed-on message must belong to (None: any)."""
        self.equivocated: dict[tuple, set] = {}
        """The slots of the latest sessions for which this UAV holds two signed messages,
        with the winners their versions name (for awards)."""
        self.versions: dict[tuple, tuple[str, str]] = {}
        """The first two versions of each slot in ``equivocated``, as signed."""
        self.since = 0
        """The oldest session whose messages this UAV keeps (and compares)."""
        self.acceptances = Acceptances(terms.n_uavs)
        """The acceptances of the slots in ``heard``, by winner and round."""
        self.digests = Digests(terms, self.relay_round)
        """What this UAV decided each round by, to tell where another member's parts."""
        self._shown: dict[tuple, tuple[Bids, list]] = {}
        """(auction, bidder, field) -> a bid sheet and what it shows (:meth:`shown`), of
        the current round."""

    # -- two signed messages for one slot ---------------------------------------------------

    def note(self, message: Message, wire: str = '') -> None:
        """A signed market message of another member, heard directly or relayed: a second,
        different one for the same slot convicts its signer (both are the evidence, in
        an order every member gives them), and this UAV relays both, so that every
        member can tell."""
        key = slot(message)
        if key is None or message.sender == self.terms.uav \
                or parse_auction(message.auction)[0] < self.since:
            return      # of a session forgotten: it would crowd out the signer's slots
        if key not in self.heard and not self._room(message.sender, key):
            return
        known, known_wire = self.heard.setdefault(key, (message, wire))
        if known != message:
            self._two_versions(key, known, known_wire, message, wire)
        if isinstance(message, Ack) and message.accepted:
            self._accepted(message, wire)

    def _two_versions(self, key: tuple, known: Message, known_wire: str, message: Message,
                      wire: str) -> None:
        relayed = key in self.equivocated
        self.equivocated.setdefault(key, set()).update(
            getattr(m, 'winner', None) for m in (known, message))
        if relayed:
            return      # caught, and two versions relayed: a third shows nothing more
        pair = tuple(sorted((known, message), key=repr))
        self._convict([Breach(message.sender, EQUIVOCATED, message.auction, pair)])
        session, turn = parse_auction(message.auction)
        self.versions[key] = (self._text(known, known_wire), self._text(message, wire))
        self._relay(session, turn // self.terms.n_uavs, self.versions[key])

    def _accepted(self, ack: Ack, wire: str) -> None:
        """An acceptance (whatever else its winner signed for its slot): a second of its
        winner's in the round convicts it, and this UAV relays both (the sellers void the
        swaps they took by them: section 7)."""
        breach = self.acceptances.add(ack, wire)
        if breach is not None:
            self._convict([breach])
            texts = [self._text(m, w) for m, w in
                     (*self.acceptances.others(ack.winner, ack.auction), (ack, wire))]
            session, turn = parse_auction(ack.auction)
            self._relay(session, turn // self.terms.n_uavs, texts)

    def _room(self, sender: int, key: tuple) -> bool:
        """Room for a new slot of ``sender``'s: each member's slots are bounded; when its
        are full, its slot farthest ahead (a flood of auctions to come) gives way to a
        nearer one, so no flood can keep a member's real messages out."""
        kept = self.slots.setdefault(sender, [])
        where = parse_auction(key[1])
        if len(kept) >= MAX_HEARD // self.terms.n_uavs:
            farthest = kept[0]
            if (-farthest[0], -farthest[1]) <= where:
                return False
            heapq.heappop(kept)
            del self.heard[farthest[2]]
            self.acceptances.drop(farthest[2])
        heapq.heappush(kept, (-where[0], -where[1], key))
        return True

    def relayed_to_me(self, m: Evidence, dropped) -> None:
        """Another member's relay: each message goes through :meth:`unwrap` and is
        compared with the one this UAV holds for its slot; its awards and answers are
        public facts for the ledger."""
        for text in m.messages:
            relayed = self.unwrap(text, dropped, 'relayed')
            if relayed is not None:
                self.note(relayed, text)
                if isinstance(relayed, (Award, Ack)):
                    self.ledger.hear(relayed)

    def unwrap(self, text: str, dropped, what: str) -> Message | None:
        """A message another member passes on (:func:`unwrap`), by this UAV's roster."""
        return unwrap(self.terms, self.verify, self.epoch, text, dropped, what)

    def shown(self, sheet: Bids, field: str) -> list[tuple[Message, str]]:
        """The signed messages a bid sheet shows in ``field`` ('held' or 'received'), each
        with its text: unwrapped (its signature checked, counted if dropped) once per
        sheet, however many checks read them. The caller notes them (:meth:`note`), after
        it read what this UAV had heard for their slots before."""
        key = (sheet.auction, sheet.bidder, field)
        known = self._shown.get(key)
        if known is not None and known[0] is sheet:
            return known[1]
        what = 'sale shown in a bid sheet' if field == 'received' else \
            'trade shown in a bid sheet'
        found = [(m, text) for text in getattr(sheet, field)
                 if (m := self.unwrap(text, self.dropped, what)) is not None]
        self._shown[key] = (sheet, found)
        return found

    def relay_round(self, session: int, index: int, kinds) -> None:
        """Relay, as signed, the messages of ``kinds`` of round ``index`` this UAV heard
        from the other members (an implied announcement, never signed, is not; an answer
        is filed under its seller's auction)."""
        n = self.terms.n_uavs
        found = [self.heard[key] for u in range(n) for kind in kinds
                 for sender in (range(n) if kind is Ack else (u,))
                 if (key := (TYPE_NAMES[kind], auction_id(session, index * n + u), sender))
                 in self.heard]
        if found:
            self._relay(session, index, [self._text(m, wire) for m, wire in found])

    def _relay(self, session: int, index: int, texts) -> None:
        """One relay per round: this UAV's own auction of it, with everything it relayed
        of the round so far (sent again on nudges, like the rest of the journal)."""
        own = auction_id(session, index * self.terms.n_uavs + self.terms.uav)
        known = self.journal.get((own, Evidence))
        merged = tuple(dict.fromkeys((*(known.messages if known else ()), *texts)))
        if known is None or merged != known.messages:
            self.relayed += 1
            self.journal.send(Evidence(own, self.terms.uav, merged, self.terms.view_of(index)))

    @staticmethod
    def _text(message: Message, wire: str) -> str:
        return wire or encode(Envelope(0, 0, message))

    def text_of(self, message: Message) -> str:
        """Another member's message as this UAV heard it signed (encoded unsigned if it
        kept no wire text for it)."""
        known = self.heard.get(slot(message))
        return self._text(message, known[1] if known and known[0] == message else '')

    def forget_before(self, session: int) -> None:
        self.since = max(self.since, session)
        for key in [k for k in self.heard if parse_auction(k[1])[0] < session]:
            del self.heard[key]
        self.equivocated = {k: w for k, w in self.equivocated.items()
                            if parse_auction(k[1])[0] >= session}
        self.versions = {k: v for k, v in self.versions.items() if k in self.equivocated}
        self.acceptances.forget_before(session)
        for sender, kept in self.slots.items():
            self.slots[sender] = [k for k in kept if -k[0] >= session]
            heapq.heapify(self.slots[sender])
        self.digests.forget_before(session)

    # -- the round's public record ----------------------------------------------------------

    @property
    def caught(self) -> dict[int, Breach]:
        """The members this UAV caught, with the first breach of each (for the mission)."""
        return self.ledger.breaches

    def record(self, s: Session, r: Round) -> str:
        """Keep the record the round's checks go by (the ledger as the round starts: its
        own trades may be heard before a slow member checks it); the digest this UAV's
        bid sheet names."""
        r.record = self.ledger.snapshot()
        self._shown.clear()         # what the last round's sheets showed
        return record_digest(r.record, s)

    def announcements(self, s: Session, r: Round) -> str:
        """Every announcement of the round is in: a refusal of the last round said its
        winner had left the view, and here it is (:func:`went_on`). Returns the digest of
        the announcements, which this UAV's bid sheet names (kept for a member that
        nudges it for a sheet: :meth:`nudged`)."""
        self._convict(went_on(s, r))
        s.refused = {}
        return self.digests.announced(s, r)

    def offers(self, s: Session, r: Round) -> None:
        """Every bid sheet of the round is in: convict on its offers, on every check if
        every member's record (the digest its sheet names) agrees with this UAV's, else on
        the contracts offered only, each excused by the trade its sender's sheet shows it
        came by it in (a member that missed that trade has no record of it); the contracts
        announced are then noted offered (an adopter's, possibly held)."""
        mine = r.sheets[self.terms.uav].ledger
        r.agreed = all(sheet.ledger == mine for sheet in r.sheets.values())
        adopter = self._adopter(s, r)
        self._convict(offer_breaches(r.record, s, r, adopter,
                                     None if r.agreed else shown_in(self, r),
                                     received_in(self, r)))
        for uav, a in sorted(r.announces.items()):
            s.offered.setdefault(uav, set()).update(lot.contract for lot in a.lots)
            adopting = uav == adopter and a.trust
            for lot in a.lots:
                if adopting or self.ledger.may_hold(uav, lot.contract):
                    self.ledger.offered(uav, lot.contract, a.trust, adopting)

    def _adopter(self, s: Session, r: Round) -> int | None:
        """The caller of the roll call that opened this view, in its first trading round
        (it may offer in trust what may be nobody's), or None."""
        return min(r.members) if s.roll and \
            r.index == self.terms.first_round(r.view) + 1 else None

    def may_sell(self, s: Session, r: Round, award: Award) -> bool:
        """The record this UAV bid on lets the seller hold the contract it awards (where
        records differ, a roll call's caller may also sell what it adopted: the claims
        it adopted by may contradict a record). A winner accepts nothing else: the record
        keeps every possible holder, so an honest seller is never refused so."""
        if r.record is None:
            return True
        adopting = award.seller == self._adopter(s, r) and award.trust
        if not r.agreed and (adopting or r.record.adopted.get(award.contract) == award.seller):
            return True     # adopted by the claims, which a record may contradict
        return r.record.may_hold(award.seller, award.contract, adopting)

    def answers(self, s: Session, r: Round, awarded: list[Award]) -> None:
        """Every award of the round is answered (the refusals that say their winner never
        matched it are checked in the next round: :func:`went_on`)."""
        s.refused = unmatched_refusals(r, awarded)
        # Records need not agree: an honest winner refuses a trade of the matching only
        # naming why (``_answer`` in phases), never naming the matching itself.
        self._convict(answer_breaches(r, awarded, r.matching, set(self.caught),
                                      lambda ack: sale_shown(self, r, ack)))

    def _convict(self, breaches: list[Breach]) -> None:
        for breach in breaches:
            if breach.uav == self.terms.uav or breach.uav in self.caught:
                continue
            self.caught[breach.uav] = breach
            self.events.append(('warning', f'UAV {breach.uav} {breach.offence} (auction '
                                           f'{breach.auction}); trading without it'))
            self._relay_evidence(breach)

    def _relay_evidence(self, breach: Breach) -> None:
        """Relay what the caught member signed of the evidence, at once: where it sent this
        UAV alone one version (an acceptance to its seller only, say), the others hold
        another, and must not have to wait for a round the liar can hold up to see both."""
        texts = [self.text_of(m) for m in breach.evidence if m.sender == breach.uav]
        if texts:
            session, turn = parse_auction(breach.auction)
            self._relay(session, turn // self.terms.n_uavs, texts)


def unwrap(terms: Terms, verify, epoch: int | None, text: str, dropped,
       what: str) -> Message | None:
    """A message another member passes on as its sender signed it: verified against the
    roster (``verify``, None in a swarm that does not sign), of this mission (``epoch``),
    with the checks any message gets; None (dropped and counted, as ``what``) otherwise.
    A relay inside one is not checked further."""
    try:
        envelope = decode(text, verify)
    except InputError:
        dropped[f'{what} message that does not decode or verify'] += 1
        return None
    message = envelope.message
    if envelope.signed and epoch is not None and envelope.epoch != epoch:
        dropped[f'{what} message of another mission'] += 1
        return None
    problem = '' if isinstance(message, Evidence) else \
        message_problem(terms, message) or form_problem(terms, message)
    if problem:
        dropped[f'{what} {problem}'] += 1
        return None
    return message


def offer_breaches(ledger: Ledger, s: Session, r: Round, adopter: int | None,
                   shown=None, received=None) -> list[Breach]:
    """With every announcement and bid sheet of the round in: a member that offers a
    contract the ledger does not give it (``adopter``: the caller of the roll call that
    opened this view, in its first round, may take what may be nobody's), offers one
    again before a trade, bids more money than the ledger gives it, or offers a swap of a
    contract it does not hold. ``shown`` (the members' records differ; None if they
    agree): (member, contract) -> its sheet shows a trade it came by the contract in; then
    only the contracts offered are checked, and a roll call's caller is excused what it
    adopted (what a member offered since the last trade only its own record could
    tell). ``received``: member -> the money its sheet shows it was paid that the ledger
    may not count (:func:`received_in`)."""
    agreed, received = shown is None, received or {}

    def unheld(uav: int, contract: int, adopting: bool = False) -> bool:
        if ledger.may_hold(uav, contract, adopting) or agreed:
            return not ledger.may_hold(uav, contract, adopting)
        # An adoption goes by the members' claims, which a record that missed a trade
        # may contradict: the caller's adoptions are excused, as the trades shown are.
        return not (adopting or ledger.adopted.get(contract) == uav or shown(uav, contract))
    found = []
    for uav, a in sorted(r.announces.items()):
        if uav in r.implied:
            continue    # signed by nobody: a sale its matching left out may have moved a lot
        for lot in a.lots:
            if unheld(uav, lot.contract, adopting=uav == adopter and a.trust):
                found.append(Breach(uav, 'offered a contract it does not hold', a.auction,
                                    (a,)))
                break
            if agreed and lot.contract in s.offered.get(uav, ()):
                found.append(Breach(uav, 'offered a contract again before a trade',
                                    a.auction, (a,)))
                break
    trust = {u for u, a in r.announces.items() if a.trust}
    for bidder, sheet in sorted(r.sheets.items()):
        for o in sheet.offers:
            if o.swap is not None and unheld(bidder, o.swap):
                found.append(Breach(bidder, 'offered a swap of a contract it does not hold',
                                    sheet.auction, (sheet,)))
                break
            # Money is checked however records differ: what the record may have missed
            # the sheet shows (``received``), or the record no longer tells (None).
            paid = received.get(bidder, 0.0)
            if o.seller not in trust and not ledger.can_pay(bidder, o.price - paid):
                found.append(Breach(bidder, 'offered more money than it has', sheet.auction,
                                    (sheet,)))
                break
    return _first_each(found)


def answer_breaches(r: Round, awards: list[Award], mine: str, caught,
                    sale_shown=lambda ack: False) -> list[Breach]:
    """With every award of the round answered: a winner that answered by the same matching
    as this member (``mine``: its digest) and refused a trade of it carrying its own
    offer's terms (an honest winner always accepts one: its offers were capped by its
    capital and priced on its tour at the start of the round), unless its own award was
    accepted or the seller is one this member ``caught`` (every member that checks this
    round caught the round's offenders alike; a winner that caught the seller earlier made
    it no offer); or accepted an award the matching does not give it. A refusal naming
    ``sold`` counts as naming the matching unless ``sale_shown(ack)``: it shows its
    winner's own award of the round accepted."""
    found = []
    sold = {a.seller for a in awards if (ack := r.acks.get(a.seller)) and ack.accepted}
    for award in awards:
        ack = r.acks.get(award.seller)
        if ack is None or ack.matching != mine and not (ack.matching == SOLD
                                                        and not sale_shown(ack)):
            continue
        matched = r.matched.get(award.seller) == award
        if matched and not ack.accepted and award.winner not in sold \
                and award.seller not in caught and _own_terms(r, award):
            found.append(Breach(award.winner, 'refused an award it won', award.auction,
                                (award, ack, r.sheets[award.winner])))
        elif not matched and ack.accepted:
            found.append(Breach(award.winner, 'accepted an award the matching does not give '
                                'it', award.auction, (award, ack)))
    return _first_each(found)


def unmatched_refusals(r: Round, awards: list[Award]) -> dict:
    """Winner -> (award, refusal) for the trades of the matching refused by a winner that
    says it never matched the round (an honest winner does so only when a view change
    made it abandon the round: it then trades in the new view only)."""
    return {a.winner: (a, ack) for a in awards if r.matched.get(a.seller) == a
            and (ack := r.acks.get(a.seller)) is not None and not ack.accepted
            and ack.matching == ''}


def went_on(s: Session, r: Round) -> list[Breach]:
    """A member that refused a trade as if it had abandoned the round, and then announced
    in that round's view: the refusal was a lie (a trade's parties are never implied,
    so the announcement is its own, signed)."""
    return [Breach(uav, 'refused an award it won, as if it had left the view', award.auction,
                   (award, ack, r.announces[uav]))
            for uav, (award, ack) in sorted(s.refused.items())
            if award.view == r.view and uav in r.announces]


def sale_shown(judge: Judge, r: Round, ack: Ack) -> bool:
    """A refusal naming ``sold`` shows an acceptance, signed by its winner, of the
    refuser's own award of the round (compared with the version ``judge``'s UAV holds: a
    winner that signed two answers is caught so)."""
    m = judge.unwrap(ack.sold, judge.dropped, 'sale shown in a refusal') if ack.sold else None
    if m is None:
        return False
    judge.note(m, ack.sold)
    own = r.awards.get(ack.winner)
    return isinstance(m, Ack) and m.accepted and own is not None and answers(m, own)


def shown_in(judge: Judge, r: Round):
    """(member, contract) -> True if the member's sheet of the round shows a signed
    message it came by the contract, or kept it, by: an award of it to the member,
    signed by its seller, that ``judge``'s UAV did not hear the member refuse; or an
    answer, signed by its winner, accepting a swap that gives it to the member, or
    refusing the member's award of it. Read only for what the record denies; each message
    shown is compared with the one the judge holds for its slot (a winner that signed two
    answers is caught); or an award to the member of a swap that gave the contract away,
    another version of which names another winner (the member voided that purchase, and
    has the contract back: section 7), or whose seller signed an acceptance of a swap of
    the round that gave the contract it sold (the member voided that purchase too); or an
    acceptance, signed by its winner, of the member's sale of it, when that winner gave
    the swap's contract in another swap of the round (the member voided the swap it
    took, and has the contract back)."""
    def refused(award: Award) -> bool:      # a winner answers an auction once
        known = judge.heard.get((TYPE_NAMES[Ack], award.auction, award.winner))
        return known is not None and not known[0].accepted

    def voided(award: Award, uav: int) -> bool:    # another version names another winner
        return bool(judge.equivocated.get(slot(award), set()) - {uav, award.seller, None})

    def twice(ack: Ack) -> bool:        # its winner gave the swap's contract twice
        return any(m.swap == ack.swap for m, _ in judge.acceptances.others(ack.winner,
                                                                            ack.auction))

    def gave_too(award: Award) -> bool:     # its seller gave the contract in a swap too
        return any(m.swap == award.contract
                   for m, _ in judge.acceptances.others(award.seller, award.auction))

    def shown(uav: int, contract: int) -> bool:
        sheet = r.sheets.get(uav)
        messages = []
        for m, text in judge.shown(sheet, 'held') if sheet is not None else ():
            judge.note(m, text)
            messages.append(m)
        return any(_shows(m, uav, contract) and not (isinstance(m, Award) and refused(m))
                   or isinstance(m, Award) and _gave(m, uav, contract)
                   and (voided(m, uav) or gave_too(m))
                   or isinstance(m, Ack) and _sold(m, uav, contract) and twice(m)
                   for m in messages)
    return shown


def received_in(judge: Judge, r: Round) -> dict[int, float]:
    """Member -> what the sales its sheet of the round shows (``Bids.received``) paid it,
    of those whose acceptance ``judge``'s UAV had not heard: a winner may have sent the
    seller alone its acceptance, and the others another answer. Each acceptance shown is
    compared with the answer the judge holds for its slot (a winner that signed two is
    caught) and goes into the ledger (which then forgets the money of both parties). Only
    once each, and only of the sessions the judge keeps: it would take a replay of an
    older one for new. Also what a purchase its sheet shows voided paid back
    (:func:`_refunded`)."""
    paid = {}
    for uav, sheet in sorted(r.sheets.items()):
        counted = set()
        for m, text in judge.shown(sheet, 'received'):
            key = slot(m) if isinstance(m, Ack) else None
            if key is None or not m.accepted or m.auctioneer != uav or m.winner == uav \
                    or key in counted or parse_auction(m.auction)[0] < judge.since:
                continue
            counted.add(key)
            judge.note(m, text)
            judge.ledger.hear(m)
            # Its own answers the judge's UAV knows; a price the seller paid on top of a
            # swap, a record that missed it counts in its favour. A sale the judge heard
            # after the round's record was taken is one that record missed too.
            if (m.auction, m.winner) not in r.record.entered and m.winner != judge.terms.uav:
                paid[uav] = paid.get(uav, 0.0) + max(m.price, 0.0)
        for award in _refunded(judge, uav, sheet):
            paid[uav] = paid.get(uav, 0.0) + max(award.price, 0.0)
    return paid


def _refunded(judge: Judge, uav: int, sheet: Bids) -> list[Award]:
    """The purchases a member's sheet shows it voided because their seller gave the
    contract in a swap of the same round too (section 7): each award as its seller signed
    it, shown with that acceptance (``Bids.held``); the price came back."""
    messages = judge.shown(sheet, 'held')
    for m, text in messages:
        judge.note(m, text)
    return list({m.auction: m for m, _ in messages if isinstance(m, Award)
                 and m.winner == uav and m.seller != uav
                 and any(a.swap == m.contract
                         for a, _ in judge.acceptances.others(m.seller, m.auction))}.values())


def _shows(m: Message | None, uav: int, contract: int) -> bool:
    """``m``, signed by another member, shows how ``uav`` came by ``contract`` or kept it
    (see :func:`shown_in`)."""
    if isinstance(m, Award):
        return (m.winner, m.contract) == (uav, contract) and m.seller != uav
    if isinstance(m, Ack) and m.auctioneer == uav and m.winner != uav:
        return m.swap == contract if m.accepted else m.contract == contract
    return False


def _sold(ack: Ack, uav: int, contract: int) -> bool:
    """In ``ack`` (signed by another member), ``uav``'s sale of ``contract`` was accepted:
    it has it back if it voided the swap it took by it."""
    return ack.accepted and (ack.auctioneer, ack.contract) == (uav, contract) \
        and ack.winner != uav


def _gave(award: Award, uav: int, contract: int) -> bool:
    """In ``award`` (signed by another member), ``uav`` bought and gave ``contract`` in
    exchange: it has it back if it voided that purchase."""
    return (award.winner, award.swap) == (uav, contract) and award.seller != uav


def _own_terms(r: Round, award: Award) -> bool:
    sheet = r.sheets.get(award.winner)
    offer = next((o for o in getattr(sheet, 'offers', ()) if (o.seller, o.contract)
                  == (award.seller, award.contract)), None)
    return offer is not None and award.swap == offer.swap \
        and (award.trust or award.price == offer.price)


def _first_each(found: list[Breach]) -> list[Breach]:
    first: dict[int, Breach] = {}
    for breach in found:
        first.setdefault(breach.uav, breach)
    return list(first.values())
