"""The swarm's messages: exact round trips, strict and bounded decoding of anything else."""
import json

import pytest
from hypothesis import given, settings, strategies as st

from replanner_msgs_py.messages import (SCHEMA_VERSION, TOPICS, TYPES, Ack, ActionReport,
                                        Announce, Award, Bids, Claim, Envelope, Heartbeat,
                                        Lot, Nudge, Offer, Tick, decode, encode)
from replanner_msgs_py.schema import InputError

EXAMPLES = [
    Announce('3:7', 3, 7, 2, (Lot(11, 4, 40.0, 33.0), Lot(3, 1, 40.0, 38.0))),
    Announce('3:8', 3, 8, 0),
    Announce('3:9', 3, 9, 1, (Lot(5, 2),), trust=True),
    Announce('3:0', 3, 0, 0, roll=True),
    Announce('3:12', 3, 12, 0, (Lot(11, 4, 40.0, 33.0),), stage=1),
    Bids('3:7', 1, (Offer(2, 11, 42.25), Offer(0, 4, -7.5, 6, 31.0, 24.0))),
    Bids('3:8', 2, ()),
    Claim('3:0', 2, 0, (1, 4)),
    Nudge('3:1', 0, 2),
    Award('3:7', 2, 11, 1, 42.25, gain=3.5),
    Award('3:7', 2, 11, None, 0.0),
    Award('3:9', 1, 5, 0, 0.0, gain=-4.0, trust=True),
    Ack('3:7', 1, 2, 11, 42.25, True),
    Award('3:12', 0, 11, 1, -7.5, 6),
    Ack('3:12', 1, 0, 11, -7.5, True, 6),
    Heartbeat(1, 40, (3, 11), 957.75, False),
    Tick(4, 3, ((0, 1), (2, 3)), (True, False), (1, 0), ((), (1,)), (False, True), False),
    ActionReport(1, 4, 3, 2, (5,), (7,), False),
]


@pytest.mark.parametrize('message', EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(message):
    envelope = Envelope(17, 123456789, message)
    text = encode(envelope)
    data = json.loads(text)
    assert data['schema'] == SCHEMA_VERSION and data['epoch'] == 17
    assert decode(text) == envelope
    assert message.sender in (-1, 0, 1, 2)


def test_every_type_has_a_topic():
    assert set(TOPICS) == set(TYPES.values())
    assert all(not topic.startswith('/') for topic in TOPICS.values())


HEAD = f'"schema": {SCHEMA_VERSION}, "epoch": 1, "seq": 1'


@pytest.mark.parametrize('text, field', [
    ('nonsense', 'message'),
    ('[1, 2]', 'message'),
    ('{"schema": 1, "type": "bids", "auction": "a", "bidder": 1, "offers": []}',
     'message.schema'),
    ('{' + HEAD + ', "type": "offer", "auction": "a"}', 'message.type'),
    ('{' + HEAD + ', "type": "bids", "auction": "a", "offers": []}', 'message(bids).bidder'),
    ('{' + HEAD + ', "type": "bids", "auction": "a", "bidder": true, "offers": []}',
     'message(bids).bidder'),
    ('{' + HEAD + ', "type": "bids", "auction": "a", "bidder": 1, '
     '"offers": [{"seller": 0, "contract": 1, "price": "9"}]}',
     'message(bids).offers[0].price'),
    ('{' + HEAD + ', "type": "bids", "auction": "a", "bidder": 1, '
     '"offers": [{"seller": 0, "contract": 1, "price": 1, "x": 0}]}',
     'message(bids).offers[0].x'),
    ('{' + HEAD + ', "type": "bids", "auction": "a", "bidder": 1, "offers": [7]}',
     'message(bids).offers[0]'),
    ('{' + HEAD + ', "type": "heartbeat", "uav": 1, "step": 2, "contracts": [1, "a"], '
     '"capital": 3, "trading": false}', 'message(heartbeat).contracts[1]'),
    (f'{{"schema": {SCHEMA_VERSION}, "epoch": -1, "seq": 1, "type": "nudge", "auction": "a",'
     ' "uav": 1, "auctioneer": 0}', 'message.epoch'),
    (f'{{"schema": {SCHEMA_VERSION}, "epoch": 1, "type": "nudge", "auction": "a",'
     ' "uav": 1, "auctioneer": 0}', 'message.seq'),
])
def test_malformed_messages_name_the_field(text, field):
    with pytest.raises(InputError) as caught:
        decode(text)
    assert caught.value.field == field

BID = ('{' + HEAD + ', "type": "bids", "auction": "0:0", "bidder": 1, '
       '"offers": [{"seller": 0, "contract": 1, ')


@pytest.mark.parametrize('text', [
    '[' * 5000 + ']' * 5000,                                      # RecursionError in json
    '{"a": ' * 3000 + '1' + '}' * 3000,
    '{' + HEAD + ', "type": "action", "uav": ' + '9' * 5000 + '}',  # int parse limit
    BID + '"price": NaN}]}',
    BID + '"price": Infinity}]}',
    BID + '"price": 1e999}]}',
    BID + '"price": 1e308}], "pad": [[[[[[[[[[1]]]]]]]]]]}',
    '{"x": "' + 'a' * 300_000 + '"}',
    b'\xff\xfe{',
    '{' + HEAD + ', "type": "bids", "auction": "0:0", "bidder": 12345678901234567890123, '
    '"offers": []}',
])
def test_hostile_payloads_raise_input_error_only(text):
    with pytest.raises(InputError):
        decode(text)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                  max_size=5),
    max_leaves=12)


@settings(max_examples=300, deadline=None)
@given(body=st.dictionaries(st.sampled_from(['schema', 'type', 'auction', 'bidder', 'offers',
                                             'uav', 'contracts', 'seller', 'auctioneer', 'winner',
                                             'epoch',
                                             'seq', 'cells', 'step', 'sig']),
                            json_values, max_size=8),
       kind=st.sampled_from(sorted(TYPES)))
def test_random_payloads_decode_or_raise_input_error(body, kind):
    body = {'schema': SCHEMA_VERSION, 'type': kind, 'epoch': 1, 'seq': 1, **body}
    try:
        text = json.dumps(body)
    except ValueError:
        return
    try:
        envelope = decode(text)
    except InputError:
        return
    assert decode(encode(envelope)) == envelope


def test_the_seller_of_every_answer_is_within_what_dds_filters_on():
    """Fast DDS content filters see the first 255 characters of a string: the field that
    routes an answer must be there, whatever the numbers (the signature comes after)."""
    from replanner_msgs_py.messages import ADDRESSED
    big = 10 ** 17
    auction = '9' * 11 + ':' + '9' * 12
    worst = [Claim(auction, big, big, tuple(range(1000))), Nudge(auction, big, big)]
    assert {type(m) for m in worst} == set(ADDRESSED)
    for message in worst:
        text = encode(Envelope(big, big, message), lambda data: 'A' * 88)
        end = text.index(f'"auctioneer":{big},') + len(f'"auctioneer":{big},')
        assert end <= 255, (type(message).__name__, end)
