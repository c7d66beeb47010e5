"""The shell scripts: help, and one clear error with exit code 2 for bad arguments."""
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ['setup', 'fly', 'test', 'mission', 'world', 'uav', 'evaluate']


@pytest.mark.parametrize('name', SCRIPTS)
def test_every_script_has_help(name):
    done = subprocess.run(['bash', str(ROOT / 'scripts' / f'{name}.sh'), '--help'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.startswith('Usage:')


@pytest.mark.parametrize('name, args, says', [
    ('mission', ['--scenario', 'a.yaml', '--out', 'o', '--planner', 'random'], '--planner'),
    ('mission', ['--out', 'o'], '--scenario'),
    ('mission', ['--scenario', 'a', '--out', 'o', '--timeout', 'soon'], '--timeout'),
    ('mission', ['--scenario', 'a', '--out', 'o', '--uavs-per-process', '0'],
     '--uavs-per-process'),
    ('mission', ['--scenario', 'a', '--out', 'o', '--uavs-per-process', '00'],
     '--uavs-per-process'),                    # zero however written: never a loop
    ('mission', ['--scenario', 'a', '--out', 'o', '--timeout', '000'], '--timeout'),
    ('mission', ['--scenario', 'a', '--out'], '--out needs'),
    ('mission', ['--scenario', 'a', '--out', 'o', '--param'], '--param needs'),
    ('world', ['--scenario'], '--scenario needs'),
    ('uav', ['--scenario', 'a', '--table', 't', '--id'], '--id needs'),
    ('uav', ['--scenario', 'a', '--table', 't', '--id', 'one'], '--id'),
    ('world', ['--bogus'], 'unknown argument'),
    ('setup', ['--bogus'], 'unknown argument'),
])
def test_bad_arguments_exit_2(name, args, says):
    done = subprocess.run(['bash', str(ROOT / 'scripts' / f'{name}.sh'), *args],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and says in done.stderr


def test_setup_prints_one_line_per_stage():
    """Every stage runs (--reinstall); the installers' chatter (setuptools' editable-install
    banners among it) stays in the log, and only pip's own warnings may show."""
    done = subprocess.run(['bash', str(ROOT / 'scripts' / 'setup.sh'), '--reinstall'],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    lines = (done.stdout + done.stderr).splitlines()
    stages = [line for line in lines if line.startswith('setup.sh: ')]
    steps = [s.split(':')[1].split()[0] for s in stages if 'pip warned' not in s]
    assert steps == ['updating', 'installing', 'installing', '.venv']
    # At most one of pip's own warnings per stage (the rest are counted, in the log).
    warnings = [line for line in lines if not line.startswith('setup.sh: ')]
    assert all(line.startswith(('WARNING: ', 'ERROR: ')) for line in warnings), lines
    assert len(warnings) <= 3
    assert 'Editable installation' in (ROOT / '.venv' / 'setup.log').read_text()


def test_a_discovery_range_that_does_not_exist_is_refused():
    import os
    env = {**os.environ, 'REPLANNER_DISCOVERY_RANGE': 'PLANET'}
    done = subprocess.run(['bash', str(ROOT / 'scripts' / 'world.sh'), '--scenario', 'x.yaml'],
                          capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 2 and 'REPLANNER_DISCOVERY_RANGE' in done.stderr


def test_an_out_that_can_hold_no_mission_is_refused_before_anything_is_made(tmp_path):
    (tmp_path / 'file').write_text('x')
    (tmp_path / 'dir' / 'mission.mcap').mkdir(parents=True)
    for out, flags, says in ((tmp_path / 'file', [], '--out'),
                             (tmp_path / 'dir', ['--record'], '--record')):
        done = subprocess.run(['bash', str(ROOT / 'scripts' / 'mission.sh'), '--scenario',
                               str(ROOT / 'config' / 'case_study.yaml'), '--out', str(out),
                               *flags], capture_output=True, text=True, timeout=60)
        assert done.returncode == 2 and says in done.stderr, done.stderr
    assert sorted(p.name for p in tmp_path.rglob('*')) == ['dir', 'file', 'mission.mcap']
