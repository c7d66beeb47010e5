"""The market messages: exact round trips, strict decoding of anything malformed."""
import json

import pytest
from hypothesis import given, settings, strategies as st

from replanner_msgs_py.messages import (SCHEMA_VERSION, TOPICS, TYPES, Ack, Announce, Award,
                                        Heartbeat, Offer, Pass, decode, encode)
from replanner_msgs_py.schema import InputError

EXAMPLES = [
    Announce('3:7', 3, 7, 2, 11, 4, 12.5, 40.0, 33.0),
    Announce('3:8', 3, 8, 0, None, None, 13.0),
    Offer('3:7', 1, 42.25),
    Pass('3:7', 0),
    Award('3:7', 2, 11, 1, 42.25),
    Award('3:7', 2, 11, None, 0.0),
    Ack('3:7', 1, 2, 11, 42.25, True),
    Heartbeat(1, 40, (3, 11), 957.75, False),
]


@pytest.mark.parametrize('message', EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(message):
    text = encode(message)
    assert json.loads(text)['schema'] == SCHEMA_VERSION
    assert decode(text) == message
    assert message.sender in (0, 1, 2)


def test_every_type_has_a_topic():
    assert set(TOPICS) == set(TYPES.values())
    assert all(not topic.startswith('/') for topic in TOPICS.values())


@pytest.mark.parametrize('text, field', [
    ('nonsense', 'message'),
    ('[1, 2]', 'message'),
    ('{"schema": 1, "type": "pass", "auction": "a", "bidder": 1}', 'message.schema'),
    ('{"schema": 2, "type": "bid", "auction": "a"}', 'message.type'),
    ('{"schema": 2, "type": "pass", "auction": "a"}', 'message(pass).bidder'),
    ('{"schema": 2, "type": "pass", "auction": "a", "bidder": true}', 'message(pass).bidder'),
    ('{"schema": 2, "type": "offer", "auction": "a", "bidder": 1, "price": "9"}',
     'message(offer).price'),
    ('{"schema": 2, "type": "offer", "auction": "a", "bidder": 1, "price": 1, "x": 0}',
     'message(offer).x'),
    ('{"schema": 2, "type": "heartbeat", "uav": 1, "step": 2, "contracts": [1, "a"], '
     '"capital": 3, "trading": false}', 'message(heartbeat).contracts[1]'),
])
def test_malformed_messages_name_the_field(text, field):
    with pytest.raises(InputError) as caught:
        decode(text)
    assert caught.value.field == field


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                  max_size=5),
    max_leaves=12)


@settings(max_examples=300, deadline=None)
@given(body=st.dictionaries(st.sampled_from(['schema', 'type', 'auction', 'bidder', 'price',
                                             'uav', 'contracts', 'seller', 'winner']),
                            json_values, max_size=8),
       kind=st.sampled_from(sorted(TYPES)))
def test_random_payloads_decode_or_raise_input_error(body, kind):
    body = {'schema': SCHEMA_VERSION, 'type': kind, **body}
    try:
        text = json.dumps(body)
    except ValueError:
        return
    try:
        message = decode(text)
    except InputError:
        return
    assert decode(encode(message)) == message
