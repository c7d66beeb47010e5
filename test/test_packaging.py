"""Each src/<pkg> is an ament_python package that colcon builds in a Jazzy workspace."""
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('replanner_msgs_py', 'replanner_world', 'replanner_uav')
SCRIPTS = {'replanner_world': ['world_node'], 'replanner_uav': ['uav_node', 'replanner']}


@pytest.mark.parametrize('package', PACKAGES)
def test_package_manifest(package):
    root = ET.parse(ROOT / 'src' / package / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == package
    assert root.find('export/build_type').text == 'ament_python'
    assert (ROOT / 'src' / package / 'resource' / package).exists()


def test_colcon_builds_the_workspace_with_symlinks(tmp_path):
    colcon = Path(sys.executable).parent / 'colcon'
    if not colcon.exists():
        pytest.skip('colcon is not installed')
    (tmp_path / 'src').mkdir()
    for package in PACKAGES:
        shutil.copytree(ROOT / 'src' / package, tmp_path / 'src' / package,
                        ignore=shutil.ignore_patterns('*.egg-info', '__pycache__'))
    env = dict(os.environ, AMENT_PREFIX_PATH=str(Path(sys.executable).parents[1]))
    done = subprocess.run([str(colcon), 'build', '--symlink-install'], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    install = tmp_path / 'install'
    for package in PACKAGES:
        assert (install / package / 'share' / 'ament_index' / 'resource_index' / 'packages'
                / package).exists()
        assert (install / package / 'share' / package / 'package.xml').exists()
        for script in SCRIPTS.get(package, []):
            assert (install / package / 'lib' / package / script).exists(), script
