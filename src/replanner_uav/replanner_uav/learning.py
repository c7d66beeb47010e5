"""The Q-learning update both the batched trainer and a flying UAV apply.

A transition teaches the table about every goal at once: the move is the same whichever POI
the UAV heads for, only the reward differs (it arrives or not). The table has no clock, so
the POI reward's fall with time is learned as its equivalent, a constant cost per step
until arrival (see :mod:`replanner_world.reward`).
"""
from __future__ import annotations

import numpy as np

from replanner_world.reward import euclidean_to
from replanner_world.rules import collisions_of
from replanner_world.scenario import Scenario

from .config import Settings
from .kernels import q_update


class GoalUpdate:
    """The all-goals update for one scenario and settings; tables are (uavs, cells, goals,
    actions) arrays updated in place."""

    def __init__(self, scenario: Scenario, settings: Settings):
        self.scenario = scenario
        self.settings = settings
        self.dist = euclidean_to(scenario.width, scenario.length, scenario.poi_cells)
        self.poi_of_cell = np.full(scenario.grid.n_cells, -1, dtype=np.int64)
        self.poi_of_cell[scenario.poi_cells] = np.arange(scenario.n_pois)

    def __call__(self, q, uavs, old, actions, new, moving, travel, violations,
                 collisions) -> np.ndarray:
        """Update ``q`` for the transitions (flat arrays, one entry each); returns V at the
        new cells, (transitions, goals)."""
        cfg, reward = self.settings.learning, self.settings.reward
        shared = (reward.base(travel, violations, collisions)
                  - reward.time_cost(self.scenario.max_steps)).astype(np.float32)
        v_next = np.empty((len(old), self.scenario.n_pois), dtype=np.float32)
        q_update(q, uavs, old, actions, new, moving, shared, self.dist, self.poi_of_cell[new],
                 np.float32(reward.poi_reward), np.float32(cfg.gamma),
                 np.float32(reward.alpha), np.float32(cfg.learning_rate), v_next)
        return v_next


class OnlineLearner:
    """One flying UAV keeps learning from its own moves, tick after tick."""

    def __init__(self, uav: int, values: np.ndarray, scenario: Scenario, settings: Settings):
        self.uav = uav
        self.q = values[None]               # a view: the UAV's own table learns in place
        self.scenario = scenario
        self.update = GoalUpdate(scenario, settings)
        self.transitions = 0

    def learn(self, before, action: int, after) -> None:
        """``before``/``after``: the ticks around the UAV's ``action``."""
        grid = self.scenario.grid
        old = np.array([grid.index(c) for c in before.cells])
        new = np.array([grid.index(c) for c in after.cells])
        alive = np.array(before.alive) & np.array(after.alive)
        collisions, _ = collisions_of(old[None], new[None], alive[None])
        me = self.uav
        self.update(self.q, np.zeros(1, dtype=np.int64), old[me:me + 1],
                    np.array([action]), new[me:me + 1], np.ones(1, dtype=bool),
                    grid.travel[old[me:me + 1], action], grid.refused[old[me:me + 1], action],
                    collisions[0, me:me + 1])
        self.transitions += 1
