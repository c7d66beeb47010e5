"""Signed messages and replay windows: who sent it, and was it heard before."""
import json
from dataclasses import replace

import pytest

from replanner_msgs_py.auth import ReplayGuard, Roster, Signer, make_keys
from replanner_msgs_py.messages import (Ack, Bids, Control, Envelope, Offer, Tick, decode,
                                        encode)
from replanner_msgs_py.schema import InputError


@pytest.fixture(scope='module')
def keys(tmp_path_factory):
    directory = tmp_path_factory.mktemp('keys')
    roster = Roster.load(make_keys(directory, 3, 'digest'))
    return directory, roster


def signer(keys, name):
    return Signer.load(keys[0] / f'{name}.key')


SHEET = Bids('0:1', 1, (Offer(0, 3, 2.5),))
TICK = Tick(0, 0, ((0, 0),) * 3, (True,) * 3, (1,), ((),) * 3, (False,) * 3, False)


@pytest.mark.parametrize('name, message', [('uav_1', SHEET), ('world', TICK),
                                           ('operator', Control('reset'))])
def test_a_signed_message_checks_out(keys, name, message):
    text = encode(Envelope(4, 7, message), signer(keys, name).sign)
    envelope = decode(text, keys[1].verify)
    assert envelope.message == message and envelope.signed


def tamper(text, **changes):
    data = json.loads(text)
    data.update(changes)
    return json.dumps(data)


@pytest.mark.parametrize('forge', [
    lambda k: tamper(encode(Envelope(4, 7, SHEET), signer(k, 'uav_1').sign),
                     offers=[{'seller': 0, 'contract': 3, 'price': 250.0, 'swap': None,
                              'finish': None, 'finish_after': None}]),  # a changed price
    lambda k: tamper(encode(Envelope(4, 7, SHEET), signer(k, 'uav_1').sign),
                     epoch=5),                                       # a changed epoch
    lambda k: encode(Envelope(4, 7, replace(SHEET, bidder=2)), signer(k, 'uav_1').sign),
    lambda k: encode(Envelope(4, 7, TICK), signer(k, 'uav_0').sign),  # a UAV as the world
    lambda k: encode(Envelope(4, 7, Control('reset')), signer(k, 'world').sign),
    lambda k: encode(Envelope(4, 7, Ack('0:0', 1, 0, 3, 1.0, True))),  # unsigned
    lambda k: tamper(encode(Envelope(4, 7, SHEET), signer(k, 'uav_1').sign),
                     sig='not base64!'),
    lambda k: encode(Envelope(4, 7, replace(SHEET, bidder=7)), signer(k, 'uav_1').sign),
])
def test_forged_unsigned_or_misattributed_messages_are_refused(keys, forge):
    with pytest.raises(InputError) as caught:
        decode(forge(keys), keys[1].verify)
    assert caught.value.field == 'message.sig'


def test_bad_key_files_name_the_file(tmp_path):
    (tmp_path / 'x.key').write_text('nonsense')
    with pytest.raises(InputError, match='x.key'):
        Signer.load(tmp_path / 'x.key')
    (tmp_path / 'roster.json').write_text('{"format": "replanner.roster/1", "keys": {"a": "zz"}}')
    with pytest.raises(InputError, match='roster.keys.a'):
        Roster.load(tmp_path / 'roster.json')


def test_the_replay_guard_takes_each_sequence_number_once_within_its_window():
    guard = ReplayGuard(window=10)
    assert guard.fresh(1, 100) and guard.fresh(1, 99) and guard.fresh(2, 100)
    assert not guard.fresh(1, 100) and not guard.fresh(1, 99)
    assert guard.fresh(1, 120)
    assert not guard.fresh(1, 105)          # older than the window: refused outright
    assert guard.fresh(1, 115) and not guard.fresh(1, 115)


def test_a_process_decodes_and_verifies_each_distinct_text_once(keys, monkeypatch):
    """The nodes of one process hear the same broadcast: it is verified once for all."""
    from replanner_msgs_py import ros
    monkeypatch.setattr(ros, '_decoded', type(ros._decoded)())
    calls = []
    roster = keys[1]
    monkeypatch.setattr(roster, 'verify', lambda *a: calls.append(a) or Roster.verify(
        keys[1], *a), raising=False)
    text = encode(Envelope(4, 7, SHEET), signer(keys, 'uav_1').sign)
    first, again = ros.decoded(text, roster), ros.decoded(text, roster)
    assert first == again and first.signed and len(calls) == 1
    forged = encode(Envelope(4, 8, SHEET), signer(keys, 'uav_2').sign)
    for _ in range(2):
        with pytest.raises(InputError, match='wrong signature'):
            ros.decoded(forged, roster)
    other = Roster.load(make_keys(keys[0] / 'other', 3, 'digest'))
    assert other.fingerprint != roster.fingerprint
    with pytest.raises(InputError, match='wrong signature'):     # never from the cache
        ros.decoded(text, other)
    assert not ros.decoded(text, None).signed


def test_a_canonical_transmission_is_checked_once_on_the_bytes_as_sent(keys, monkeypatch):
    from replanner_msgs_py import messages
    message = SHEET
    text = encode(Envelope(4, 7, message), signer(keys, 'uav_1').sign)
    expected = messages.canonical(messages.to_dict(Envelope(4, 7, message)))
    checked = []

    def verify(sender, data, signature):
        checked.append(data)
        keys[1].verify(sender, data, signature)

    def encode_again(data):
        raise AssertionError('the message was encoded again to check its signature')
    monkeypatch.setattr(messages, 'canonical', encode_again)
    assert decode(text, verify).signed
    assert checked == [expected]
