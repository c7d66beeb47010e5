"""Where the tools find the repository's files and keep their caches, from any directory.

The repository is ``$REPLANNER_HOME`` if set, else the checkout these modules were installed
from (``scripts/setup.sh`` installs them editable), else the working directory.
"""
from __future__ import annotations

import os
from pathlib import Path


def repository() -> Path:
    if os.environ.get('REPLANNER_HOME'):
        return Path(os.environ['REPLANNER_HOME']).resolve()
    for parent in Path(__file__).resolve().parents:
        if (parent / 'config' / 'replanner.yaml').is_file() and (parent / 'src').is_dir():
            return parent
    return Path.cwd().resolve()


ROOT = repository()
TABLE_CACHE = ROOT / '.cache' / 'tables'
EVALUATION_CACHE = ROOT / '.cache' / 'evaluation'
CASE_STUDY = ROOT / 'config' / 'case_study.yaml'
EVALUATION_OUT = ROOT / 'out' / 'evaluation'
