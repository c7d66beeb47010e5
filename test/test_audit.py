"""The world's market audit: counts and breaches from what it overhears."""
from replanner_msgs_py.messages import Ack, Announce, Award, Heartbeat, Offer
from replanner_world.audit import MarketAudit

POIS = (0, 0, 1, 2)   # contract -> POI; POI 0 needs two visits


def beat(uav, step, contracts, trading=False):
    return Heartbeat(uav, step, tuple(contracts), 100.0, trading)


def test_settled_holdings_without_breach():
    audit = MarketAudit()
    for message in (beat(0, 5, [0, 2]), beat(1, 5, [1, 3])):
        audit.hear(message)
    assert audit.breaches(5, [True, True], [2, 1, 1], POIS) == []


def test_a_contract_held_twice_and_a_poi_left_without_contract():
    audit = MarketAudit()
    for message in (beat(0, 5, [0, 2]), beat(1, 5, [2])):
        audit.hear(message)
    found = audit.breaches(5, [True, True], [2, 1, 1], POIS)
    assert 'contract 2 held by UAVs [0, 1]' in found
    assert any(f.startswith('POI 0 needs 2') for f in found)
    assert any(f.startswith('POI 2 needs 1') for f in found)


def test_a_lost_uav_no_longer_counts_and_unsettled_beats_wait():
    audit = MarketAudit()
    for message in (beat(0, 5, [0, 2]), beat(1, 5, [1, 3])):
        audit.hear(message)
    assert audit.breaches(5, [True, False], [1, 0, 1], POIS) == \
        ['POI 2 needs 1 more visits but live UAVs hold 0 contracts']
    audit.hear(beat(0, 6, [0], trading=True))           # mid-trade: not evidence
    assert audit.breaches(6, [True, False], [1, 0, 1], POIS) == []


def test_counts_sessions_and_trades():
    audit = MarketAudit()
    for message in (Announce('0:0', 0, 0, 0, 1, 0, 1.0), Offer('0:0', 1, 5.0),
                    Award('0:0', 0, 1, 1, 5.0), Ack('0:0', 1, 0, 1, 5.0, True),
                    Announce('0:1', 0, 1, 1, None, None, 1.0),
                    Announce('0:2', 0, 2, 0, None, None, 1.0)):
        audit.hear(message)
    audit.session_peers(0, 2)
    summary = audit.summary()
    assert summary['auctions'] == 1 and summary['turn_passes'] == 2
    assert summary['trades'] == 1 and summary['offers'] == 1
    assert summary['sessions'] == 1 and summary['converged_sessions'] == 1
