"""The world's market audit: counts and breaches from what it overhears and is reported."""
from replanner_msgs_py.messages import Ack, Announce, Award, Bids, Claim, Lot, Offer
from replanner_world.audit import MarketAudit

POIS = (0, 0, 1, 2)   # contract -> POI; POI 0 needs two visits


def test_settled_holdings_without_breach():
    assert MarketAudit.breaches({0: (0, 2), 1: (1, 3)}, [2, 1, 1], POIS) == []


def test_a_contract_held_twice_and_a_poi_left_without_contract():
    found = MarketAudit.breaches({0: (0, 2), 1: (2,)}, [2, 1, 1], POIS)
    assert 'contract 2 held by UAVs [0, 1]' in found
    assert any(f.startswith('POI 0 needs 2') for f in found)
    assert any(f.startswith('POI 2 needs 1') for f in found)


def test_only_the_live_uavs_holdings_count():
    assert MarketAudit.breaches({0: (0, 2)}, [1, 0, 1], POIS) == \
        ['POI 2 needs 1 more visits but live UAVs hold 0 contracts']


def test_counts_sessions_and_trades_once_whatever_is_resent():
    audit = MarketAudit(2)
    messages = (Announce('0:0', 0, 0, 0, (Lot(1, 0, 3.0, 2.0),)), Announce('0:1', 0, 1, 1),
                Bids('0:1', 1, (Offer(0, 1, 5.0),)), Bids('0:0', 0, ()),
                Award('0:0', 0, 1, 1, 5.0), Ack('0:0', 1, 0, 1, 5.0, True),
                Announce('0:2', 0, 2, 0), Announce('0:3', 0, 3, 1))
    for message in messages + messages[1:6]:          # re-sent: counted once
        audit.hear(message)
    summary = audit.summary()
    assert summary['auctions'] == 1 and summary['turn_passes'] == 3
    assert summary['trades'] == 1 and summary['offers'] == 1 and summary['bid_sheets'] == 2
    assert summary['sessions'] == 1 and summary['converged_sessions'] == 1
    assert summary['swaps'] == 0


def test_a_swap_is_a_trade_and_counted_as_a_swap_once():
    audit = MarketAudit(2)
    messages = (Announce('0:0', 0, 0, 0, (Lot(1, 0, 9.0, 9.0),), stage=1),
                Announce('0:1', 0, 1, 1, (Lot(2, 1, 6.0, 5.0),), stage=1),
                Bids('0:1', 1, (Offer(0, 1, -2.0, 3, 8.0, 4.0),)), Award('0:0', 0, 1, 1, -2.0, 3),
                Ack('0:0', 1, 0, 1, -2.0, True, 3), Award('0:1', 1, 2, None, 0.0))
    for message in messages + messages[4:5]:
        audit.hear(message)
    summary = audit.summary()
    assert summary['trades'] == 1 and summary['swaps'] == 1 and summary['acks'] == 1


def test_a_roll_call_is_not_a_turn_pass():
    audit = MarketAudit(2)
    for message in (Announce('4:0', 4, 0, 0, roll=True), Claim('4:0', 1, 0, (2,)),
                    Announce('4:2', 4, 2, 0), Announce('4:3', 4, 3, 1)):
        audit.hear(message)
    summary = audit.summary()
    assert summary['roll_calls'] == 1 and summary['claims'] == 1
    assert summary['turn_passes'] == 2 and summary['converged_sessions'] == 1


def test_a_session_whose_last_round_heard_traded_was_cut_off():
    """The market ends a session after a round with nothing to trade; one whose last round
    the world heard named a winner stopped before (the members' round cap)."""
    audit = MarketAudit(2)
    for message in (Announce('0:0', 0, 0, 0, (Lot(1, 0, 3.0, 2.0),)), Announce('0:1', 0, 1, 1),
                    Bids('0:1', 1, (Offer(0, 1, 5.0),)), Award('0:0', 0, 1, 1, 5.0),
                    Announce('1:0', 1, 0, 0, (Lot(1, 0, 3.0, 2.0),)),
                    Bids('1:1', 1, (Offer(0, 1, 1.0),)), Award('1:0', 0, 1, None, 0.0),
                    Award('0:0', 0, 1, 1, 5.0)):          # late, a re-send: changes nothing
        audit.hear(message)
    summary = audit.summary()
    assert summary['sessions'] == 2 and summary['converged_sessions'] == 1
