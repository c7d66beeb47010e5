"""The swarm as separate processes: one world process, one process per UAV."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.context import Context  # noqa: E402
from rclpy.event_handler import SubscriptionEventCallbacks  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from replanner_msgs_py import qos  # noqa: E402
from replanner_uav.store import save_tables  # noqa: E402
from replanner_uav.trainer import Trainer  # noqa: E402
from replanner_world.fields import write_json  # noqa: E402

from conftest import small_settings  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DOMAIN = 10 + os.getpid() % 90


def ros_env():
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(DOMAIN))
    env['AMENT_PREFIX_PATH'] = str(BIN.parent)
    return env


@pytest.fixture(scope='module')
def mission_files(tmp_path_factory, small_scenario):
    root = tmp_path_factory.mktemp('procs')
    write_json(root / 'scenario.json', small_scenario.to_json())
    trainer = Trainer(small_scenario, small_settings(1500), 'economic')
    trainer.train(1500)
    save_tables(root / 'tables', small_scenario, trainer.tables)
    return root


def start(root, n_uavs, rate, keys=None, autostart=True):
    common = ['--params-file', str(ROOT / 'config' / 'replanner.yaml')]

    def signed(name, prefix=''):
        if keys is None:
            return []
        return ['-p', f'{prefix}key_file:={keys / f"{name}.key"}',
                '-p', f'{prefix}roster_file:={keys / "roster.json"}']
    world = subprocess.Popen(
        [str(BIN / 'world_node'), '--ros-args', *common,
         '-p', f'world.scenario_file:={root / "scenario.json"}', '-p', f'world.out_dir:={root}',
         '-p', 'world.exit_on_done:=true', '-p', f'world.rate:={rate}',
         '-p', 'world.lost_after:=1.0', '-p', f'world.autostart:={str(autostart).lower()}',
         *signed('world', 'world.')],
        env=ros_env(), stdout=open(root / 'world.log', 'w'), stderr=subprocess.STDOUT)
    uavs = [subprocess.Popen(
        [str(BIN / 'uav_node'), '--ros-args', '-r', f'__node:=uav_{u}', *common,
         '-p', f'uav_id:={u}', '-p', f'table:={root / "tables" / f"uav_{u}.npz"}',
         '-p', f'scenario_file:={root / "scenario.json"}', '-p', 'exit_on_done:=true',
         *signed(f'uav_{u}')],
        env=ros_env(), stdout=open(root / f'uav_{u}.log', 'w'), stderr=subprocess.STDOUT)
        for u in range(n_uavs)]
    return world, uavs


def stop(processes):
    for p in processes:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in processes:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class StepWatcher:
    """Follows world/state and the market's announcements from this process, on the same
    private domain."""

    def __init__(self):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = Context()
        rclpy.init(context=self.context, domain_id=DOMAIN)
        self.node = rclpy.create_node('watcher', context=self.context)
        self.step = -1
        self.heard = []
        self.announcements = 0
        self.auctioneers = 0
        self.node.create_subscription(String, 'world/state', self._state, qos.STATE)
        self.node.create_subscription(
            String, 'market/auction', self._announce, qos.MARKET,
            event_callbacks=SubscriptionEventCallbacks(matched=self._matched))

    def _matched(self, status):
        self.auctioneers = status.current_count

    def _state(self, msg):
        state = json.loads(msg.data)
        self.heard = state['heard']
        if state['running'] or state['finished']:
            self.step = state['step']

    def _announce(self, msg):
        self.announcements += 1

    def wait_for(self, condition, timeout):
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self.node)
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        executor.remove_node(self.node)
        executor.shutdown()
        return condition()

    def wait_for_step(self, step, timeout):
        return self.wait_for(lambda: self.step >= step, timeout)

    def close(self):
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def kill_and_finish(root, watcher, world, uavs, victim):
    """SIGKILL the victim (no goodbye), wait for the mission's end, stop every process;
    the result and the nodes' logs."""
    try:
        uavs[victim].kill()
        assert wait_exit(world, timeout=90.0) == 0, (root / 'world.log').read_text()
    finally:
        watcher.close()
        stop([world, *uavs])
    result = json.loads((root / 'result.json').read_text())
    logs = ''.join(f'--- {p.name}\n' + p.read_text()[-20000:] for p in sorted(root.glob('*.log')))
    return result, logs


def wait_exit(process, timeout):
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return None


def test_a_uav_killed_mid_mission_leaves_gc_at_100(mission_files, small_scenario):
    root = mission_files
    # Undisturbed, which UAV works longest, and what is still ahead of it at step 2?
    from replanner_uav.mission import fly
    from replanner_uav.store import load_tables
    tables = [t.values for t in load_tables(root / 'tables', small_scenario)]
    undisturbed = fly(small_scenario, tables, 'economic', small_settings(1500))
    victim = undisturbed['visits'][-1]['uav']
    ahead = {v['poi'] for v in undisturbed['visits'] if v['uav'] == victim and v['step'] > 6}
    assert ahead, 'the victim must still have work when it dies'
    watcher = StepWatcher()
    world, uavs = start(root, small_scenario.n_uavs, rate=2.0)
    try:
        assert watcher.wait_for_step(2, timeout=60.0), (root / 'world.log').read_text()
    except BaseException:
        watcher.close()
        stop([world, *uavs])
        raise
    result, logs = kill_and_finish(root, watcher, world, uavs, victim)
    assert result['gc'] == 100.0, logs
    died = len(result['paths'][victim]) - 1
    assert died < result['steps'] and died <= 6
    # What the victim would still have flown was re-auctioned and flown by the others.
    by = {v['poi']: v['uav'] for v in result['visits']}
    assert all(by[poi] != victim for poi in ahead)
    assert result['market_breaches'] == [], logs
    assert f'UAV {victim} is silent: lost' in (root / 'world.log').read_text()
    assert 'auctioning contracts' in logs


@pytest.mark.parametrize('per_process, transports', [(1, ''), (2, ''), (1, 'UDPv4')])
def test_mission_script_gives_the_same_result_as_the_engine(tmp_path, per_process,
                                                            transports):
    """scripts/mission.sh (separate processes; with 2 UAV nodes per process, UAVs 0 and 1
    share one; over UDP only, as between hosts, no shared memory) against `replanner fly`
    (in-process)."""
    scenario = ROOT / 'config' / 'evaluation' / 'uav3_poi15.yaml'
    cache = tmp_path / 'cache'
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    if transports:
        env['FASTDDS_BUILTIN_TRANSPORTS'] = transports
    done = subprocess.run(['bash', str(ROOT / 'scripts' / 'mission.sh'), '--scenario',
                           str(scenario), '--out', str(tmp_path / 'm'), '--timeout', '120',
                           '--uavs-per-process', str(per_process),
                           '--', '--episodes', '3000', '--cache', str(cache)],
                          capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    logs = sorted(p.name for p in (tmp_path / 'm' / 'logs').iterdir())
    assert logs == (['uav_0.log', 'uav_1.log', 'uav_2.log'] if per_process == 1
                    else ['uav_0-1.log', 'uav_2.log']) + ['world.log']
    fly = subprocess.run([str(BIN / 'replanner'), 'fly', '--scenario', str(scenario),
                          '--planner', 'economic', '--episodes', '3000', '--cache', str(cache),
                          '--out', str(tmp_path / 'fly.json')], capture_output=True, text=True)
    assert fly.returncode == 0, fly.stderr
    flown = json.loads((tmp_path / 'm' / 'result.json').read_text())
    assert flown == json.loads((tmp_path / 'fly.json').read_text())
    assert (tmp_path / 'm' / 'result.png').exists()
    timing = json.loads((tmp_path / 'm' / 'timing.json').read_text())
    assert timing['steps'] == flown['steps'] and timing['wall_seconds'] > 0


@pytest.mark.parametrize('seed', [1, 2])
def test_a_signed_uav_process_killed_mid_session_loses_no_contract(mission_files,
                                                                   small_scenario, seed):
    """SIGKILL at a random announcement of the step-0 market session (the seed picks the
    victim and the moment): its contracts, those it was selling and buying included, are
    re-placed, and the mission completes every POI with no audit breach."""
    from replanner_msgs_py.auth import make_keys
    root = mission_files
    keys = make_keys(root / f'keys{seed}', small_scenario.n_uavs, small_scenario.digest).parent
    rng = np.random.default_rng(seed)
    victim, moment = int(rng.integers(small_scenario.n_uavs)), int(rng.integers(1, 8))
    n = small_scenario.n_uavs
    watcher = StepWatcher()
    world, uavs = start(root, n, rate=2.0, keys=keys, autostart=False)
    try:
        # Count announcements from the first one: start only once this process hears every
        # UAV's auctions and the world has heard every UAV.
        assert watcher.wait_for(lambda: watcher.auctioneers == n and len(watcher.heard) == n,
                                timeout=60.0), (root / 'world.log').read_text()
        control = subprocess.run([str(BIN / 'world_control'), 'start', '--keys', str(keys),
                                  '--timeout', '30'], env=ros_env(), capture_output=True,
                                 text=True, timeout=60)
        assert control.returncode == 0, control.stdout + control.stderr
        assert watcher.wait_for(lambda: watcher.announcements >= moment, timeout=60.0), \
            (root / 'world.log').read_text()
    except BaseException:
        watcher.close()
        stop([world, *uavs])
        raise
    result, logs = kill_and_finish(root, watcher, world, uavs, victim)
    assert result['gc'] == 100.0 and result['market_breaches'] == [], logs
    assert len(result['paths'][victim]) - 1 < result['steps']
    assert f'UAV {victim} is silent: lost' in (root / 'world.log').read_text()


def test_mission_script_exit_codes_and_parameters(tmp_path):
    """mission.sh --param reaches the nodes (world.rate paces the mission), an incomplete
    mission exits 3 unless --allow-incomplete, a bad parameter exits 2 before any node."""
    scenario = tmp_path / 'short.json'
    scenario.write_text(json.dumps({
        'format': 'replanner.scenario/1', 'name': 'too-short', 'seed': 0, 'width': 12,
        'length': 12, 'max_steps': 3, 'uav_starts': [[0, 0], [11, 11]],
        'pois': [[6, 0], [0, 6], [11, 4]], 'no_fly_zones': []}))
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}

    def mission(out, *extra):
        return subprocess.run(
            ['bash', str(ROOT / 'scripts' / 'mission.sh'), '--scenario', str(scenario),
             '--out', str(tmp_path / out), '--timeout', '120', *extra, '--', '--episodes',
             '300', '--cache', str(tmp_path / 'cache')],
            capture_output=True, text=True, env=env)
    done = mission('short run', '--param', 'world.rate:=2')    # signed, a space in the path
    assert done.returncode == 3, done.stderr
    assert 'incomplete: 3 of 3 POIs left at step 3' in done.stderr.splitlines()[-1]
    out = tmp_path / 'short run'
    timing = json.loads((out / 'timing.json').read_text())
    assert timing['steps'] == 3 and timing['wall_seconds'] >= (3 - 1) / 2
    assert 'rate: 2.0' in (out / 'params.yaml').read_text()
    assert (out / 'keys' / 'roster.json').exists() and (out / 'tables' / 'uav_1.npz').exists()
    config = tmp_path / 'mine.yaml'
    config.write_text('/**:\n  ros__parameters:\n    world:\n      rate: 2.0\n')
    done = mission('allowed', '--config', str(config), '--allow-incomplete')
    assert done.returncode == 0, done.stderr
    assert 'as allowed' in done.stdout
    timing = json.loads((tmp_path / 'allowed' / 'timing.json').read_text())
    assert timing['wall_seconds'] >= (3 - 1) / 2
    done = mission('bad', '--param', 'world.rat:=2')
    assert done.returncode == 2 and 'world.rat' in done.stderr
    assert not (tmp_path / 'bad').exists()
    done = mission('bad', '--param', 'planner:=qlearning')
    assert done.returncode == 2 and 'set by this script' in done.stderr


def test_world_script_parameters_beat_the_shared_file_and_the_config(tmp_path, small_scenario):
    """world.sh --config (a file with a node-name key, which rcl would rank above every
    -p) and --param: the --param value wins, then the config's, then replanner.yaml's;
    without --out the node starts too."""
    from rcl_interfaces.srv import GetParameters
    write_json(tmp_path / 'scenario.json', small_scenario.to_json())
    config = tmp_path / 'mine.yaml'
    config.write_text('world:\n  ros__parameters:\n    reward:\n      alpha: 0.3\n'
                      '      beta: 0.2\n    world:\n      rate: 2.0\n')
    env = ros_env()
    # Someone plants a file under the name the merged parameters will have: not trusted.
    import hashlib
    merged = subprocess.run([str(BIN / 'replanner'), 'params', '--config', str(config),
                             '--param', 'reward.alpha:=0.1', '--param', 'world.rate:=3'],
                            capture_output=True, text=True, check=True).stdout
    planted = ROOT / '.cache' / 'params' / f'{hashlib.sha256(merged.encode()).hexdigest()[:16]}.yaml'
    planted.parent.mkdir(parents=True, exist_ok=True)
    planted.write_text(merged.replace('world.rate: 3.0', 'world.rate: 9.0'))
    world = subprocess.Popen(
        ['bash', str(ROOT / 'scripts' / 'world.sh'), '--scenario', str(tmp_path / 'scenario.json'),
         '--config', str(config), '--param', 'reward.alpha:=0.1', '--param', 'world.rate:=3'],
        env=env, stdout=open(tmp_path / 'world.log', 'w'), stderr=subprocess.STDOUT)
    watcher = StepWatcher()
    try:
        client = watcher.node.create_client(GetParameters, '/world/get_parameters')
        assert watcher.wait_for(client.service_is_ready, timeout=30.0), \
            (tmp_path / 'world.log').read_text()
        future = client.call_async(GetParameters.Request(
            names=['reward.alpha', 'reward.beta', 'world.rate', 'learning.gamma']))
        assert watcher.wait_for(future.done, timeout=10.0)
        values = [v.double_value for v in future.result().values]
    finally:
        watcher.close()
        stop([world])
    assert values == [0.1, 0.2, 3.0, 0.95]


def test_mission_script_flies_on_when_a_uav_process_is_killed(tmp_path, small_scenario):
    """SIGKILL one UAV process of scripts/mission.sh mid-mission: a UAV lost, not a failed
    run; the others complete every POI (a node that refuses its input stops the run)."""
    write_json(tmp_path / 'scenario.json', small_scenario.to_json())
    out = tmp_path / 'm'
    mission = subprocess.Popen(
        ['bash', str(ROOT / 'scripts' / 'mission.sh'), '--scenario', str(tmp_path / 'scenario.json'),
         '--out', str(out), '--timeout', '120', '--param', 'world.rate:=2', '--param',
         'world.lost_after:=1.0', '--', '--episodes', '1500', '--cache', str(tmp_path / 'cache')],
        env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watcher = StepWatcher()
    try:
        assert watcher.wait_for_step(2, timeout=90.0)
        victim = next(pid for pid in os.listdir('/proc') if pid.isdigit() and _cmdline(pid)
                      .count(str(out)) and '--nodes uav_1 ' in _cmdline(pid))
        os.kill(int(victim), signal.SIGKILL)
        stdout, stderr = mission.communicate(timeout=120)
    finally:
        watcher.close()
        if mission.poll() is None:
            mission.send_signal(signal.SIGINT)
            mission.wait(timeout=30)
    assert mission.returncode == 0, stderr
    assert 'process of UAV 1 died' in stderr and 'flies on' in stderr
    result = json.loads((out / 'result.json').read_text())
    assert result['gc'] == 100.0 and result['market_breaches'] == []
    assert len(result['paths'][1]) - 1 < result['steps']


def _cmdline(pid: str) -> str:
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode()
    except OSError:
        return ''
