"""The paper's case study at full scale: 40x40, 3 UAVs, 20 POIs, 25,000 training episodes.

Both planners are trained the same way (the default settings, the paper's hyperparameters)
and each flies the mission once with its own tables.
"""
from pathlib import Path

import pytest

from replanner_uav.config import Settings
from replanner_uav.mission import fly
from replanner_uav.trainer import Trainer
from replanner_world.metrics import replay
from replanner_world.scenario import load_scenario

CASE = Path(__file__).resolve().parents[1] / 'config' / 'case_study.yaml'


@pytest.fixture(scope='module')
def results():
    scenario = load_scenario(CASE)
    settings = Settings()
    out = {}
    for planner in ('economic', 'qlearning'):
        trainer = Trainer(scenario, settings, planner)
        trainer.train(settings.learning.episodes)
        out[planner] = fly(scenario, [t.values for t in trainer.tables], planner, settings)
    return out


def test_economic_completes_the_case_study_safely(results):
    eco = results['economic']
    assert eco['gc'] == 100.0
    assert eco['collisions'] == 0
    assert eco['nfz_violations'] == 0
    assert replay(eco)['ttr'] == eco['ttr']


def test_economic_beats_qlearning_on_time_and_distance(results):
    eco, ql = results['economic'], results['qlearning']
    assert eco['dt'] < ql['dt']
    # A qlearning mission that never completes has no TTR: the whole step limit is its time.
    ql_time = ql['ttr'] if ql['ttr'] is not None else ql['scenario']['max_steps'] + 1
    assert eco['ttr'] < ql_time
