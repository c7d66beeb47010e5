"""The market's messages: frozen dataclasses carried as JSON (over std_msgs/String in ROS).

Every message names its ``type`` and the ``schema`` version. An auction is identified by its
correlation id ``auction`` (``"<session>:<turn>"``); offers, passes, awards and acks carry
it back. ``decode`` is strict: anything malformed raises one :class:`InputError` naming the
field, so a node can log it, count it and drop it.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from .schema import InputError, from_mapping

SCHEMA_VERSION = 2


@dataclass(frozen=True)
class Announce:
    """A seller's turn: it auctions ``contract`` (or, with ``contract`` None, passes the turn)."""

    auction: str
    session: int
    turn: int
    seller: int
    contract: int | None
    poi: int | None
    deadline: float
    """Offers later than this (seller's clock, seconds) are not considered."""
    finish: float | None = None
    """The step at which the seller's tour would end with the contract (None for orphans)."""
    finish_without: float | None = None
    """... and without it: bidders price what the pair's later finish gains by the move."""

    @property
    def sender(self) -> int:
        return self.seller


@dataclass(frozen=True)
class Offer:
    """A bidder's price for an announced contract: its own marginal value, capped by capital."""

    auction: str
    bidder: int
    price: float

    @property
    def sender(self) -> int:
        return self.bidder


@dataclass(frozen=True)
class Pass:
    """A bidder declines an auction (no positive value, already holds the POI, or broke)."""

    auction: str
    bidder: int

    @property
    def sender(self) -> int:
        return self.bidder


@dataclass(frozen=True)
class Award:
    """The seller's decision: ``winner`` None means no sale."""

    auction: str
    seller: int
    contract: int
    winner: int | None
    price: float

    @property
    def sender(self) -> int:
        return self.seller


@dataclass(frozen=True)
class Ack:
    """The winner confirms: it took the contract and paid ``price`` (or refused, if stale)."""

    auction: str
    winner: int
    seller: int
    contract: int
    price: float
    accepted: bool

    @property
    def sender(self) -> int:
        return self.winner


@dataclass(frozen=True)
class Heartbeat:
    """A UAV is alive; it carries its holdings so that anyone can audit the market. ``step``
    is the step it last flew, -1 while it is not flying (before its first tick, or after the
    world counted it lost)."""

    uav: int
    step: int
    contracts: tuple[int, ...]
    capital: float
    trading: bool
    """A market session is under way: the holdings may be mid-trade."""

    @property
    def sender(self) -> int:
        return self.uav


@dataclass(frozen=True)
class Tick:
    """The world's state at the start of ``step``: what every UAV may know of the others."""

    step: int
    cells: tuple[tuple[int, ...], ...]
    """Each UAV's cell ``[x, y]``."""
    alive: tuple[bool, ...]
    remaining: tuple[int, ...]
    """Visits each POI still needs."""
    visited: tuple[tuple[int, ...], ...]
    """The POIs each UAV's visits have counted for."""
    idle: tuple[bool, ...]
    """Each UAV's report with its last action: it had nothing to fly to."""
    done: bool

    @property
    def sender(self) -> int:
        return -1


@dataclass(frozen=True)
class ActionReport:
    """A UAV's move for ``step``, with what the world needs to score it."""

    uav: int
    step: int
    action: int
    target: int
    """The POI the UAV flies towards, -1 for none."""
    goals: tuple[int, ...]
    """The POIs the UAV would be rewarded for (its contracts, or every open POI)."""
    idle: bool

    @property
    def sender(self) -> int:
        return self.uav


Message = Announce | Offer | Pass | Award | Ack | Heartbeat | Tick | ActionReport

TYPES: dict[str, type] = {
    'announce': Announce, 'offer': Offer, 'pass': Pass, 'award': Award, 'ack': Ack,
    'heartbeat': Heartbeat, 'tick': Tick, 'action': ActionReport,
}
TYPE_NAMES = {cls: name for name, cls in TYPES.items()}

# The ROS topic (relative name) each message type travels on.
TOPICS: dict[type, str] = {
    Announce: 'market/auction', Offer: 'market/offer', Pass: 'market/offer',
    Award: 'market/award', Ack: 'market/ack', Heartbeat: 'market/heartbeat',
    Tick: 'world/tick', ActionReport: 'world/action',
}


def to_dict(message: Message) -> dict:
    body = {k: _plain(v) for k, v in dataclasses.asdict(message).items()}
    return {'schema': SCHEMA_VERSION, 'type': TYPE_NAMES[type(message)], **body}


def _plain(value):
    return [_plain(v) for v in value] if isinstance(value, (tuple, list)) else value


def encode(message: Message) -> str:
    return json.dumps(to_dict(message), separators=(',', ':'))


def decode(text: str | bytes) -> Message:
    """Parse one message; raise :class:`InputError` naming the bad field."""
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError, TypeError) as error:
        raise InputError('message', f'not JSON: {error}') from None
    return from_dict(data)


def from_dict(data) -> Message:
    if not isinstance(data, dict):
        raise InputError('message', 'expected a JSON object')
    schema = data.get('schema')
    if type(schema) is not int or schema != SCHEMA_VERSION:
        raise InputError('message.schema', f'expected {SCHEMA_VERSION}, got {schema!r}')
    kind = data.get('type')
    if not isinstance(kind, str) or kind not in TYPES:
        raise InputError('message.type', f'unknown message type {kind!r}')
    body = {k: v for k, v in data.items() if k not in ('schema', 'type')}
    return from_mapping(TYPES[kind], body, f'message({kind})', partial=False)
