"""The world node and one node per UAV, spun in this process on a private DDS domain."""
import json
import os
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter

rclpy = pytest.importorskip('rclpy')

from rclpy.context import Context  # noqa: E402
from replanner_msgs_py.ros import make_executor  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from replanner_uav.mission import fly  # noqa: E402
from replanner_uav.store import save_tables  # noqa: E402
from replanner_uav.trainer import Trainer  # noqa: E402
from replanner_uav.uav_node import UavNode  # noqa: E402
from replanner_world.fields import write_json  # noqa: E402
from replanner_world.world_node import WorldNode  # noqa: E402

from conftest import small_settings  # noqa: E402
from replanner_uav.config import Settings  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / 'config'

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
DOMAIN = 100 + os.getpid() % 100


@pytest.fixture(scope='module')
def files(tmp_path_factory, small_scenario):
    root = tmp_path_factory.mktemp('ros')
    write_json(root / 'scenario.json', small_scenario.to_json())
    tables = {}
    for planner in ('economic', 'qlearning'):
        trainer = Trainer(small_scenario, small_settings(1500), planner)
        trainer.train(1500)
        save_tables(root / planner, small_scenario, trainer.tables)
        tables[planner] = [t.values for t in trainer.tables]
    return root, tables


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def overrides(values: dict):
    return [Parameter(k, value=v) for k, v in values.items()]


def settings_overrides(settings):
    out = {}
    for section, body in settings.to_json().items():
        for key, value in body.items():
            out[f'{section}.{key}'] = value
    return out


def spin_until(executor, condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=0.05)
    return condition()


def make_uav(context, root, planner, u, settings, tables=None, signed=None, **extra):
    tables = tables or root / planner
    if signed is not None:
        extra.update(key_file=str(signed / f'uav_{u}.key'),
                     roster_file=str(signed / 'roster.json'))
    return UavNode(f'uav_{u}', context=context, parameter_overrides=overrides({
        'uav_id': u, 'planner': planner, 'table': str(tables / f'uav_{u}.npz'),
        'scenario_file': str(root / 'scenario.json'), **settings_overrides(settings), **extra}))


def start_swarm(context, root, planner, n_uavs, settings, out_dir='', world_extra=None,
                **uav_extra):
    world = WorldNode(context=context, parameter_overrides=overrides({
        'world.scenario_file': str(root / 'scenario.json'), 'world.planner': planner,
        'world.out_dir': str(out_dir), 'learning.gamma': settings.learning.gamma,
        **{f'reward.{k}': v for k, v in settings.to_json()['reward'].items()},
        **(world_extra or {})}))
    uavs = [make_uav(context, root, planner, u, settings, **uav_extra) for u in range(n_uavs)]
    executor = make_executor(context=context)
    for node in [world, *uavs]:
        executor.add_node(node)
    return world, uavs, executor


def stop_swarm(executor, nodes):
    for node in nodes:
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()


def helper_node(executor, context, name: str):
    """A node of this test's own (a client, a viewer, a rogue) spun with the swarm."""
    node = rclpy.create_node(name, context=context)
    executor.add_node(node)
    return node


@pytest.mark.parametrize('planner', ['economic', 'qlearning'])
def test_world_and_uav_nodes_fly_the_same_mission_as_the_engine(context, files, tmp_path,
                                                                small_scenario, planner):
    root, tables = files
    settings = small_settings(1500)
    world, uavs, executor = start_swarm(context, root, planner, small_scenario.n_uavs,
                                        settings, tmp_path)
    try:
        assert spin_until(executor, lambda: world.finished, timeout=60.0)
    finally:
        stop_swarm(executor, [world, *uavs])
    expected = fly(small_scenario, tables[planner], planner, settings)
    assert world.result == expected
    written = json.loads((tmp_path / 'result.json').read_text())
    assert written == expected and (tmp_path / 'result.png').exists()
    assert world.result['market_breaches'] == []
    assert sum(world.link.bad.values()) == 0


@pytest.fixture(scope='module')
def live_case_study(tmp_path_factory):
    """The case study with 4 POIs appearing and 3 moving between steps 10 and 60, and its
    economic tables (trained on what is known at step 0), as the nodes read them."""
    from replanner_uav.store import train_tables
    from replanner_world.scenario import load_scenario
    scenario = load_scenario(CONFIG / 'case_study_dynamic.yaml')
    root = tmp_path_factory.mktemp('live')
    write_json(root / 'scenario.json', scenario.to_json())
    tables, _ = train_tables(scenario, Settings(), 'economic', root / 'economic',
                             progress=False)
    return scenario, root, [t.values for t in tables]


def test_the_live_case_study_flies_the_same_over_ros_as_in_process(context, live_case_study,
                                                                   tmp_path):
    scenario, root, tables = live_case_study
    settings = Settings()
    expected = fly(scenario, tables, 'economic', settings)
    assert expected['gc'] == 100.0 and expected['market_breaches'] == []
    recording = tmp_path / 'mission.mcap'
    world, uavs, executor = start_swarm(context, root, 'economic', scenario.n_uavs, settings,
                                        tmp_path, world_extra={'world.record': str(recording)})
    try:
        assert spin_until(executor, lambda: world.finished, timeout=120.0)
    finally:
        stop_swarm(executor, [world, *uavs])
    assert world.result == expected
    assert sum(world.link.bad.values()) == 0
    # The recording: every topic with its ROS 2 type, read by the standard MCAP reader and
    # its ROS 2 decoder, and the metrics recomputed from it alone.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from replanner_world.recording import check_recording
    import yaml
    with open(recording, 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        types = {channel.topic: schema.name for schema, channel, _, _ in
                 reader.iter_decoded_messages()}
        offered = {c.topic: yaml.safe_load(c.metadata['offered_qos_profiles'])[0]
                   for c in reader.get_summary().channels.values()}
    assert offered['/map']['durability'] == offered['/world/result']['durability'] \
        == 'transient_local'
    assert (offered['/world/tick']['durability'], offered['/world/tick']['depth'],
            offered['/market/bid']['reliability']) == ('volatile', 50, 'reliable')
    assert types['/map'] == 'nav_msgs/msg/OccupancyGrid'
    assert types['/world/markers'] == 'visualization_msgs/msg/MarkerArray'
    assert types['/uav_0/path'] == 'nav_msgs/msg/Path'
    for topic in ('/world/tick', '/world/action', '/world/result', '/market/auction',
                  '/market/bid', '/market/award', '/market/ack', '/market/heartbeat'):
        assert types[topic] == 'std_msgs/msg/String', topic
    # And rosbags, an independent reader, deserializes every message of every topic.
    from rosbags.highlevel import AnyReader
    with AnyReader([recording]) as bag:
        read = Counter(connection.topic for connection, _, raw in bag.messages()
                       if bag.deserialize(raw, connection.msgtype) is not None)
        latched = {c.topic for c in bag.connections
                   if c.ext.offered_qos_profiles[0].durability.name == 'TRANSIENT_LOCAL'}
    assert set(read) == set(types) and read['/world/result'] == 1
    assert latched == {'/map', '/world/result'}
    result, again, problems = check_recording(recording)
    assert result == expected and problems == []
    for key in ('paths', 'visits', 'gc', 'ttr', 'dt', 'collisions', 'nfz_violations'):
        assert again[key] == expected[key], key



def test_the_live_case_study_within_a_radio_range_flies_the_same_over_ros(
        context, live_case_study, tmp_path):
    """market.comm_range 15: over ROS each UAV drops what comes from outside its radio
    group on receive, as the in-process network does."""
    import dataclasses
    scenario, root, tables = live_case_study
    settings = Settings()
    settings = dataclasses.replace(settings, market=dataclasses.replace(settings.market,
                                                                        comm_range=15.0))
    expected = fly(scenario, tables, 'economic', settings)
    assert expected['gc'] == 100.0 and expected['market_breaches'] == []
    assert expected != fly(scenario, tables, 'economic', Settings())
    world, uavs, executor = start_swarm(context, root, 'economic', scenario.n_uavs, settings,
                                        tmp_path, world_extra={'market.comm_range': 15.0})
    try:
        assert spin_until(executor, lambda: world.finished, timeout=120.0)
    finally:
        stop_swarm(executor, [world, *uavs])
    assert world.result == expected

def test_malformed_and_meaningless_messages_are_counted_and_dropped(context, files,
                                                                     small_scenario):
    """Payloads that do not decode die in the link; ones that decode (this mission's
    epoch, fresh sequence numbers) but make no sense here die in the agents' checks. The
    mission goes on to complete."""
    from replanner_msgs_py.messages import SCHEMA_VERSION
    from replanner_msgs_py.ros import QOS_OF_TOPIC
    root, _ = files
    settings = small_settings(1500)
    world, uavs, executor = start_swarm(context, root, 'economic', small_scenario.n_uavs,
                                        settings, world_extra={'world.rate': 10.0})
    spammer = helper_node(executor, context, 'spammer')
    topics = ['world/tick', 'world/action', 'market/auction', 'market/bid', 'market/claim',
              'market/award', 'market/ack', 'market/heartbeat']
    pubs = {t: spammer.create_publisher(String, t, QOS_OF_TOPIC[t]) for t in topics}
    from replanner_msgs_py import qos
    states = []
    spammer.create_subscription(String, 'world/state', lambda m: states.append(json.loads(m.data)),
                                qos.STATE)
    undecodable = ['not json', '[]', '[' * 5000 + ']' * 5000,
                   f'{{"schema": {SCHEMA_VERSION}, "type": "action", "uav": ' + '9' * 5000
                   + '}',
                   f'{{"schema": {SCHEMA_VERSION}, "type": "bids", "epoch": 1, "seq": 1, '
                   '"auction": "x", "bidder": 1, "offers": []}']
    try:
        assert spin_until(executor, lambda: world.controller.running and all(
            p.get_subscription_count() > 0 for p in pubs.values()), timeout=20.0)
        epoch = world.controller.epoch
        # Fresh sequence numbers of each sender named, inside its replay window.
        seqs = {-1: world.link._seq, **{u.agent.uav: u.link._seq for u in uavs}, 77: 0, 99: 0}

        def wire(kind, sender, **body):
            seqs[sender] += 2000
            return json.dumps({'schema': SCHEMA_VERSION, 'type': kind, 'epoch': epoch,
                               'seq': seqs[sender], **body})
        meaningless = {
            'world/tick': [wire('tick', -1, step=1, roster=0, cells=[[0, 0]], alive=[True],
                                remaining=[1], visited=[[]], idle=[False], done=False,
                                pois=[], board=0),
                           wire('tick', -1, step=1, roster=0, cells=[[99, 99]] * 3,
                                alive=[True] * 3, remaining=[1] * 6, visited=[[]] * 3,
                                idle=[False] * 3, done=False, pois=[], board=0)],
            'world/action': [wire('action', 0, uav=0, step=0, action=42, target=-1,
                                  contracts=[], trust=[], idle=True),
                             wire('action', 99, uav=99, step=0, action=0, target=-1,
                                  contracts=[], trust=[], idle=True),
                             wire('action', 1, uav=1, step=0, action=0, target=-1,
                                  contracts=[10**6], trust=[], idle=True)],
            'market/heartbeat': [wire('heartbeat', 99, uav=99, step=0, contracts=[],
                                      capital=1.0, trading=False)],
            # Acks reach every UAV (each keeps the public ledger): one from a UAV that
            # does not exist, well formed, so that the member check drops it.
            'market/ack': [wire('ack', 77, auction='0:0', winner=77, auctioneer=0,
                                contract=0, price=1.0, accepted=True, swap=None, view=0,
                                matching='', sold='')],
        }
        for topic, pub in pubs.items():
            for text in undecodable:
                pub.publish(String(data=text))
        for topic, texts in meaningless.items():
            for text in texts:
                pubs[topic].publish(String(data=text))

        def counted():
            bad_world = sum(world.link.bad.values())
            checked_world = sum(n for why, n in world.controller.dropped.items()
                                if why.startswith('bad '))
            bad_uavs = [sum(u.link.bad.values()) for u in uavs]
            checked_uavs = [sum(u.agent.dropped.values()) for u in uavs]
            # Undecodable text is addressed to nobody: the UAVs see it on their 5 topics not
            # filtered (the world on all 7 it hears).
            return bad_world >= 5 * 7 and checked_world >= 4 \
                and all(b >= 5 * 5 for b in bad_uavs) and all(c >= 3 for c in checked_uavs)
        assert spin_until(executor, counted, timeout=20.0), (
            world.link.bad, world.controller.dropped, [u.agent.dropped for u in uavs])
        # The world says what it dropped, by reason, on world/state.
        assert spin_until(executor, lambda: states and sum(
            n for why, n in states[-1]['dropped'].items() if why.startswith('bad ')) >= 4
            and sum(states[-1]['dropped'].values()) >= 5 * 7 + 4, timeout=10.0), states[-1:]
        assert spin_until(executor, lambda: world.finished, timeout=60.0)
    finally:
        stop_swarm(executor, [world, *uavs, spammer])
    assert world.result['gc'] == 100.0
    assert world.result['market_breaches'] == []


def test_publishers_and_subscribers_on_every_topic_are_qos_compatible(context, files,
                                                                       small_scenario):
    from rclpy.qos import QoSCompatibility, qos_check_compatible
    root, _ = files
    world, uavs, executor = start_swarm(context, root, 'economic', small_scenario.n_uavs,
                                        small_settings(1500))
    try:
        topics = ['/world/tick', '/world/action', '/market/auction', '/market/bid',
                  '/market/claim', '/market/award', '/market/ack', '/market/heartbeat']

        def discovered():
            return all(world.get_publishers_info_by_topic(t)
                       and world.get_subscriptions_info_by_topic(t) for t in topics)
        assert spin_until(executor, discovered, timeout=10.0)
        for topic in topics:
            for pub in world.get_publishers_info_by_topic(topic):
                for sub in world.get_subscriptions_info_by_topic(topic):
                    verdict, why = qos_check_compatible(pub.qos_profile, sub.qos_profile)
                    assert verdict == QoSCompatibility.OK, (topic, why)
    finally:
        stop_swarm(executor, [world, *uavs])


def test_uavs_keep_learning_online_from_mission_to_mission(context, files, tmp_path,
                                                          small_scenario):
    import shutil
    from std_srvs.srv import Trigger
    from replanner_uav.qtable import QTable
    root, _ = files
    tables = tmp_path / 'tables'
    shutil.copytree(root / 'economic', tables)
    before = [QTable.load(tables / f'uav_{u}.npz', small_scenario, u).values.copy()
              for u in range(small_scenario.n_uavs)]
    settings = small_settings(1500)
    world, uavs, executor = start_swarm(context, root, 'economic', small_scenario.n_uavs,
                                        settings, tables=tables, learning=True)
    client_node = helper_node(executor, context, 'resetter')
    try:
        assert spin_until(executor, lambda: world.finished, timeout=60.0)
        assert spin_until(executor, lambda: all(u.finished for u in uavs), timeout=10.0)
        first = world.result
        client = client_node.create_client(Trigger, 'world/reset')
        assert spin_until(executor, client.service_is_ready, timeout=10.0)
        future = client.call_async(Trigger.Request())
        assert spin_until(executor, future.done, timeout=10.0) and future.result().success
        assert spin_until(executor, lambda: world.finished, timeout=60.0)
        assert spin_until(executor, lambda: all(u.finished for u in uavs), timeout=10.0)
    finally:
        stop_swarm(executor, [world, *uavs, client_node])
    assert first['gc'] == 100.0 and world.result['gc'] == 100.0
    for u in range(small_scenario.n_uavs):
        table = QTable.load(tables / f'uav_{u}.npz', small_scenario, u)
        assert table.meta['online_episodes'] == 2
        assert not np.array_equal(table.values, before[u])


def test_a_uav_that_starts_late_joins_the_market(context, files, small_scenario):
    root, _ = files
    settings = small_settings(1500)
    late = small_scenario.n_uavs - 1
    world, uavs, executor = start_swarm(context, root, 'economic', late, settings,
                                        world_extra={'world.start_timeout': 2.0,
                                                     'world.rate': 4.0},
                                        discovery_timeout=1.0)
    try:
        assert spin_until(executor, lambda: world.referee.step >= 2, timeout=30.0)
        assert not world.referee.world.alive[late]
        joiner = make_uav(context, root, 'economic', late, settings, discovery_timeout=1.0)
        executor.add_node(joiner)
        uavs.append(joiner)
        assert spin_until(executor, lambda: world.referee.world.alive[late], timeout=20.0)
        joined = world.referee.step
        finished = spin_until(executor, lambda: world.finished, timeout=60.0)
        w = world.referee.world
        assert finished, (world.referee.step, w.alive, w.remaining, world.reports.keys(),
                          [(u.brain.uav, u.brain.wallet.contracts, u.answered,
                            u.tick and u.tick.step, u.tick and u.tick.alive,
                            u.brain.market.session and (u.brain.market.session.auction,
                                                        u.brain.market.session.phase))
                           for u in uavs])
    finally:
        stop_swarm(executor, [world, *uavs])
    result = world.result
    assert result['gc'] == 100.0
    assert result['market_breaches'] == []
    assert len(result['paths'][late]) == result['steps'] + 1     # flying again after joining
    assert result['messages']['sessions'] >= 2                   # the join opened a session
    assert joined < result['steps']


def test_world_node_generates_its_scenario_from_parameters(context):
    from replanner_world.scenario import ScenarioConfig, generate
    config = ScenarioConfig(name='param-made', width=12, length=10, uav_count=2, poi_count=4,
                            nfz_fraction=0.05, nfz_block_min=1, nfz_block_max=2, seed=5)
    world = WorldNode(context=context, parameter_overrides=overrides({
        'scenario.name': config.name, 'scenario.width': config.width,
        'scenario.length': config.length, 'scenario.uav_count': config.uav_count,
        'scenario.poi_count': config.poi_count, 'scenario.nfz_fraction': config.nfz_fraction,
        'scenario.nfz_block_min': config.nfz_block_min,
        'scenario.nfz_block_max': config.nfz_block_max, 'scenario.seed': config.seed}))
    try:
        assert world.scenario == generate(config)
    finally:
        world.destroy_node()


def test_bad_node_parameters_name_the_field(context, files):
    from replanner_msgs_py.schema import InputError
    root, _ = files
    with pytest.raises(InputError, match='world.rate'):
        WorldNode(context=context, parameter_overrides=overrides({
            'world.scenario_file': str(root / 'scenario.json'), 'world.rate': -1.0}))
    with pytest.raises(InputError, match='planner'):
        UavNode('uav_0', context=context, parameter_overrides=overrides({
            'planner': 'greedy', 'table': 'x.npz', 'scenario_file': str(root / 'scenario.json')}))
    with pytest.raises(InputError, match='scenario.width'):
        WorldNode(context=context, parameter_overrides=overrides({'scenario.width': 'wide'}))


def test_nodes_refuse_parameters_of_their_own_sections_they_do_not_know(context, files):
    from replanner_msgs_py.schema import InputError
    root, _ = files
    with pytest.raises(InputError, match='world.rat'):
        WorldNode(context=context, parameter_overrides=overrides({
            'world.scenario_file': str(root / 'scenario.json'), 'world.rat': 5.0}))
    with pytest.raises(InputError, match='market.captial'):
        UavNode('uav_0', context=context, parameter_overrides=overrides({
            'table': str(root / 'economic' / 'uav_0.npz'),
            'scenario_file': str(root / 'scenario.json'), 'market.captial': 5.0}))
    # Another node's section in a shared file is that node's business.
    world = WorldNode(context=context, parameter_overrides=overrides({
        'world.scenario_file': str(root / 'scenario.json'), 'market.capital': 5.0}))
    world.destroy_node()


def set_parameters(executor, client_node, target: str, values: dict):
    """Set parameters through the node's parameter service, as `ros2 param set` does."""
    from rcl_interfaces.srv import SetParameters
    client = client_node.create_client(SetParameters, f'/{target}/set_parameters')
    assert spin_until(executor, client.service_is_ready, timeout=10.0)
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]))
    assert spin_until(executor, future.done, timeout=10.0)
    client_node.destroy_client(client)
    return future.result().results


def test_parameters_that_cannot_change_are_refused_and_world_rate_applies_at_once(
        context, files, small_scenario):
    root, _ = files
    settings = small_settings(1500)
    world, uavs, executor = start_swarm(context, root, 'economic', small_scenario.n_uavs,
                                        settings, world_extra={'world.rate': 0.2})
    operator = helper_node(executor, context, 'param_cli')
    try:
        refused, = set_parameters(executor, operator, 'world', {'world.scenario_file': 'x.json'})
        assert not refused.successful and 'read-only' in refused.reason
        refused, = set_parameters(executor, operator, 'uav_0', {'market.capital': 5.0})
        assert not refused.successful and 'read-only' in refused.reason
        refused, = set_parameters(executor, operator, 'world', {'learning.gamma': 0.3})
        assert not refused.successful and 'read-only' in refused.reason
        for node in ('world', 'uav_1'):      # rclpy's own: a new clock would stop the timers
            refused, = set_parameters(executor, operator, node, {'use_sim_time': True})
            assert not refused.successful and 'use_sim_time' in refused.reason
        refused, = set_parameters(executor, operator, 'world', {'world.rate': -1.0})
        assert not refused.successful and 'world.rate' in refused.reason
        assert world.params.rate == 0.2
        # At 0.2 ticks/s the mission would take a minute; the new rate holds at once.
        assert spin_until(executor, lambda: world.referee.step >= 1, timeout=20.0)
        taken, = set_parameters(executor, operator, 'world', {'world.rate': 50.0})
        assert taken.successful
        assert world.controller.params.rate == 50.0
        assert world.get_parameter('world.rate').value == 50.0
        assert spin_until(executor, lambda: world.finished, timeout=20.0)
    finally:
        stop_swarm(executor, [world, *uavs, operator])


def test_a_signed_node_takes_no_parameter_change_from_the_services(context, files, tmp_path,
                                                                  small_scenario):
    """The parameter services carry no signature: in a signed mission even world.rate is
    read-only, and every other change is refused, on the world and on every UAV."""
    world, uavs, executor, _ = start_signed_swarm(context, files, tmp_path, small_scenario,
                                                  small_settings(1500))
    stranger = helper_node(executor, context, 'stranger')
    try:
        # The live world parameters are declared read-only in a signed world; whatever is
        # left (rclpy's own) is refused as signed.
        for node, name, why in ((world, 'world.lost_after', 'read-only'),
                                (world, 'world.rate', 'read-only'),
                                (world, 'use_sim_time', 'signed'),
                                (uavs[0], 'use_sim_time', 'signed')):
            value = True if name == 'use_sim_time' else 0.01
            refused, = set_parameters(executor, stranger, node.get_name(), {name: value})
            assert not refused.successful and why in refused.reason, name
        assert world.controller.params.lost_after == world.params.lost_after != 0.01
        assert world.describe_parameter('world.rate').read_only
    finally:
        stop_swarm(executor, [world, *uavs, stranger])


def test_stamped_messages_carry_the_node_clock(context, files, small_scenario):
    from nav_msgs.msg import OccupancyGrid, Path as PathMsg
    from visualization_msgs.msg import MarkerArray

    from replanner_msgs_py import qos
    root, _ = files
    settings = small_settings(1500)
    world, uavs, executor = start_swarm(context, root, 'economic', small_scenario.n_uavs,
                                        settings)
    viewer = helper_node(executor, context, 'viewer')
    seen = {}
    for kind, topic, profile in ((OccupancyGrid, 'map', qos.STATIC),
                                 (MarkerArray, 'world/markers', qos.STATE),
                                 (PathMsg, 'uav_0/path', qos.STATE)):
        viewer.create_subscription(kind, topic, lambda m, t=topic: seen.__setitem__(t, m),
                                   profile)
    started = time.time()
    try:
        assert spin_until(executor, lambda: len(seen) == 3 and len(seen['uav_0/path'].poses) > 2,
                          timeout=60.0)
    finally:
        stop_swarm(executor, [world, *uavs, viewer])
    stamps = [seen['map'].header.stamp, seen['map'].info.map_load_time,
              seen['uav_0/path'].header.stamp,
              *(pose.header.stamp for pose in seen['uav_0/path'].poses),
              *(marker.header.stamp for marker in seen['world/markers'].markers)]
    times = [stamp.sec + stamp.nanosec * 1e-9 for stamp in stamps]
    assert all(started - 5.0 < t <= time.time() for t in times), times
    poses = times[3:3 + len(seen['uav_0/path'].poses)]
    assert poses == sorted(poses)


def start_signed_swarm(context, files, tmp_path, scenario, settings, **world_extra):
    """The swarm with new keys: each node its own private key and the roster."""
    from replanner_msgs_py.auth import make_keys
    keys = tmp_path / 'keys'
    make_keys(keys, scenario.n_uavs, scenario.digest)
    world_extra.update({'world.key_file': str(keys / 'world.key'),
                        'world.roster_file': str(keys / 'roster.json')})
    return (*start_swarm(context, files[0], 'economic', scenario.n_uavs, settings,
                         world_extra=world_extra, signed=keys), keys)


class Rogue:
    """A stranger on the domain: it records every message, replays them, mutates them,
    forges new ones in every member's name (unsigned, or signed with a key of its own that
    is in no roster) and calls the world's services."""

    TOPICS = ['world/tick', 'world/action', 'world/control', 'market/auction', 'market/bid',
              'market/claim', 'market/award', 'market/ack', 'market/heartbeat']

    def __init__(self, context, tmp_path):
        from replanner_msgs_py.auth import Signer, make_keys
        from replanner_msgs_py.ros import QOS_OF_TOPIC
        from std_srvs.srv import Trigger
        make_keys(tmp_path / 'rogue', 3, 'rogue')
        self.signer = Signer.load(tmp_path / 'rogue' / 'world.key')
        self.node = rclpy.create_node('rogue', context=context)
        self.heard: list[tuple[str, str]] = []
        self.pubs = {t: self.node.create_publisher(String, t, QOS_OF_TOPIC[t])
                     for t in self.TOPICS}
        for topic in self.TOPICS:
            self.node.create_subscription(
                String, topic, lambda msg, t=topic: self.heard.append((t, msg.data)),
                QOS_OF_TOPIC[topic])
        self.services = [self.node.create_client(Trigger, s)
                         for s in ('world/reset', 'world/start')]
        self.rng = np.random.default_rng(11)
        self.sent = 0
        self.last = 0.0

    def attack(self, period=0.1):
        """Every ``period``: replay, mutate and forge a few of the messages heard so far
        (a flood is another matter: it can crowd out a topic's queue, as on any DDS)."""
        from std_srvs.srv import Trigger
        if time.monotonic() - self.last < period:
            return
        self.last = time.monotonic()
        for client in self.services:
            if client.service_is_ready():
                client.call_async(Trigger.Request())
        if not self.heard:
            return
        for _ in range(4):
            topic, text = self.heard[self.rng.integers(len(self.heard))]
            self.publish(topic, text)                                  # a replay
            self.publish(topic, self.mutate(json.loads(text)))
            self.publish(topic, self.forge(json.loads(text)))

    def publish(self, topic, text):
        self.pubs[topic].publish(String(data=text))
        self.sent += 1

    def mutate(self, data):
        """The same message with its content changed and the signature kept."""
        for key, value in list(data.items()):
            if isinstance(value, bool):
                data[key] = not value
            elif isinstance(value, (int, float)) and key not in ('schema', 'epoch', 'seq'):
                data[key] = value * 10 + 5
        data['seq'] += 1
        return json.dumps(data)

    def forge(self, data):
        """A new message in a member's name: a future step, a done mission, a huge price,
        a winner of its choosing; signed with its own key, or not at all."""
        for key, value in {'step': 150, 'done': True, 'price': 999.0, 'winner': 2,
                           'finish': 1e6, 'command': 'reset', 'alive': [False] * 3}.items():
            if key in data:
                data[key] = value
        data['seq'] += 7
        data.pop('sig', None)
        from replanner_msgs_py.messages import canonical
        if self.rng.random() < 0.5:
            data['sig'] = self.signer.sign(canonical(data))
        return json.dumps(data, sort_keys=True)


def test_a_rogue_on_the_domain_changes_nothing_in_a_signed_mission(context, files, tmp_path,
                                                                   small_scenario):
    root, tables = files
    settings = small_settings(1500)
    world, uavs, executor, _ = start_signed_swarm(context, files, tmp_path, small_scenario,
                                                  settings, **{'world.rate': 5.0})
    rogue = Rogue(context, tmp_path)
    executor.add_node(rogue.node)
    try:
        def attacked_until_done():
            rogue.attack()
            return world.finished
        assert spin_until(executor, attacked_until_done, timeout=90.0), (
            world.controller.running, world.controller.last_heard, world.controller.dropped,
            world.link.rejected, [(u.agent.dropped, u.link.rejected, u._ready) for u in uavs])
    finally:
        stop_swarm(executor, [world, *uavs, rogue.node])
    assert rogue.sent > 100
    expected = fly(small_scenario, tables['economic'], 'economic', settings)
    assert world.result == expected
    rejected = world.link.rejected + sum((u.link.rejected for u in uavs), Counter())
    assert rejected['message.sig: wrong signature'] > 0 and rejected['message.sig: unsigned'] > 0
    replays = world.controller.dropped['duplicate or replay'] + \
        sum(u.agent.dropped['duplicate or replay'] for u in uavs)
    assert replays > 0


def test_a_signed_world_takes_its_reset_from_the_operator_only(context, files, tmp_path,
                                                              small_scenario):
    """The services refuse; scripts/control.sh (world_control) with the operator's key
    resets it, and the next mission runs."""
    import subprocess
    import sys
    from pathlib import Path
    from std_srvs.srv import Trigger
    settings = small_settings(1500)
    world, uavs, executor, keys = start_signed_swarm(context, files, tmp_path, small_scenario,
                                                     settings)
    caller = helper_node(executor, context, 'caller')
    try:
        assert spin_until(executor, lambda: world.finished, timeout=60.0)
        first = world.controller.epoch
        client = caller.create_client(Trigger, 'world/reset')
        assert spin_until(executor, client.service_is_ready, timeout=10.0)
        future = client.call_async(Trigger.Request())
        assert spin_until(executor, future.done, timeout=10.0)
        assert not future.result().success and 'signed' in future.result().message
        assert world.controller.epoch == first
        tool = Path(sys.executable).parent / 'world_control'
        env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
        done = subprocess.Popen([str(tool), 'reset', '--keys', str(keys), '--timeout', '30'],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
        try:
            assert spin_until(executor, lambda: done.poll() is not None, timeout=40.0)
        finally:
            if done.poll() is None:
                done.kill()
        assert done.returncode == 0, done.stdout.read()
        assert world.controller.epoch > first
        assert spin_until(executor, lambda: world.finished, timeout=60.0)
        assert world.result['gc'] == 100.0
    finally:
        stop_swarm(executor, [world, *uavs, caller])


def test_answers_reach_only_their_seller_filtered_by_dds(context):
    """A subscription filtered for seller 1 never sees the acks to seller 0 (DDS drops
    them before Python); an unfiltered one, as the world's, sees both."""
    from replanner_msgs_py.messages import Ack, Envelope, encode, to_dict
    from replanner_msgs_py.ros import QOS_OF_TOPIC, filter_addressed
    executor = make_executor(context=context)
    node = helper_node(executor, context, 'answers')
    heard = {'seller_1': [], 'world': []}
    topic = 'market/ack'
    subscriptions = {name: node.create_subscription(
        String, topic, lambda m, name=name: heard[name].append(m.data), QOS_OF_TOPIC[topic])
        for name in heard}
    assert filter_addressed(subscriptions['seller_1'], 1)
    publisher = node.create_publisher(String, topic, QOS_OF_TOPIC[topic])
    acks = [Ack('0:0', 2, 0, 5, 1.0, False), Ack('0:1', 2, 1, 3, 3.5, True),
            Ack('0:10', 3, 0, 5, 0.0, False), Ack('0:11', 3, 1, 4, 1.0, False),
            Ack('0:10', 4, 0, 5, 1.0, True), Ack('0:11', 4, 11, 4, 1.0, True)]
    texts = [encode(Envelope(1, seq, m)) for seq, m in enumerate(acks)]
    texts.append(json.dumps(to_dict(Envelope(1, 9, Ack('0:1', 3, 1, 3, 2.0, False)))))  # spaces
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() == 2, 10.0)
        for text in texts:
            publisher.publish(String(data=text))
        assert spin_until(executor, lambda: len(heard['world']) == len(texts), 10.0)
        spin_until(executor, lambda: False, 0.3)      # anything late would show now
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
    assert heard['seller_1'] == [texts[1], texts[3], texts[-1]]


@pytest.mark.parametrize('argv, names', [([], ['uav']), (['--nodes', 'uav_3'], ['uav_3']),
                                         (['--nodes', 'uav_3,uav_4'], ['uav_3', 'uav_4'])])
def test_a_uav_process_hosts_the_nodes_it_is_given(argv, names):
    from replanner_uav.uav_node import node_names
    assert node_names(argv) == names


def test_a_uav_process_explains_itself(capsys):
    from replanner_uav.uav_node import main
    main(['uav_node', '--help'])
    assert capsys.readouterr().out.startswith('usage: uav_node [--nodes NAME[,NAME...]]')


@pytest.mark.parametrize('argv', [['--nodes'], ['--nodes', 'uav_1,uav_1'], ['--nodes', '3x'],
                                  ['--nodes', 'uav_1', 'extra'], ['--bogus', 'x']])
def test_a_bad_list_of_nodes_is_refused(argv):
    from replanner_msgs_py.schema import InputError
    from replanner_uav.uav_node import node_names
    with pytest.raises(InputError):
        node_names(argv)


def test_a_world_that_ends_before_its_mission_leaves_no_recording(context, files, tmp_path):
    root, _ = files
    recording = tmp_path / 'rec' / 'mission.mcap'
    world = WorldNode(context=context, parameter_overrides=overrides({
        'world.scenario_file': str(root / 'scenario.json'), 'world.autostart': False,
        'world.record': str(recording)}))
    assert list(recording.parent.glob('.mission.mcap.*.tmp'))      # recording under way
    world.destroy_node()
    assert not recording.exists() and not list(recording.parent.iterdir())
