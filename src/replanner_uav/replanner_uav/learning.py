"""The Q-learning update both the batched trainer and a flying UAV apply.

A transition teaches the table about every goal at once: the move is the same whichever POI
the UAV heads for, only the reward differs (it arrives or not). The table has no clock, so
the POI reward's fall with time is learned as its equivalent, a constant cost per step
until arrival (see :mod:`replanner_world.reward`).
"""
from __future__ import annotations

import numpy as np

from replanner_world.reward import euclidean_to
from replanner_world.rules import HOVER, collisions_of
from replanner_world.scenario import Scenario

from .config import Settings
from .kernels import q_update


class GoalUpdate:
    """The all-goals update for one scenario and settings, on (uavs, cells, actions, goals)
    tables updated in place (see :mod:`replanner_uav.kernels`)."""

    def __init__(self, scenario: Scenario, settings: Settings):
        self.scenario = scenario
        self.settings = settings
        self.dist = euclidean_to(scenario.width, scenario.length, scenario.poi_cells)
        self.poi_of_cell = np.full(scenario.grid.n_cells, -1, dtype=np.int64)
        self.poi_of_cell[scenario.poi_cells] = np.arange(scenario.n_pois)

    def __call__(self, q, old, actions, new, moving, travel, violations, collisions,
                 goals: np.ndarray | None = None, targets: np.ndarray | None = None):
        """Update ``q`` for the transitions, (episodes, uavs) arrays whose column ``u`` is
        UAV ``u``'s. With ``goals`` ((episodes, uavs, goals) masks) or ``targets``, returns
        the targets (picked from ``goals``, or those given) and the greedy moves towards
        them from the new cells, as :func:`~replanner_uav.kernels.q_update` finds them."""
        cfg, reward = self.settings.learning, self.settings.reward
        shared = (reward.base(travel, violations, collisions)
                  - reward.time_cost(self.scenario.max_steps)).astype(np.float32)
        steer = goals is not None or targets is not None
        if targets is None:
            targets = np.empty(old.shape if steer else (0, 0), dtype=np.int64)
        greedy = np.empty(targets.shape, dtype=np.int64)
        q_update(q, old, actions, new, moving, shared, self.dist, self.poi_of_cell[new],
                 np.float32(reward.poi_reward), np.float32(cfg.gamma),
                 np.float32(reward.alpha), np.float32(cfg.learning_rate),
                 np.empty((0, 0, 0), dtype=bool) if goals is None else goals, targets, greedy,
                 HOVER)
        return (targets, greedy) if steer else None


class OnlineLearner:
    """One flying UAV keeps learning from its own moves, tick after tick."""

    def __init__(self, uav: int, values: np.ndarray, scenario: Scenario, settings: Settings):
        self.uav = uav
        self.q = values.transpose(0, 2, 1)[None]    # a view: the table learns in place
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
        self.update(self.q, *(np.asarray(x).reshape(1, 1) for x in (
            old[me], action, new[me], True, grid.travel[old[me], action],
            grid.refused[old[me], action], collisions[0, me])))
        self.transitions += 1
