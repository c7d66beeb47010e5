"""Whole missions in-process: replayable, reproducible, and the planners' guarantees."""
import json

import pytest

from replanner_uav.mission import fly
from replanner_world.metrics import replay

from conftest import small_settings


@pytest.mark.parametrize('planner', ['economic', 'qlearning'])
def test_result_replays_under_the_rules(small_scenario, small_tables, planner):
    result = fly(small_scenario, small_tables[planner], planner, small_settings())
    assert result['format'] == 'replanner.result/1'
    assert result['scenario'] == small_scenario.to_json()
    again = replay(result)
    for key in ('dt', 'gc', 'ttr', 'collisions', 'visits'):
        assert again[key] == result[key], key
    assert len(result['paths']) == small_scenario.n_uavs
    assert all(len(p) == result['steps'] + 1 for p in result['paths'])


@pytest.mark.parametrize('planner', ['economic', 'qlearning'])
def test_same_seed_gives_byte_identical_results(small_scenario, small_tables, planner):
    texts = {json.dumps(fly(small_scenario, small_tables[planner], planner, small_settings()))
             for _ in range(2)}
    assert len(texts) == 1


def test_other_deal_seed_changes_the_economic_mission(small_scenario, small_tables):
    seeds = [fly(small_scenario, small_tables['economic'], 'economic', small_settings(), s)
             for s in range(4)]
    assert len({json.dumps(r['messages']) for r in seeds}) > 1


def test_economic_mission_is_complete_safe_and_its_market_consistent(small_scenario,
                                                                    small_tables):
    result = fly(small_scenario, small_tables['economic'], 'economic', small_settings())
    assert result['gc'] == 100.0
    assert result['collisions'] == 0 and result['nfz_violations'] == 0
    assert result['market_breaches'] == []      # audited every step, from the reports
    m = result['messages']
    assert m['sessions'] >= 1 and m['converged_sessions'] == m['sessions']
    # The sellers with an offer above a lot's reserve award; a winner acknowledges every
    # award to it (refusing those the matching gave to another trade).
    assert m['trades'] <= m['awards'] <= m['auctions'] and m['acks'] >= m['trades'] >= 1
    # Every member sends one bid sheet in every round with a sale: all but the last round of
    # each stage (trading, then rebalancing). Every member announces in the first round of a
    # stage; after that only those the last round's matching gave a trade do (the others'
    # announcements are implied), so fewer than one per member and round are sent.
    n = small_scenario.n_uavs
    assert m['bid_sheets'] % n == 0
    stages = 2 if small_settings().market.rebalance_price > 0 else 1
    every_round = n * (m['bid_sheets'] // n + stages * m['sessions'])
    assert n * stages * m['sessions'] <= m['auctions'] + m['turn_passes'] < every_round
    assert m['roll_calls'] == 0 and m['claims'] == 0   # nobody lost: nothing to re-place


def test_trading_flies_less_distance_than_uncoordinated_pursuit(small_scenario,
                                                                 small_tables):
    # Time is not compared here: on this small map greedy pursuit finishes a step or two
    # sooner (the case-study test and the evaluation compare both).
    eco = fly(small_scenario, small_tables['economic'], 'economic', small_settings())
    ql = fly(small_scenario, small_tables['qlearning'], 'qlearning', small_settings())
    assert eco['dt'] < ql['dt']


def test_lost_duplicated_and_reordered_messages_change_nothing(small_scenario, small_tables):
    """Ticks, reports and market messages alike: the protocol re-sends what is lost and
    ignores what arrives twice, so the mission is the one flown on a perfect bus."""
    from replanner_msgs_py.faults import FaultModel
    clean = fly(small_scenario, small_tables['economic'], 'economic', small_settings())
    faulty = fly(small_scenario, small_tables['economic'], 'economic', small_settings(),
                 faults=FaultModel(0.2, 0.1, 0.2), fault_seed=4)
    assert faulty['faults']['injected']['lost'] > 50
    assert {k: v for k, v in faulty.items() if k not in ('faults', 'messages')} == \
        {k: v for k, v in clean.items() if k != 'messages'}


@pytest.mark.parametrize('kill', ['0@0+10', '1@0+40', '2@0+90', '1@3', '0@6+5'])
def test_a_uav_killed_anywhere_leaves_every_contract_with_one_live_holder(small_scenario,
                                                                          small_tables, kill):
    from replanner_msgs_py.faults import FaultModel, parse_kill
    from replanner_uav.invariants import check_network
    runs = [fly(small_scenario, small_tables['economic'], 'economic', small_settings(),
                faults=FaultModel(0.1, 0.05, 0.1), fault_seed=seed, kills=[parse_kill(kill)],
                observer=check_network) for seed in (1, 1, 2)]
    assert runs[0] == runs[1]                                # the same seeds, the same run
    for result in runs[1:]:
        assert result['faults']['killed'], 'the kill must land'
        assert result['gc'] == 100.0 and result['market_breaches'] == []


def _network(scenario, tables, settings):
    from replanner_uav.mission import make_agents
    from replanner_uav.network import SimNetwork
    from replanner_world.controller import WorldController, WorldParams
    world = WorldController(scenario, settings.reward, settings.learning.gamma,
                            WorldParams(planner='economic'))
    return SimNetwork(world, make_agents(scenario, tables, 'economic', settings,
                                         scenario.seed))


def test_a_market_session_that_keeps_turning_is_not_a_stall(small_scenario, small_tables):
    """The step-0 session here takes about 0.1 simulated s, a turn at most a poll (0.05 s):
    a stall limit between the two passes only if the turns count as progress."""
    from replanner_uav.network import Stalled
    settings = small_settings(1500)
    network = _network(small_scenario, small_tables['economic'], settings)
    network.run(stall_after=0.08)
    assert network.world.finished and network.world.result['gc'] == 100.0
    silent = _network(small_scenario, small_tables['economic'], settings)
    for agent in silent.agents.values():     # UAVs that never say anything
        agent.receive = lambda envelope, now: []
        agent.poll = lambda now: []
    with pytest.raises(Stalled, match='no step and no market turn'):
        silent.run(stall_after=0.08)


def test_a_recorded_mission_is_the_same_and_its_recording_opens_with_the_mcap_readers(
        small_scenario, small_tables, tmp_path):
    """Every transmission on its topic as std_msgs/String in CDR (the ros2 profile),
    stamped in simulated time and in order, and recording changes nothing."""
    from collections import Counter

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from replanner_msgs_py.messages import Tick, decode
    path = tmp_path / 'rec' / 'mission.mcap'
    plain = fly(small_scenario, small_tables['economic'], 'economic', small_settings())
    recorded = fly(small_scenario, small_tables['economic'], 'economic', small_settings(),
                   record=path)
    assert recorded == plain
    topics, stamps, ticks = Counter(), [], []
    with open(path, 'rb') as f:
        read = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    for schema, channel, record, ros_msg in read:
        assert (schema.name, schema.encoding, channel.message_encoding) == \
            ('std_msgs/msg/String', 'ros2msg', 'cdr')
        topics[channel.topic] += 1
        stamps.append(record.log_time)
        if channel.topic == '/world/result':
            assert json.loads(ros_msg.data) == plain
            continue
        message = decode(ros_msg.data).message
        if isinstance(message, Tick):
            ticks.append(message.step)
    assert stamps == sorted(stamps)
    assert {'/world/tick', '/world/action', '/market/auction', '/market/bid', '/market/award',
            '/market/ack'} <= set(topics) and topics['/world/result'] == 1
    m = plain['messages']
    assert topics['/market/bid'] >= m['bid_sheets'] and topics['/market/ack'] >= m['acks']
    assert sorted(set(ticks)) == list(range(plain['steps'] + 1))
    assert not list(path.parent.glob('.*.tmp'))          # renamed into place, whole


def rewrite(source, target, change):
    """A copy of a recording with ``change(topic, text)`` applied to each message (None:
    left out)."""
    from replanner_world.recording import Recorder, read_recording
    texts = read_recording(source, ('/world/tick', '/world/action', '/world/result'))
    with open(target, 'wb') as handle:
        recorder = Recorder(handle)
        for i, (topic, text) in enumerate(texts):
            if change(topic, text) is not None:
                recorder.record(topic, change(topic, text), i * 1e-3)
        recorder.finish()


def test_a_recording_alone_gives_the_metrics_and_a_tampered_one_is_caught(
        small_scenario, small_tables, tmp_path):
    from replanner_world.recording import check_recording
    path = tmp_path / 'mission.mcap'
    result = fly(small_scenario, small_tables['economic'], 'economic', small_settings(),
                 record=path)
    held, again, problems = check_recording(path)
    assert held == result and problems == []
    for key in ('paths', 'visits', 'gc', 'ttr', 'dt', 'collisions', 'nfz_violations'):
        assert again[key] == result[key], key

    # A report changed to a move the rules refuse, where the path shows none.
    grid, path0 = small_scenario.grid, result['paths'][0]
    step = next(t for t, c in enumerate(path0[:-1]) if grid.refused[grid.index(c)].any())
    refused = int(grid.refused[grid.index(path0[step])].argmax())

    def refuse(topic, text):
        data = json.loads(text) if topic == '/world/action' else None
        if data is None or (data['uav'], data['step']) != (0, step):
            return text
        return json.dumps({**data, 'action': refused})
    rewrite(path, tmp_path / 'refused.mcap', refuse)
    _, tampered, problems = check_recording(tmp_path / 'refused.mcap')
    assert tampered['paths'] == result['paths']
    assert problems == [f"UAV 0's report for step {step} (action {refused}) is not the move "
                        'the ticks show']
    assert tampered['nfz_violations'] == result['nfz_violations'] + 1
    # A result that does not match its own ticks.
    rewrite(path, tmp_path / 'result.mcap', lambda topic, text: json.dumps(
        {**json.loads(text), 'dt': 1.0}) if topic == '/world/result' else text)
    held, again, _ = check_recording(tmp_path / 'result.mcap')
    assert held['dt'] == 1.0 and again['dt'] == result['dt']
    # Ticks that break the rules, and moves that no report made: the recording
    # contradicts itself.
    def jump(topic, text):
        data = json.loads(text) if topic == '/world/tick' else None
        if data is None or data['step'] != step + 1:
            return text
        data['cells'][0] = list(small_scenario.uav_starts[1])
        return json.dumps(data)
    rewrite(path, tmp_path / 'jump.mcap', jump)
    _, _, problems = check_recording(tmp_path / 'jump.mcap')
    assert any('the rules forbid' in p for p in problems), problems
    rewrite(path, tmp_path / 'silent.mcap', lambda topic, text: None
            if topic == '/world/action' and json.loads(text)['uav'] == 2 else text)
    _, _, problems = check_recording(tmp_path / 'silent.mcap')
    assert any('no action report of UAV 2' in p for p in problems), problems
    # What a UAV knows from the ticks: the visits still needed, the last change of POIs.
    for field, value, says in (('remaining', None, 'visits still needed'),
                               ('board', 3, 'the last POI change')):
        def lie(topic, text):
            data = json.loads(text) if topic == '/world/tick' else None
            if data is None or data['step'] != 3:
                return text
            data[field] = value if value is not None else [0] * len(data[field])
            return json.dumps(data)
        rewrite(path, tmp_path / f'{field}.mcap', lie)
        _, _, problems = check_recording(tmp_path / f'{field}.mcap')
        assert len(problems) == 1 and problems[0].startswith(
            f'a tick of step 3 shows {says}'), problems


def test_a_damaged_recording_is_refused_with_one_error(small_scenario, small_tables,
                                                       tmp_path):
    from replanner_msgs_py.schema import InputError
    from replanner_world.recording import check_recording
    path = tmp_path / 'mission.mcap'
    fly(small_scenario, small_tables['economic'], 'economic', small_settings(), record=path)
    whole = path.read_bytes()
    summary = int.from_bytes(whole[-37 + 9:-37 + 17], 'little')    # the footer says where
    for name, at in (('chunk', len(whole) // 3), ('summary', summary + 5)):
        data = bytearray(whole)
        data[at] ^= 0x10                             # one bit
        (tmp_path / f'{name}.mcap').write_bytes(bytes(data))
        with pytest.raises(InputError) as caught:
            check_recording(tmp_path / f'{name}.mcap')
        assert caught.value.field == str(tmp_path / f'{name}.mcap'), name
