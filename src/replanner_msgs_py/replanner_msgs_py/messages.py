"""The swarm's messages: frozen dataclasses carried as JSON (over std_msgs/String in ROS).

On the wire every message is one JSON object that names its ``type``, the ``schema``
version, the mission ``epoch`` it belongs to and the sender's sequence number ``seq`` (one
per transmission, strictly increasing per sender, so that a replay is recognised), plus a
``sig`` when the swarm signs its messages (see :mod:`replanner_msgs_py.auth`). An auction
is identified by its correlation id ``auction`` (``"<session>:<turn>"``, the turn being
``round * n_uavs + seller``); bid sheets, awards and acks carry it.

``decode`` is strict and bounded: anything malformed, oversized, too deep, non-finite or
out of the integer range raises one :class:`InputError` naming the field, so that a node
can log it, count it and drop it; no payload can make it raise anything else.
"""
from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass

from .schema import InputError, from_mapping

SCHEMA_VERSION = 13
MAX_BYTES = 256 * 1024
"""Largest payload decoded (a tick of 100 UAVs and 100 POIs takes a few kilobytes)."""
MAX_DIGITS = 18
"""Longest integer literal decoded; Python would otherwise parse 4,300 digits."""


@dataclass(frozen=True)
class Lot:
    """A contract on auction, with the steps at which the seller's tour would end with it
    and without it, and its reserve (None for a contract in trust)."""

    contract: int
    poi: int
    finish: float | None = None
    finish_without: float | None = None
    """Bidders price what the pair's later finish gains by the move."""
    reserve: float | None = None
    """What the contract is worth to the seller (None in trust): every member can tell
    from the bid sheets which sellers may sell, and waits for the awards of those alone."""


@dataclass(frozen=True)
class Announce:
    """A member's part of a round: it auctions ``lots`` (it will sell one at most); with no
    lots it passes the round, or (``roll``, the session's caller) calls the roll of the
    holdings. ``turn`` is ``round * n_uavs + seller``."""

    auction: str
    session: int
    turn: int
    seller: int
    lots: tuple[Lot, ...] = ()
    trust: bool = False
    """The lots are contracts in trust: each goes, for nothing, to whoever values it most."""
    roll: bool = False
    """A roll call: every member sends the caller a :class:`Claim` of what it holds."""
    stage: int = 0
    """The session's stage at this round: 0 trading, 1 rebalancing (bidders price a step
    of the pair's later finish at ``market.rebalance_price``)."""

    view: int = 0
    """The membership view the sender computed this in: the number of UAVs the world's
    tick counts as not alive (see docs/market.md, section 1)."""

    @property
    def sender(self) -> int:
        return self.seller


@dataclass(frozen=True)
class Offer:
    """One entry of a bid sheet: the bidder's price for ``seller``'s lot ``contract``, its
    own marginal value, capped by capital.

    With ``swap`` (a rebalancing stage only) the bidder offers its contract ``swap`` in
    exchange, and ``price`` is what it pays on top (negative: what it asks to be paid);
    ``finish`` and ``finish_after`` are the steps its tour ends at now and after the swap,
    so that the seller can price the pair's finish."""

    seller: int
    contract: int
    price: float
    swap: int | None = None
    finish: float | None = None
    finish_after: float | None = None


@dataclass(frozen=True)
class Bids:
    """A member's bid sheet for a round: one offer per announced lot it bids for (a lot it
    makes no offer for it passes), sent once, whatever the number of sellers."""

    auction: str
    bidder: int
    offers: tuple[Offer, ...]

    view: int = 0
    """The membership view the sender computed this in: the number of UAVs the world's
    tick counts as not alive (see docs/market.md, section 1)."""
    ledger: str = ''
    """A digest of the public record the sender convicts on at this round (its ledger, and
    what each member offered since the last trade; docs/market.md, section 13): members
    whose records agree may convict on them."""
    heard: str = ''
    """A digest of the round's announcements the sender bids on: where two members' differ,
    someone signed two versions of one (each member then relays its copies)."""
    answered: str = ''
    """A digest of the answers to the last round's awards the sender heard ('' in a view's
    first round): where two members' differ, a winner signed two answers to one award."""
    bought: tuple[str, ...] = ()
    """The sender's purchases not yet confirmed: each the award it accepted, as its seller
    signed it (docs/market.md, section 7). A member that sees another version of one of its
    own voids it: the seller sold that lot twice."""
    held: tuple[str, ...] = ()
    """How the sender came by what it offers this round (the lots it announced, the
    contracts its swaps give), where it bought one or took it in a swap: the award as
    its seller signed it, or the acceptance as the swap's winner signed it
    (docs/market.md, section 13). A member whose record missed that trade does not take
    the sender for a liar."""
    received: tuple[str, ...] = ()
    """The sender's sales since its last bid sheet, and the swaps whose contracts it holds
    (with, for one it voided, the winner's two acceptances of the round): each the
    acceptance as its winner signed it (docs/market.md, sections 7 and 13). A member whose
    record missed that answer (it heard another version, or none) does not take a bid of
    that money for a lie, and one that bought from that winner in that round voids its
    purchase."""

    @property
    def sender(self) -> int:
        return self.bidder


@dataclass(frozen=True)
class Claim:
    """A member's answer to a roll call: every contract it holds, its own and in trust."""

    auction: str
    uav: int
    auctioneer: int
    """To whom the message goes: the session's caller. DDS filters on it, so it sorts
    right after ``auction`` on the wire (Fast DDS looks at the first 255 characters)."""
    contracts: tuple[int, ...]

    view: int = 0
    """The membership view the sender computed this in: the number of UAVs the world's
    tick counts as not alive (see docs/market.md, section 1)."""

    @property
    def sender(self) -> int:
        return self.uav


@dataclass(frozen=True)
class Nudge:
    """A member still waits for what ``auctioneer`` sent about ``auction`` (an
    announcement, a bid sheet, an award, a claim or an ack): it sends it again (or, if its
    session is over, passes that round)."""

    auction: str
    uav: int
    auctioneer: int

    view: int = 0
    """The membership view the sender computed this in: the number of UAVs the world's
    tick counts as not alive (see docs/market.md, section 1)."""
    waiting: str = ''
    """What the sender waits for, when it is another member's part of a round decided on
    messages every member heard: 'bids' (a bid sheet) or 'award' ('' otherwise)."""
    heard: str = ''
    """With ``waiting``: a digest of the messages the sender decided that round by (the
    announcements, or the bid sheets). A member that decided otherwise relays its copies
    (docs/market.md, section 13)."""

    @property
    def sender(self) -> int:
        return self.uav


@dataclass(frozen=True)
class Award:
    """The seller's decision: ``winner`` None means no sale; ``swap``: the winner's
    contract the seller takes in exchange. ``gain`` (what the trade raises the pair's
    estimated utility by) and ``trust`` rank the round's awards: every member matches
    them alike, so that no UAV makes two trades in one round."""

    auction: str
    seller: int
    contract: int
    winner: int | None
    price: float
    swap: int | None = None
    gain: float = 0.0
    trust: bool = False

    view: int = 0
    """The membership view the sender computed this in: the number of UAVs the world's
    tick counts as not alive (see docs/market.md, section 1)."""

    @property
    def sender(self) -> int:
        return self.seller


@dataclass(frozen=True)
class Ack:
    """The winner confirms: it took the contract and paid ``price`` (or refused: the award
    was not matched, or stale); ``swap``: the contract it handed the seller in exchange.
    Every member hears it: each keeps a public ledger of the trades."""

    auction: str
    winner: int
    auctioneer: int
    """The seller whose award it answers."""
    contract: int
    price: float
    accepted: bool
    swap: int | None = None

    view: int = 0
    """The membership view the sender computed this in: the number of UAVs the world's
    tick counts as not alive (see docs/market.md, section 1)."""
    matching: str = ''
    """A digest of the round's matching as the winner computed it ('' if it never matched
    the round): a refusal of a trade of that very matching is a breach."""
    sold: str = ''
    """With ``matching`` 'sold' (a refusal of a purchase because the winner's own award of
    the round was accepted, and a member trades once a round): that acceptance, as its
    winner signed it (docs/market.md, section 13)."""

    @property
    def sender(self) -> int:
        return self.winner


@dataclass(frozen=True)
class Evidence:
    """Other members' signed messages of a round that ``uav`` relays, because the members'
    digests of the round disagree (docs/market.md, section 13): each is the wire text as
    its sender signed it, so that every member can compare it with the one it holds for
    the same slot. Two different signed messages for one slot convict their signer."""

    auction: str
    """``uav``'s own auction of the round."""
    uav: int
    messages: tuple[str, ...]

    view: int = 0
    """The membership view the sender computed this in: the number of UAVs the world's
    tick counts as not alive (see docs/market.md, section 1)."""

    @property
    def sender(self) -> int:
        return self.uav


@dataclass(frozen=True)
class Caught:
    """A member a UAV caught breaking the market's rules, and no longer trades with: what
    it did, and the auction whose messages show it (docs/market.md, section 13)."""

    uav: int
    offence: str
    auction: str


@dataclass(frozen=True)
class Heartbeat:
    """A UAV is alive, with its holdings for anyone watching. ``step`` is the step it last
    flew, -1 while it is not flying (before its first tick, or after the world counted it
    lost)."""

    uav: int
    step: int
    contracts: tuple[int, ...]
    capital: float
    trading: bool
    """A market session is under way: the holdings may be mid-trade."""
    caught: tuple[Caught, ...] = ()
    """The members this UAV caught breaking the rules (the world lists them)."""

    @property
    def sender(self) -> int:
        return self.uav


@dataclass(frozen=True)
class Tick:
    """The world's state at the start of ``step``: what every UAV may know of the others."""

    step: int
    roster: int
    """The step from which the current set of live UAVs holds: a market session, with a
    roll call of the holdings, runs at that step (a UAV lost during step s: s + 1)."""
    cells: tuple[tuple[int, ...], ...]
    """Each UAV's cell ``[x, y]``."""
    alive: tuple[bool, ...]
    remaining: tuple[int, ...]
    """Visits each POI still needs (none yet for a POI that has not appeared)."""
    visited: tuple[tuple[int, ...], ...]
    """The POIs each UAV's visits have counted for."""
    idle: tuple[bool, ...]
    """Each UAV's report with its last action: it had nothing to fly to."""
    done: bool
    pois: tuple[tuple[int, ...], ...] = ()
    """Each POI's cell ``[x, y]`` at this step, ``[]`` for one that has not appeared: all
    a UAV knows of the POIs (empty for a mission whose POIs never change)."""
    board: int = 0
    """The step at which a POI last appeared or moved: a market session, with a roll call,
    runs at that step."""

    @property
    def sender(self) -> int:
        return WORLD


@dataclass(frozen=True)
class ActionReport:
    """A UAV's move for ``step``, with the holdings it settled on (audited and rewarded)."""

    uav: int
    step: int
    action: int
    target: int
    """The POI the UAV flies towards, -1 for none."""
    contracts: tuple[int, ...]
    """The contracts it holds as its own: the world rewards visits to their POIs."""
    trust: tuple[int, ...]
    """Contracts it holds in trust, of lost UAVs or its own that it cannot reach (audited,
    never rewarded)."""
    idle: bool

    @property
    def sender(self) -> int:
        return self.uav


@dataclass(frozen=True)
class Control:
    """The operator starts the mission of ``epoch``, or resets it to start the next one."""

    command: str
    """'start' or 'reset'."""

    @property
    def sender(self) -> int:
        return OPERATOR


WORLD = -1
"""The sender id of the world."""
OPERATOR = -2
"""The sender id of the operator."""

Message = (Announce | Bids | Claim | Nudge | Award | Ack | Evidence | Heartbeat | Tick
           | ActionReport | Control)
MARKET_TYPES = (Announce, Bids, Claim, Nudge, Award, Ack, Evidence)
SLOTTED = (Announce, Bids, Claim, Award, Ack)
"""The market messages a member signs once for each slot, (type, auction, sender): two
different ones for a slot are a breach."""
ADDRESSED = (Claim, Nudge)
"""Messages to one UAV (field ``auctioneer``): only it, and the world that counts them,
receive them."""

TYPES: dict[str, type] = {
    'announce': Announce, 'bids': Bids, 'claim': Claim, 'nudge': Nudge, 'award': Award,
    'ack': Ack, 'evidence': Evidence, 'heartbeat': Heartbeat, 'tick': Tick, 'action': ActionReport,
    'control': Control,
}
TYPE_NAMES = {cls: name for name, cls in TYPES.items()}

# The ROS topic (relative name) each message type travels on.
TOPICS: dict[type, str] = {
    Announce: 'market/auction', Bids: 'market/bid', Claim: 'market/claim',
    Nudge: 'market/claim', Award: 'market/award', Ack: 'market/ack',
    Evidence: 'market/evidence',
    Heartbeat: 'market/heartbeat', Tick: 'world/tick', ActionReport: 'world/action',
    Control: 'world/control',
}
MARKET_TOPICS = {TOPICS[cls] for cls in MARKET_TYPES}
"""The topics of the market's sessions (heartbeats apart)."""
ADDRESSED_TOPICS = {TOPICS[cls] for cls in ADDRESSED}
assert all(cls in ADDRESSED for cls, topic in TOPICS.items() if topic in ADDRESSED_TOPICS)


@dataclass(frozen=True)
class Envelope:
    """One transmission of a message: the mission it belongs to and the sender's sequence
    number. ``signed`` tells whether a signature was checked on the way in."""

    epoch: int
    seq: int
    message: Message
    signed: bool = False
    text: str = dataclasses.field(default='', compare=False, repr=False)
    """The wire text it was decoded from ('' for one never on the wire): a member relays
    another's message as its sender signed it."""


def to_dict(envelope: Envelope) -> dict:
    return {'schema': SCHEMA_VERSION, 'epoch': envelope.epoch, 'seq': envelope.seq,
            **message_dict(envelope.message)}


def message_dict(message: Message) -> dict:
    """A message as plain data, with its ``type``."""
    body = {k: _plain(v) for k, v in dataclasses.asdict(message).items()}
    return {'type': TYPE_NAMES[type(message)], **body}


def _plain(value):
    return [_plain(v) for v in value] if isinstance(value, (tuple, list)) else value


def canonical(data: dict) -> bytes:
    """The bytes a signature covers: sorted keys, no spaces, ASCII."""
    return json.dumps(data, sort_keys=True, separators=(',', ':'),
                      allow_nan=False).encode()


def encode(envelope: Envelope, sign=None) -> str:
    """The wire text; ``sign(bytes) -> str`` adds the sender's signature."""
    data = to_dict(envelope)
    if sign is not None:
        data['sig'] = sign(canonical(data))
    return canonical(data).decode()


def decode(text: str | bytes, verify=None) -> Envelope:
    """Parse one transmission; raise :class:`InputError` naming the bad field.

    ``verify(sender, signed_bytes, signature)`` checks the signature (it raises
    InputError); without it a ``sig`` field is ignored and the envelope is unsigned.
    """
    data = parse(text)
    signature = data.pop('sig', None)
    envelope = from_dict(data)
    if verify is not None:
        _verify(envelope.message.sender, text, data, signature, verify)
    return dataclasses.replace(envelope, signed=verify is not None, text=text if isinstance(
        text, str) else text.decode('utf-8', 'replace'))


def _verify(sender: int, text: str | bytes, data: dict, signature, verify) -> None:
    if not isinstance(signature, str):
        raise InputError('message.sig', 'unsigned')
    as_sent = _without_signature(text, signature)
    try:
        verify(sender, canonical(data) if as_sent is None else as_sent, signature)
    except InputError:
        if as_sent is None:
            raise
        verify(sender, canonical(data), signature)   # a sender that does not encode canonically


def _without_signature(text: str | bytes, signature: str) -> bytes | None:
    """The transmission with its ``sig`` member cut out: for a canonical encoding these are
    the bytes that were signed, so checking them spares encoding the message again. None
    where the member cannot be cut out unambiguously."""
    raw = text.encode() if isinstance(text, str) else text
    member = b',"sig":"' + signature.encode() + b'"'
    if raw.count(b'"sig"') != 1 or raw.count(member) != 1:
        return None
    return raw.replace(member, b'', 1)


def parse(text: str | bytes) -> dict:
    """JSON with the limits above, as a dict (InputError for anything else; nesting deeper
    than any field allows is refused by the strict schema that follows)."""
    if len(text) > MAX_BYTES:
        raise InputError('message', f'larger than {MAX_BYTES} bytes')
    try:
        data = json.loads(text, parse_int=_integer, parse_constant=_no_constant)
    except InputError:
        raise
    except RecursionError:
        raise InputError('message', 'nested too deep') from None
    except (ValueError, TypeError, UnicodeDecodeError) as error:
        raise InputError('message', f'not JSON: {error}') from None
    if not isinstance(data, dict):
        raise InputError('message', 'expected a JSON object')
    return data


def _integer(text: str) -> int:
    if len(text.lstrip('-')) > MAX_DIGITS:
        raise InputError('message', f'integer of more than {MAX_DIGITS} digits')
    return int(text)


def _no_constant(name: str):
    raise InputError('message', f'{name} is not a number')


def from_dict(data) -> Envelope:
    if not isinstance(data, dict):
        raise InputError('message', 'expected a JSON object')
    schema = data.get('schema')
    if type(schema) is not int or schema != SCHEMA_VERSION:
        raise InputError('message.schema', f'expected {SCHEMA_VERSION}, got {schema!r}')
    kind = data.get('type')
    if not isinstance(kind, str) or kind not in TYPES:
        raise InputError('message.type', f'unknown message type {kind!r}')
    epoch, seq = (_counter(data.get(name), f'message.{name}') for name in ('epoch', 'seq'))
    body = {k: v for k, v in data.items() if k not in ('schema', 'type', 'epoch', 'seq')}
    message = from_mapping(TYPES[kind], body, f'message({kind})', partial=False)
    auction = getattr(message, 'auction', None)
    if auction is not None and parse_auction(auction) is None:
        raise InputError(f'message({kind}).auction', f'expected "<session>:<turn>", got '
                                                     f'{auction[:40]!r}')
    if kind == 'control' and message.command not in ('start', 'reset'):
        raise InputError('message(control).command', "expected 'start' or 'reset'")
    if kind == 'announce' and auction != auction_id(message.session, message.turn):
        raise InputError('message(announce).auction', 'does not match session and turn')
    return Envelope(epoch, seq, message)


def auction_id(session: int, turn: int) -> str:
    """The id of the auction of ``turn`` (``round * n_uavs + seller``) in ``session``."""
    return f'{session}:{turn}'


def is_for(message: Message, uav: int) -> bool:
    """A message sent to the UAVs is for ``uav``: it is addressed to it, or to nobody in
    particular and from another sender."""
    if isinstance(message, ADDRESSED):
        return message.auctioneer == uav
    return message.sender != uav


def slot(message: Message) -> tuple[str, str, int] | None:
    """The slot a signed market message fills, (type, auction, sender), None for those
    sent any number of times (nudges, relays)."""
    if not isinstance(message, SLOTTED):
        return None
    return TYPE_NAMES[type(message)], message.auction, message.sender


@functools.lru_cache(maxsize=8192)
def parse_auction(auction: str) -> tuple[int, int] | None:
    """(session, turn) of an auction id, None if it is not one."""
    session, sep, turn = auction.partition(':')
    if not sep or len(auction) > 24 or not (session.isdigit() and turn.isdigit()) \
            or not (session.isascii() and turn.isascii()):
        return None
    return int(session), int(turn)


def _counter(value, field: str) -> int:
    if type(value) is not int or value < 0:
        raise InputError(field, f'expected a non-negative integer, got {value!r}')
    return value
