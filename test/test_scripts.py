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
    ('uav', ['--scenario', 'a', '--table', 't', '--id', 'one'], '--id'),
    ('world', ['--bogus'], 'unknown argument'),
    ('setup', ['--bogus'], 'unknown argument'),
])
def test_bad_arguments_exit_2(name, args, says):
    done = subprocess.run(['bash', str(ROOT / 'scripts' / f'{name}.sh'), *args],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and says in done.stderr
