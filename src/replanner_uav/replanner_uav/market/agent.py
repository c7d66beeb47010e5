"""One UAV's side of the market (docs/market.md): what it does with each message and with
the clock. Section 1 (views: which messages wait, which are late, what a view change does)
and section 9 (nudges) live here; the round's phases in :mod:`.phases`, the handshake in
:mod:`.handshake`, the holdings in :mod:`.holdings`."""
from __future__ import annotations

from collections import Counter, deque
from typing import Protocol

from replanner_msgs_py.messages import Ack, Award, Evidence, Message, Nudge, is_for, parse_auction

from ..config import MarketConfig
from . import checks
from .checks import Terms
from .handshake import Handshake
from .holdings import Holdings
from .journal import Journal
from .ledger import Ledger
from .nudges import NudgeAnswers
from .phases import Rounds
from .rounds import UNMATCHED, Phase, Session, unanswered

MAX_PENDING = 1000
"""Messages kept waiting for their round or view at most (a flood of future ones cannot
grow memory)."""
RETRY_CAP = 4
"""The re-send interval doubles up to this many times ``market.retry_interval``."""


class Bus(Protocol):
    def publish(self, message: Message) -> None: ...


class MarketAgent:
    """One UAV's side of the market."""

    def __init__(self, uav: int, n_uavs: int, holdings: Holdings, config: MarketConfig,
                 bus: Bus, contract_pois, horizon: int, verify=None):
        self.uav = uav
        self.n_uavs = n_uavs
        self.terms = Terms(uav, n_uavs, tuple(contract_pois), horizon, config)
        self.contract_pois = self.terms.contract_pois
        self.config = config
        self.holdings = holdings
        self.bus = bus
        self.sent: Counter = Counter()
        self.dropped: Counter = Counter()
        """Messages dropped, by reason."""
        self.events: list[tuple[str, str]] = []
        """(level, text) for the node's log."""
        self.journal = Journal(config.retry_interval, self._publish)
        self.handshake = Handshake(self.terms, holdings, self.journal, self.dropped)
        self.ledger = Ledger(n_uavs, self.contract_pois, config.capital)
        self.rounds = Rounds(self.terms, holdings, self.journal, self.handshake, self.ledger,
                             self.events, self.dropped)
        self.nudged = NudgeAnswers(self.terms, self.journal, self.rounds, holdings)
        self.pending: deque = deque(maxlen=MAX_PENDING)
        self.suspicions = 0
        """Members this UAV waited for ``market.offer_timeout`` in silence (logged)."""
        self.nudges = 0
        self.verify = verify

    # -- what others read ------------------------------------------------------------------

    wallet = property(lambda self: self.holdings)
    valuer = property(lambda self: self.holdings.valuer)
    trust = property(lambda self: self.holdings.trust)
    escrow = property(lambda self: self.holdings.escrow)
    paid = property(lambda self: self.holdings.paid)
    received = property(lambda self: self.holdings.received)
    trades = property(lambda self: self.handshake.trades)
    placements = property(lambda self: self.handshake.placements)
    placed_value = property(lambda self: self.handshake.placed_value)
    resent = property(lambda self: self.journal.resent + self.nudges)
    auctions = property(lambda self: self.rounds.auctions)
    stale_implied = property(lambda self: self.rounds.stale_implied)
    active = property(lambda self: self.rounds.active)
    breaches = property(lambda self: self.ledger.breaches)

    # What a message another member passes on (relayed, or a purchase its sheet names) is
    # checked by: the roster's signature check (None: a swarm that does not sign) and
    # the mission it must belong to (None: any); the judge keeps them.
    verify = property(lambda self: self.rounds.judge.verify,
                      lambda self, verify: setattr(self.rounds.judge, 'verify', verify))
    epoch = property(lambda self: self.rounds.judge.epoch,
                     lambda self, epoch: setattr(self.rounds.judge, 'epoch', epoch))

    @property
    def session(self) -> Session | None:
        return self.rounds.session

    @property
    def progress(self) -> tuple:
        """Where this UAV's session stands (the in-process network tells a stall by it)."""
        s = self.session
        if s is None:
            return ()
        return s.id, s.done, s.round.index, s.round.phase, len(self.handshake.open)

    # -- session control (section 1) -------------------------------------------------------

    def begin(self, session: int, members, now: float, remaining=(), roll: bool = False,
              adopt=None, view: int = 0, live=None, visited=()) -> None:
        """Start session ``session`` among ``members`` in ``view``; with ``roll``, the caller
        takes the contracts nobody holds into trust (of the POIs ``adopt`` only, when given:
        a group that is not the whole swarm knows only that nobody held a new POI's).
        ``live`` (the world's live UAVs, by default the members) and ``visited`` (the POIs
        each UAV's visits counted for) keep the public ledger. Members this UAV caught
        breaking the rules are members still, until the world leaves them out (section 13)."""
        members = set(members) | {self.uav}
        self.ledger.begin(members, members if live is None else live, remaining, visited)
        self.rounds.session = Session(session, members, tuple(remaining),
                                      view, roll, None if adopt is None else frozenset(adopt))
        self._entrust_unservable()
        self.journal.forget_before(session - 1)
        self.ledger.forget_before(session - 1)
        self.rounds.judge.forget_before(session - 1)
        self.handshake.outcome.clear()
        self.rounds.open(now)
        self.rounds.advance(now)
        self._drain(now)

    def _entrust_unservable(self) -> None:
        """Contracts whose POI this UAV's table cannot reach within the mission go into its
        trust: no price makes selling them a loss, and someone must fly there."""
        for contract, poi in sorted(self.holdings.contracts.items()):
            if not self.valuer.can_serve(poi):
                self.holdings.entrust(contract)
                self.events.append(('info', f'contract {contract} (POI {poi}): this UAV '
                                            'cannot reach it in time; auctioning it'))

    def release(self) -> None:
        """The world counts this UAV lost: whatever it held is the others' to re-place."""
        self.holdings.release()
        self.handshake.open.clear()
        self.rounds.session = None
        self.pending.clear()

    def lose(self, uavs, now: float, view: int | None = None) -> None:
        """The world's signed notice that ``uavs`` are lost (``view``: its count of UAVs not
        alive; by default one more per UAV not yet known lost). Awards to them come back;
        the session moves to the new view, abandoning a round not yet matched; the ledger
        opens what this UAV may now never hear (docs/market.md, section 13)."""
        s = self.session
        if s is None:
            return
        lost = set(uavs) - {self.uav}
        self.handshake.winners_lost(lost)
        if set(lost) - s.lost and self._may_miss_adoptions():
            self.ledger.orphans_may_be(min(s.members))     # before the new loss's orphans
        self.ledger.lose(lost - s.lost)
        new_view = s.view + len(lost - s.lost) if view is None else view
        s.lost |= lost
        if new_view > s.view:
            s.view = new_view
            s.members -= lost
            if s.done:
                self.ledger.unfollowed(s.members - {self.uav}, min(s.members))
            elif s.round.phase in UNMATCHED:
                if self.uav in s.round.sheets:      # else nobody can match the round
                    self.ledger.abandoned(s.round.members - {self.uav} - set(s.round.acks))
                self.rounds.abandon(now)
        self.rounds.advance(now)
        self._drain(now)

    def _may_miss_adoptions(self) -> bool:
        """A view change now may leave this UAV without the adoptions of its view's roll
        call (noted when the first trading round's sheets are in): the caller may then
        hold any contract that may be nobody's, as after a view it did not follow."""
        s = self.session
        adopting = self.terms.first_round(s.view) + 1
        return s.roll and not s.done and (s.round.index < adopting or (
            s.round.index == adopting and s.round.phase in (Phase.ANNOUNCE, Phase.COLLECT)))

    # -- the clock -------------------------------------------------------------------------

    def tick(self, now: float) -> None:
        """Ask again for what is missing, and report members silent for too long. No
        deadline moves a contract or ends a round (section 12)."""
        if not self.active:
            return
        s = self.session
        self._suspect(now)
        if now >= s.retry_at:
            self._retry(now)
        self._drain(now)

    def _suspect(self, now: float) -> None:
        s = self.session
        for peer in sorted(self.rounds.waiting_for() - s.suspected):
            if now - max(s.heard.get(peer, s.started), s.started) >= self.config.offer_timeout:
                s.suspected.add(peer)
                self.suspicions += 1
                self.events.append(('warning', f'session {s.id} round {s.round.index}: UAV '
                                               f'{peer} silent for {self.config.offer_timeout}'
                                               f' s ({s.round.phase}); still waiting'))

    def _retry(self, now: float) -> None:
        """Nudge every member this UAV still waits for; send open awards again."""
        s, r = self.session, self.session.round
        if r.phase in (Phase.SETTLE, Phase.ABANDONED):
            self.handshake.resend(now)      # the award itself asks for its answer
            if r.phase is Phase.SETTLE:
                for award in unanswered(s, self.uav):
                    self.nudges += 1
                    self._publish(Nudge(award.auction, self.uav, award.winner, r.view))
        else:
            waiting, heard = self.rounds.judge.digests.decided_by(s, r)
            for peer in sorted(self.rounds.waiting_for()):
                owner = self.uav if r.phase is Phase.ROLL else peer
                self.nudges += 1
                self._publish(Nudge(self.rounds.auction(r.index, owner), self.uav, peer, r.view,
                                    waiting, heard))
        s.retry_gap = min(2 * s.retry_gap, RETRY_CAP * self.config.retry_interval)
        s.retry_at = now + s.retry_gap

    # -- messages --------------------------------------------------------------------------

    def on_message(self, message: Message, now: float, wire: str = '') -> None:
        """Handle one market message (``wire``: its text as signed, '' off the wire).
        Topics need not keep causal order between them, so a message ahead of this UAV's
        state (a later round, a newer view, the next session) waits in a buffer until the
        state it needs. Every signed message is compared with any other for its slot
        (section 13)."""
        if not is_for(message, self.uav):
            return      # a middleware that cannot filter delivers what is for another UAV
        problem = checks.message_problem(self.terms, message)
        if problem:
            self.dropped[problem] += 1
            return
        where = parse_auction(message.auction)
        if self.session is not None and where[0] == self.session.id:
            self.session.heard[message.sender] = now
        if isinstance(message, Evidence):
            self.rounds.judge.relayed_to_me(message, self.dropped)
            self.rounds.purchases.proven()
            return
        if not checks.form_problem(self.terms, message):
            self.rounds.judge.note(message, wire)
            self.rounds.purchases.proven()
        if isinstance(message, Ack):
            self.rounds.judge.digests.answer_heard(message)
        if isinstance(message, (Award, Ack)):
            self.ledger.hear(message)
        before = self._where()
        if self._try(message, now) == 'wait':
            if len(self.pending) == MAX_PENDING:
                self.dropped['waiting messages beyond the buffer'] += 1
            self.pending.append(message)
        elif self._where() != before:
            self._drain(now)

    def _where(self) -> tuple:
        """Where the session stands, its view included: what a waiting message waits for."""
        return self.progress and (*self.progress, self.session.view)

    def _drain(self, now: float) -> None:
        """Try the waiting messages again while the state moves on."""
        where = None
        while self.pending and where != self._where():
            where = self._where()
            waiting = [m for m in self.pending if self._try(m, now) == 'wait']
            self.pending = deque(waiting, maxlen=MAX_PENDING)

    def _try(self, message: Message, now: float) -> str:
        """'done' (taken or dropped) or 'wait' (it is ahead of this UAV's state)."""
        session, turn = parse_auction(message.auction)
        index, s = turn // self.n_uavs, self.session
        if s is not None and isinstance(message, Nudge):
            self.nudged.answer(message, session, index, now)
            return 'done'
        if isinstance(message, Ack):
            return self.rounds.on_ack(message, session, index, now)
        if s is None or session > s.id:
            return 'wait'
        # Round indices are numbered by view (docs/market.md, section 1): a later index is
        # a later round or a newer view, an earlier one a round this UAV is done with.
        if session < s.id or s.done or index < s.round.index:
            self._answer_late(message, now)
        elif index > s.round.index or self.rounds.intake.early(s.round, message):
            return 'wait'
        elif message.sender not in s.round.members:
            self.dropped['not a member of the session'] += 1
        else:
            self.rounds.take(message, now)
        return 'done'

    def _answer_late(self, message: Message, now: float) -> None:
        """A message about a round this UAV will never decide (over, abandoned, or of an
        older view): an award to it is answered (again, or refused); the rest is dropped,
        counted when it is of an older view."""
        if isinstance(message, Award) and message.winner == self.uav:
            self.handshake.answer_late(message, now)
        elif self.session is not None and message.view < self.session.view:
            self.dropped['older view'] += 1

    def _publish(self, message: Message) -> None:
        if isinstance(message, (Award, Ack)):
            self.ledger.hear(message)
        self.sent[type(message).__name__.lower()] += 1
        self.bus.publish(message)

