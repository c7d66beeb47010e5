"""Shared fixtures: a small scenario and tables trained on it once per session."""
import pytest

from replanner_uav.config import Settings
from replanner_uav.trainer import Trainer
from replanner_world.scenario import ScenarioConfig, generate

SMALL = ScenarioConfig(name='small-14x14', width=14, length=14, uav_count=3, poi_count=6,
                       nfz_fraction=0.1, nfz_block_min=2, nfz_block_max=3, max_steps=80,
                       seed=3)


def small_settings(episodes=3000) -> Settings:
    settings = Settings().with_learning(episodes=episodes, episode_steps=80,
                                        parallel_episodes=128, epsilon_decay=0.999)
    return settings


@pytest.fixture(scope='session')
def small_scenario():
    return generate(SMALL)


@pytest.fixture(scope='session')
def small_tables(small_scenario):
    """Tables per planner, trained the same way."""
    tables = {}
    for planner in ('economic', 'qlearning'):
        trainer = Trainer(small_scenario, small_settings(), planner)
        trainer.train(small_settings().learning.episodes)
        tables[planner] = [t.values for t in trainer.tables]
    return tables
