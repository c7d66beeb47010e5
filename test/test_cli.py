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
SUBCOMMANDS = ['scenario', 'train', 'fly', 'tables', 'params', 'keys', 'check', 'outcome',
               'evaluate', 'bench']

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
    (['--faults', 'loss=0.1,loss=0.2'], 'faults.loss: given twice'),
    (['--kill', '1@0', '--kill', '1@5'], 'killed twice'),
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


def _too_short(tmp_path, max_steps=3):
    """The small map with too few steps to reach every POI."""
    data = json.loads(json.dumps(SMALL_YAML))
    data['world']['ros__parameters']['scenario']['max_steps'] = max_steps
    path = tmp_path / 'short.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_fly_exits_3_for_an_incomplete_mission_unless_allowed(tmp_path):
    scenario, cache = _too_short(tmp_path), tmp_path / 'cache'
    args = ('fly', '--scenario', scenario, '--planner', 'economic', '--episodes', 300,
            '--cache', cache, '--out', tmp_path / 'r.json')
    done = run(*args)
    assert done.returncode == 3, done.stderr
    why, = done.stderr.splitlines()
    assert 'incomplete' in why and '--allow-incomplete' in why
    assert json.loads((tmp_path / 'r.json').read_text())['ttr'] is None
    allowed = run(*args, '--allow-incomplete')
    assert allowed.returncode == 0 and 'as allowed' in allowed.stdout
    assert allowed.stderr == ''


def test_outcome_exit_codes(tmp_path, small_yaml):
    out = tmp_path / 'r.json'
    assert run('fly', '--scenario', small_yaml, '--planner', 'economic', '--episodes', 600,
               '--out', out, '--cache', tmp_path / 'cache').returncode == 0
    complete = json.loads(out.read_text())
    assert complete['gc'] == 100.0
    done = run('outcome', out)
    assert done.returncode == 0 and done.stdout.endswith(': complete\n')
    # Every UAV lost at step 1 (or counted lost for a while at the end): still a mission
    # that did not complete.
    lost = dict(complete, paths=[p[:2] for p in complete['paths']], visits=[], gc=0.0,
                ttr=None)
    (tmp_path / 'lost.json').write_text(json.dumps(lost))
    done = run('outcome', tmp_path / 'lost.json')
    assert done.returncode == 3
    assert 'UAVs lost by then' in done.stderr and '--allow-incomplete' in done.stderr
    done = run('outcome', tmp_path / 'lost.json', '--allow-incomplete')
    assert done.returncode == 0 and 'as allowed' in done.stdout
    breached = dict(complete, market_breaches=['step 3: contract 2 held by UAVs 0 and 1'])
    (tmp_path / 'breached.json').write_text(json.dumps(breached))
    for extra in ((), ('--allow-incomplete',)):
        done = run('outcome', tmp_path / 'breached.json', *extra)
        assert done.returncode == 4 and 'market breaches' in done.stderr
    (tmp_path / 'bad.json').write_text('{"format": "replanner.result/1"}')
    done = run('outcome', tmp_path / 'bad.json')
    assert done.returncode == 2 and 'bad.json' in done.stderr
    # A reader ignores a field it does not know (with a warning), not another format.
    (tmp_path / 'extra.json').write_text(json.dumps(dict(complete, provenance={'by': 'x'})))
    for command in ('outcome', 'check'):
        done = run(command, tmp_path / 'extra.json')
        assert done.returncode == 0 and 'provenance' in done.stderr, command
    (tmp_path / 'later.json').write_text(json.dumps(dict(complete, format='replanner.result/9')))
    for command in ('outcome', 'check'):
        done = run(command, tmp_path / 'later.json')
        assert done.returncode == 2 and 'format' in done.stderr, command


def test_params_merges_checks_and_writes_one_node_file(tmp_path):
    config = tmp_path / 'mine.yaml'
    config.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'market': {'capital': 500.0}, 'world': {'tick_resend': 0.25}}}}))
    out = tmp_path / 'params.yaml'
    done = run('params', '--config', config, '--param', 'world.rate:=5', '--param',
               'learning.episodes:=100', '--out', out)
    assert done.returncode == 0, done.stderr
    params = yaml.safe_load(out.read_text())['/**']['ros__parameters']
    assert params['world.tick_resend'] == 0.25 and params['world.rate'] == 5.0
    assert params['market.capital'] == 500.0 and params['learning.episodes'] == 100
    shared = yaml.safe_load((ROOT / 'config' / 'replanner.yaml').read_text())
    assert {k: params[f'reward.{k}'] for k in shared['/**']['ros__parameters']['reward']} \
        == shared['/**']['ros__parameters']['reward']
    # The file reads back as the same settings, and a UAV node's own name is one too.
    done = run('params', '--config', out, '--param', 'learning:=true', '--param',
               'learning.seed:=4')
    again = yaml.safe_load(done.stdout)['/**']['ros__parameters']
    assert again['learning'] is True and again['learning.seed'] == 4
    assert again['market.capital'] == 500.0 and again['world.rate'] == 5.0
    for bad, field in ((('--param', 'world.rat:=5'), 'world.rat'),
                       (('--param', 'world.rate:=-5'), 'world.rate'),
                       (('--param', 'rate=5'), 'param rate=5'),
                       (('--param', 'learnin:=true'), 'learnin: unknown key'),
                       (('--param', 'wrld.rate:=5'), 'wrld')):
        done = run('params', *bad, '--out', tmp_path / 'no.yaml')
        assert done.returncode == 2 and field in done.stderr, done.stderr
    assert not (tmp_path / 'no.yaml').exists()


def test_the_tools_work_the_same_from_any_directory(tmp_path, small_yaml):
    from replanner_uav.cli import build_parser
    parser = build_parser()
    defaults = [parser.parse_args(['bench']).scenario,
                parser.parse_args(['tables', '--scenario', 'x', '--planner', 'economic']).cache,
                parser.parse_args(['evaluate']).out, parser.parse_args(['evaluate']).cache]
    for default in defaults:
        assert Path(default).is_absolute() and Path(default).is_relative_to(ROOT), default
    assert Path(defaults[0]).is_file()
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    done = run('tables', '--scenario', small_yaml, '--planner', 'economic', '--episodes', 50,
               '--cache', 'cache', cwd=elsewhere)
    assert done.returncode == 0, done.stderr
    printed = Path(done.stdout.strip())
    assert printed.is_absolute() and printed.is_relative_to(elsewhere / 'cache')
    assert (printed / 'uav_0.npz').is_file()


@pytest.mark.parametrize('sizes', ['7', '3,x', ''])
def test_bench_mission_refuses_sizes_it_has_no_run_for(sizes):
    done = run('bench', 'mission', '--sizes', sizes)
    assert done.returncode == 2 and '--sizes' in done.stderr


def test_the_mission_benchmark_counts_a_process_clock_once_per_process():
    from replanner_uav.missionbench import Run, record, rows
    timing = {'uavs': 4, 'steps': 10, 'wall_seconds': 2.0, 'ticks_per_second': 5.0,
              'rounds': 5, 'round_ms_median': 3.0, 'round_ms_p95': 9.0}
    stats = [{'pid': 11, 'process_cpu_seconds': 0.5, 'received': {'a': 30, 'b': 10}},
             {'pid': 11, 'process_cpu_seconds': 0.6, 'received': {'a': 20}},
             {'pid': 12, 'process_cpu_seconds': 0.2, 'received': {'a': 20}},
             {'pid': 12, 'process_cpu_seconds': 0.2, 'received': {'a': 40}}]
    result = {'gc': 100.0, 'messages': {'auctions': 11, 'turn_passes': 9}}
    r = record(Run('x.yaml', 2), timing, result, stats, True)
    assert r['received_per_uav_step'] == 3.0           # (40 + 20 + 20 + 40) / 4 / 10
    assert r['market_rounds'] == 5 and r['auctions'] == 11
    assert r['received_per_uav_round'] == 6.0          # 30 / 5
    assert r['cpu_ms_per_uav_step'] == 20.0            # (0.6 + 0.2) s / (4 x 10)
    assert rows([r])[-1].endswith('| 3.0 | 6.0 | 20.0 | yes |')


def test_the_dds_bench_measures_a_reliable_delivery_to_every_subscriber():
    pytest.importorskip('rclpy')
    from replanner_uav import ddsbench
    record = ddsbench.run(2, messages=40, size=300)
    assert record['delivered'] == 100.0 and record['subscribers'] == 2
    assert record['receive_us'] > 0 and record['publish_us'] > 0
    assert ddsbench.rows([record])[-1].startswith('| 2 | 300 | 40 | 100.0 | ')


@pytest.mark.parametrize('target', ['dds', 'mission', 'allocation'])
def test_a_bench_refuses_an_out_it_could_never_write_before_it_runs(tmp_path, target):
    (tmp_path / 'file').write_text('')
    done = run('bench', target, '--out', str(tmp_path / 'file' / 'table.md'))
    assert done.returncode == 2 and '--out' in done.stderr
    done = run('bench', target, '--out', str(tmp_path))
    assert done.returncode == 2 and 'is a directory' in done.stderr


def test_a_baseline_has_no_messages_to_record(tmp_path):
    done = run('fly', '--scenario', ROOT / 'config' / 'case_study.yaml', '--planner', 'greedy',
               '--out', tmp_path / 'r.json', '--record', tmp_path / 'm.mcap')
    assert done.returncode == 2 and 'record' in done.stderr
    assert not (tmp_path / 'm.mcap').exists() and not (tmp_path / 'r.json').exists()


def test_check_recomputes_a_faulty_mission_from_its_recording_alone(tmp_path, small_yaml):
    """Loss, duplicates, reordering and a UAV lost mid-mission: the recording still gives
    the result's paths (the lost UAV's ends early) and metrics."""
    recording = tmp_path / 'mission.mcap'
    done = run('fly', '--scenario', small_yaml, '--planner', 'economic', '--episodes', 600,
               '--out', tmp_path / 'r.json', '--cache', tmp_path / 'cache', '--faults',
               'loss=0.2,duplicate=0.1,reorder=0.2', '--kill', '1@0+40', '--record', recording)
    assert done.returncode == 0, done.stderr
    done = run('check', recording)
    assert done.returncode == 0 and 'consistent with the recording' in done.stdout, done.stdout
    (tmp_path / 'junk.mcap').write_bytes(b'\x89MCAP0\r\n' + b'\0' * 64)
    done = run('check', tmp_path / 'junk.mcap')
    assert done.returncode == 2 and 'junk.mcap' in done.stderr, done.stderr
    done = run('check', tmp_path / 'none.mcap')
    assert done.returncode == 2 and 'no such recording' in done.stderr


def test_fly_refuses_an_output_it_could_never_write_before_it_flies(tmp_path):
    done = run('fly', '--scenario', ROOT / 'config' / 'case_study.yaml', '--planner',
               'economic', '--out', tmp_path / 'r.json', '--record', tmp_path)
    assert done.returncode == 2 and '--record' in done.stderr and 'directory' in done.stderr
    assert not list(tmp_path.iterdir())


def test_check_compares_the_fields_the_format_defines(tmp_path, small_yaml):
    out = tmp_path / 'r.json'
    done = run('fly', '--scenario', small_yaml, '--planner', 'greedy', '--out', out)
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    for visit in result['visits']:
        visit['by'] = 'another writer'
    out.write_text(json.dumps(result))
    done = run('check', out)
    assert done.returncode == 0 and 'consistent' in done.stdout, done.stdout


@pytest.mark.parametrize('flags, named', [
    (['--out', 'x.json', '--png', 'x.json'], '--png'),
    (['--out', 'x.json', '--record', 'x.json'], '--record'),
    (['--out', 'x.json', '--png', 'x.mcap', '--record', 'x.mcap'], '--record'),
    (['--out', 'x.json', '--record', 'x.png'], '--record'),
])
def test_fly_refuses_two_outputs_that_are_one_file(tmp_path, flags, named):
    done = run('fly', '--scenario', ROOT / 'config' / 'case_study.yaml', '--planner',
               'economic', *flags, cwd=tmp_path)
    assert done.returncode == 2 and named in done.stderr, done.stderr
    assert not list(tmp_path.iterdir())


def test_the_range_bench_tables_say_what_was_measured():
    from replanner_uav import rangebench
    records = [{'map': 'm', 'uavs': 3, 'range': r, 'ttr': t, 'dt': d, 'gc': 100.0,
                'trades': 2, 'breaches': 0}
               for r, t, d in ((5.0, 120, 300.0), (10.0, None, 250.0), (15.0, 100, 200.0),
                               (20.0, 100, 200.0), (30.0, 100, 200.0), (0.0, 100, 200.0))]
    rows = rangebench.rows(records)
    assert rows[2] == '| 3 | 5 | 1/1 | 1.20, 1.20 | 1.50, 1.50 | 2 | 0 |'
    assert rows[3].startswith('| 3 | 10 | 1/1 | 2.01, 2.01 |')     # incomplete: 201 steps
    assert rows[-1].startswith('| 3 | unlimited | 1/1 | 1.00, 1.00 |')
    losses = rangebench.loss_rows([{'map': 'm', 'range': 5.0, 'kill': '1@40', 'gc': 90.0,
                                    'ttr': None, 'breaches': 0, 'unheld': 7}])
    assert losses[2] == '| m | 5 | 1@40 | 90 | None | 0 | 7 |'
    assert losses[-1] == '0 of 1 complete with no breach'


def test_a_paths_mismatch_names_the_first_uav_and_step_that_differ():
    from replanner_uav.cli import _first_difference
    said = [[[0, 0], [0, 1], [0, 2]], [[5, 5], [5, 6]]]
    assert _first_difference(said, [said[0], [[5, 5], [6, 6]]]) == \
        ('UAV 1 at step 1: [5, 6]', '[6, 6]')
    assert _first_difference(said, [said[0][:2], said[1]]) == \
        ('UAV 0 at step 2: [0, 2]', 'the end of its path')


def test_bench_adversary_runs_the_schedules_it_is_asked_for_and_finds_no_violation():
    done = run('bench', 'adversary', '--schedules', 30, '--steps', 20)
    assert done.returncode == 0, done.stderr
    head, *counts = done.stdout.strip().splitlines()
    ran = int(head.split()[0])
    assert ran >= 30 and 'no violation' in head and 'at most 20 adversary moves' in head
    moves = dict(line.strip().rsplit(': ', 1) for line in counts)
    assert int(moves['deliveries']) > 0 and int(moves['loss notices told']) > 0


def test_bench_adversary_reports_a_violation_with_exit_1(monkeypatch, capsys):
    """A market that breaks an invariant is reported, with the schedule, and exit code 1."""
    from replanner_uav import adversary
    from replanner_uav.cli import main

    def broken(self):
        raise AssertionError('contract 0 held by UAVs [0, 1]')
    monkeypatch.setattr(adversary.MarketMachine, 'market_invariants', broken)
    assert main(['bench', 'adversary', '--schedules', '3']) == 1
    assert 'VIOLATION' in capsys.readouterr().out


@pytest.mark.parametrize('flag', ['--schedules', '--steps'])
def test_bench_adversary_refuses_a_count_that_is_not_positive(flag):
    done = run('bench', 'adversary', flag, 0)
    assert done.returncode == 2 and flag in done.stderr


@pytest.mark.parametrize('rounds', [1, 100_001])
def test_a_round_cap_the_auction_ids_cannot_number_exits_2_naming_it(tmp_path, rounds):
    config = tmp_path / 'c.yaml'
    config.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'market': {'max_rounds': rounds}}}}))
    done = run('params', '--config', config)
    assert done.returncode == 2 and 'market.max_rounds' in done.stderr
