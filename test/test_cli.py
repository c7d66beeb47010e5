"""The replanner command: help, end-to-end runs, and one clear error for bad input."""
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from replanner_uav.cli import main
from replanner_uav.config import SECTIONS

ROOT = Path(__file__).resolve().parents[1]
SUBCOMMANDS = ['scenario', 'train', 'fly', 'tables', 'keys', 'check', 'evaluate', 'bench']

SMALL_YAML = {'world': {'ros__parameters': {'scenario': {
    'name': 'cli-small', 'width': 12, 'length': 12, 'uav_count': 3, 'poi_count': 5,
    'nfz_fraction': 0.08, 'nfz_block_min': 1, 'nfz_block_max': 3, 'redundancy': [1],
    'max_steps': 60, 'seed': 2}}}}


@pytest.fixture
def small_yaml(tmp_path):
    path = tmp_path / 'small.yaml'
    path.write_text(yaml.safe_dump(SMALL_YAML))
    return path


def run(*args, cwd=None):
    return subprocess.run([sys.executable, '-m', 'replanner_uav.cli', *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize('command', [None] + SUBCOMMANDS)
def test_every_subcommand_has_help(command):
    args = ['--help'] if command is None else [command, '--help']
    with pytest.raises(SystemExit) as done:
        main(args)
    assert done.value.code == 0


def test_config_file_keys_are_exactly_the_dataclass_fields():
    params = yaml.safe_load((ROOT / 'config' / 'replanner.yaml').read_text())
    sections = params['/**']['ros__parameters']
    assert set(sections) == set(SECTIONS)
    for name, cls in SECTIONS.items():
        assert set(sections[name]) == {f.name for f in dataclasses.fields(cls)}, name
        assert cls(**sections[name]) == cls()          # the file states the defaults


def test_fly_end_to_end_is_reproducible_and_checkable(tmp_path, small_yaml):
    outs = []
    for i in range(2):
        out = tmp_path / f'r{i}.json'
        done = run('fly', '--scenario', small_yaml, '--planner', 'economic', '--episodes', 600,
                   '--out', out, '--cache', tmp_path / 'cache')
        assert done.returncode == 0, done.stderr
        assert out.with_suffix('.png').stat().st_size > 1000
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    assert run('check', tmp_path / 'r0.json').returncode == 0
    tampered = json.loads(outs[0])
    tampered['dt'] += 1.0
    (tmp_path / 'bad.json').write_text(json.dumps(tampered))
    done = run('check', tmp_path / 'bad.json')
    assert done.returncode == 1 and 'dt' in done.stdout


def test_train_writes_tables_and_curve_and_fly_uses_them(tmp_path, small_yaml):
    tables = tmp_path / 'tables'
    done = run('train', '--scenario', small_yaml, '--planner', 'qlearning', '--episodes', 300,
               '--tables', tables, '--curve', tmp_path / 'curve.csv')
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tables.glob('*.npz')) == ['uav_0.npz', 'uav_1.npz',
                                                            'uav_2.npz']
    rows = (tmp_path / 'curve.csv').read_text().splitlines()
    assert rows[0] == 'episode,ear,gc,exploring_start' and len(rows) == 301
    done = run('train', '--scenario', small_yaml, '--planner', 'qlearning', '--episodes', 100,
               '--tables', tables, '--resume')
    assert done.returncode == 0, done.stderr
    rows = (tables / 'curve.csv').read_text().splitlines()
    assert rows[1].startswith('301,') and len(rows) == 101
    scenario_json = tmp_path / 's.json'
    assert run('scenario', '--scenario', small_yaml, '--out', scenario_json).returncode == 0
    done = run('fly', '--scenario', scenario_json, '--planner', 'qlearning', '--tables', tables,
               '--out', tmp_path / 'q.json')
    assert done.returncode == 0, done.stderr
    assert json.loads((tmp_path / 'q.json').read_text())['planner'] == 'qlearning'


def bad_yaml(tmp_path, **scenario):
    body = json.loads(json.dumps(SMALL_YAML))
    body['world']['ros__parameters']['scenario'].update(scenario)
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(body))
    return path


@pytest.mark.parametrize('make, field', [
    (lambda t: bad_yaml(t, speed=3), 'scenario.speed'),
    (lambda t: bad_yaml(t, width='wide'), 'scenario.width'),
    (lambda t: bad_yaml(t, poi_count=500), 'scenario.nfz_fraction'),
    (lambda t: t / 'missing.yaml', 'missing.yaml'),
    (lambda t: (t / 'x.yaml').write_text('a: [1,') and t / 'x.yaml', 'x.yaml'),
    (lambda t: (t / 's.txt').write_text('') and t / 's.txt', '--scenario'),
])
def test_bad_scenario_exits_2_naming_the_field(tmp_path, make, field):
    out = tmp_path / 'out' / 'r.json'
    done = run('fly', '--scenario', make(tmp_path), '--planner', 'economic', '--out', out,
               '--cache', tmp_path / 'cache')
    assert done.returncode == 2
    assert done.stderr.count('\n') == 1 and field in done.stderr
    assert not out.exists() and not (tmp_path / 'cache').exists()


def test_bad_config_exits_2_naming_the_field(tmp_path, small_yaml):
    config = tmp_path / 'c.yaml'
    config.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'learning': {'gamma': 1.5}}}}))
    done = run('train', '--scenario', small_yaml, '--config', config, '--tables', tmp_path / 't')
    assert done.returncode == 2 and 'learning.gamma' in done.stderr
    config.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'market': {'cash': 1}}}}))
    done = run('train', '--scenario', small_yaml, '--config', config, '--tables', tmp_path / 't')
    assert done.returncode == 2 and 'market.cash' in done.stderr
    assert not (tmp_path / 't').exists()


def test_unreadable_table_exits_2(tmp_path, small_yaml):
    tables = tmp_path / 'tables'
    tables.mkdir()
    for u in range(3):
        (tables / f'uav_{u}.npz').write_bytes(b'garbage')
    out = tmp_path / 'r.json'
    done = run('fly', '--scenario', small_yaml, '--planner', 'economic', '--tables', tables,
               '--out', out)
    assert done.returncode == 2 and 'uav_0.npz' in done.stderr
    assert not out.exists()


@pytest.mark.parametrize('flags', [['--episodes', '-3'], ['--episodes', 'many'],
                                   ['--planner', 'random']])
def test_bad_flags_exit_2(small_yaml, flags, tmp_path):
    done = run('fly', '--scenario', small_yaml, '--out', tmp_path / 'r.json',
               *(flags if '--planner' in flags else ['--planner', 'economic', *flags]))
    assert done.returncode == 2


def test_bench_prints_throughput(small_yaml):
    done = run('bench', '--scenario', small_yaml, '--episodes', 64, '--planner', 'qlearning')
    assert done.returncode == 0, done.stderr
    assert 'agent-steps/s' in done.stdout and 'episodes/s' in done.stdout


def test_fly_a_baseline_needs_no_tables(tmp_path, small_yaml):
    out = tmp_path / 'ssi.json'
    done = run('fly', '--scenario', small_yaml, '--planner', 'ssi-minimax', '--out', out,
               '--cache', tmp_path / 'cache')
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())['planner'] == 'ssi-minimax'
    assert not (tmp_path / 'cache').exists()


def test_fly_with_faults_records_them_and_is_reproducible(tmp_path, small_yaml):
    outs = []
    for i in range(2):
        out = tmp_path / f'f{i}.json'
        done = run('fly', '--scenario', small_yaml, '--planner', 'economic', '--episodes', 600,
                   '--out', out, '--cache', tmp_path / 'cache', '--faults',
                   'loss=0.2,duplicate=0.1,reorder=0.2', '--fault-seed', 3, '--kill', '1@0+40')
        assert done.returncode == 0, done.stderr
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    result = json.loads(outs[0])
    faults = result['faults']
    assert faults['model'] == {'loss': 0.2, 'duplicate': 0.1, 'reorder': 0.2}
    assert faults['seed'] == 3 and faults['kills'] == ['1@0+40']
    assert faults['killed'][0]['uav'] == 1 and faults['injected']['lost'] > 0
    assert result['gc'] == 100.0 and result['market_breaches'] == []
    assert len(result['paths'][1]) < len(result['paths'][0])        # UAV 1 stopped flying


@pytest.mark.parametrize('flags, field', [
    (['--faults', 'loss=2'], 'faults.loss'),
    (['--faults', 'lose=0.1'], 'faults'),
    (['--faults', 'loss=abc'], 'faults.loss'),
    (['--kill', '9@1'], 'kill'),
    (['--kill', '1'], 'kill'),
    (['--kill', '1@-3'], 'kill'),
])
def test_bad_fault_flags_exit_2_naming_the_field(small_yaml, flags, field, tmp_path):
    out = tmp_path / 'r.json'
    done = run('fly', '--scenario', small_yaml, '--planner', 'economic', '--out', out,
               '--cache', tmp_path / 'cache', *flags)
    assert done.returncode == 2 and field in done.stderr, done.stderr
    assert not out.exists()


def test_keys_makes_a_private_key_per_member_and_a_roster(tmp_path, small_yaml):
    done = run('keys', '--scenario', small_yaml, '--out', tmp_path / 'keys')
    assert done.returncode == 0, done.stderr
    names = sorted(p.name for p in (tmp_path / 'keys').glob('*.key'))
    assert names == ['operator.key', 'uav_0.key', 'uav_1.key', 'uav_2.key', 'world.key']
    assert all(((tmp_path / 'keys' / n).stat().st_mode & 0o077) == 0 for n in names)
    roster = json.loads((tmp_path / 'keys' / 'roster.json').read_text())
    assert roster['format'] == 'replanner.roster/1' and len(roster['keys']) == 5
