"""The swarm's messages: exact round trips, strict and bounded decoding of anything else."""
import json

import pytest
from hypothesis import given, settings, strategies as st

from replanner_msgs_py.messages import (SCHEMA_VERSION, TOPICS, TYPES, Ack, ActionReport,
                                        Announce, Award, Claim, Envelope, Heartbeat, Offer,
                                        Pass, Tick, decode, encode)
from replanner_msgs_py.schema import InputError

EXAMPLES = [
    Announce('3:7', 3, 7, 2, 11, 4, 40.0, 33.0),
    Announce('3:8', 3, 8, 0, None, None),
    Announce('3:9', 3, 9, 1, 5, 2, trust=True),
    Announce('3:0', 3, 0, 0, None, None, roll=True),
    Announce('3:12', 3, 12, 0, 11, 4, 40.0, 33.0, stage=1),
    Offer('3:7', 1, 2, 42.25),
    Offer('3:12', 1, 0, -7.5, 6, 31.0, 24.0),
    Pass('3:7', 0, 2),
    Claim('3:0', 2, 0, (1, 4)),
    Award('3:7', 2, 11, 1, 42.25),
    Award('3:7', 2, 11, None, 0.0),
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
    ('{"schema": 1, "type": "pass", "auction": "a", "bidder": 1}', 'message.schema'),
    ('{' + HEAD + ', "type": "bid", "auction": "a"}', 'message.type'),
    ('{' + HEAD + ', "type": "pass", "auction": "a"}', 'message(pass).bidder'),
    ('{' + HEAD + ', "type": "pass", "auction": "a", "bidder": true}', 'message(pass).bidder'),
    ('{' + HEAD + ', "type": "offer", "auction": "a", "bidder": 1, "auctioneer": 0, '
     '"price": "9"}',
     'message(offer).price'),
    ('{' + HEAD + ', "type": "offer", "auction": "a", "bidder": 1, "auctioneer": 0, '
     '"price": 1, "x": 0}',
     'message(offer).x'),
    ('{' + HEAD + ', "type": "heartbeat", "uav": 1, "step": 2, "contracts": [1, "a"], '
     '"capital": 3, "trading": false}', 'message(heartbeat).contracts[1]'),
    (f'{{"schema": {SCHEMA_VERSION}, "epoch": -1, "seq": 1, "type": "pass", "auction": "a",'
     ' "bidder": 1}', 'message.epoch'),
    (f'{{"schema": {SCHEMA_VERSION}, "epoch": 1, "type": "pass", "auction": "a",'
     ' "bidder": 1}', 'message.seq'),
])
def test_malformed_messages_name_the_field(text, field):
    with pytest.raises(InputError) as caught:
        decode(text)
    assert caught.value.field == field


@pytest.mark.parametrize('text', [
    '[' * 5000 + ']' * 5000,                                      # RecursionError in json
    '{"a": ' * 3000 + '1' + '}' * 3000,
    '{' + HEAD + ', "type": "action", "uav": ' + '9' * 5000 + '}',  # int parse limit
    '{' + HEAD + ', "type": "offer", "auction": "0:0", "bidder": 1, "auctioneer": 0, "price": NaN}',
    '{' + HEAD + ', "type": "offer", "auction": "0:0", "bidder": 1, "auctioneer": 0, "price": Infinity}',
    '{' + HEAD + ', "type": "offer", "auction": "0:0", "bidder": 1, "price": 1e999}',
    '{' + HEAD + ', "type": "offer", "auction": "0:0", "bidder": 1, "price": 1e308, '
    '"pad": [[[[[[[[[[1]]]]]]]]]]}',
    '{"x": "' + 'a' * 300_000 + '"}',
    b'\xff\xfe{',
    '{' + HEAD + ', "type": "offer", "auction": "0:0", "bidder": 12345678901234567890123, '
    '"price": 1}',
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
@given(body=st.dictionaries(st.sampled_from(['schema', 'type', 'auction', 'bidder', 'price',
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
    from replanner_msgs_py.messages import ADDRESSED, Claim, Nudge, encode
    big = 10 ** 17
    auction = '9' * 11 + ':' + '9' * 12
    worst = [Offer(auction, big, big, -1.234567890123e300, big, 1.234567890123e300,
                   -1.234567890123e300), Pass(auction, big, big), Claim(auction, big, big, tuple(range(1000))),
             Nudge(auction, big, big)]
    assert {type(m) for m in worst} == set(ADDRESSED)
    for message in worst:
        text = encode(Envelope(big, big, message), lambda data: 'A' * 88)
        end = text.index(f'"auctioneer":{big},') + len(f'"auctioneer":{big},')
        assert end <= 255, (type(message).__name__, end)
