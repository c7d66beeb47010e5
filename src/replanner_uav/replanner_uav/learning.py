"""The Q-learning update both the batched trainer and a flying UAV apply.

A transition teaches the table about every goal at once: the move is the same whichever POI
the UAV heads for, only the reward differs (it arrives or not). The table has no clock, so
the POI reward's fall with time is learned as its equivalent, a constant cost per step
until arrival (see :mod:`replanner_world.reward`).
"""
from __future__ import annotations

import numpy as np

from replanner_world.reward import euclidean_to
from replanner_world.rules import HOVER, N_ACTIONS, collisions_of, shortest_steps
from replanner_world.scenario import Scenario

from .config import Settings
from .kernels import q_update


class GoalUpdate:
    """The all-goals update for one scenario and settings, on (uavs, cells, actions, goals)
    tables updated in place (see :mod:`replanner_uav.kernels`)."""

    def __init__(self, scenario: Scenario, settings: Settings):
        self.scenario = scenario
        self.settings = settings
        self.place(scenario.board(0))

    def place(self, board: np.ndarray) -> None:
        """Learn towards the POIs where ``board`` (flat cells, -1: not known) has them; a
        goal not known yet learns nothing of where it will be."""
        s = self.scenario
        board = np.asarray(board, dtype=np.int64)
        known = board >= 0
        self.board = board.copy()
        self.dist = euclidean_to(s.width, s.length, np.where(known, board, 0)) * known
        self.poi_of_cell = np.full(s.grid.n_cells, -1, dtype=np.int64)
        self.poi_of_cell[board[known]] = np.flatnonzero(known)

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
        if after.pois:
            board = tick_board(grid, after.pois)
            if not np.array_equal(board, self.update.board):
                self.update.place(board)
        old = np.array([grid.index(c) for c in before.cells])
        new = np.array([grid.index(c) for c in after.cells])
        alive = np.array(before.alive) & np.array(after.alive)
        collisions, _ = collisions_of(old[None], new[None], alive[None])
        me = self.uav
        self.update(self.q, *(np.asarray(x).reshape(1, 1) for x in (
            old[me], action, new[me], True, grid.travel[old[me], action],
            grid.refused[old[me], action], collisions[0, me])))
        self.transitions += 1


def tick_board(grid, pois) -> np.ndarray:
    """A tick's POIs as flat cells, -1 for one not there yet."""
    return np.array([grid.index(c) if c else -1 for c in pois], dtype=np.int64)


PLANNING_SWEEPS = 200
"""Sweeps at most of :func:`learn_goal` (a sweep in order of distance from the goal carries
values along every shortest route at once, so it converges in a handful)."""


PESSIMISTIC = np.float32(-1e6)
"""Below any return a move can have: where :func:`learn_goal` starts a column."""


def learn_goal(values: np.ndarray, scenario: Scenario, settings: Settings, goal: int,
               cell: int, tolerance: float = 1e-4) -> int:
    """A POI appeared at, or moved to, flat ``cell``: learn goal ``goal``'s column of one
    UAV's (cells, goals, actions) table, in place, before flying there.

    It is the very update of :class:`GoalUpdate`, applied to every move of the UAV's own
    model of the map (the map and the move rules are public; collisions are not
    foreseeable and count nothing) with a learning rate of 1, which a deterministic model
    allows: Q-learning in the UAV's head, swept until no value changes by ``tolerance``.
    Values start from below any return, so they only rise. Cells that cannot reach ``cell``
    keep their values. Returns the sweeps it took.
    """
    grid, reward = scenario.grid, settings.reward
    steps = shortest_steps(grid, int(cell))
    near = np.flatnonzero(steps > 0)
    order = near[np.argsort(steps[near], kind='stable')]
    old = np.repeat(order, N_ACTIONS)[:, None]
    actions = np.tile(np.arange(N_ACTIONS), order.size)[:, None]
    new = grid.next_cell[old, actions]
    shared = (reward.base(grid.travel[old, actions], grid.refused[old, actions], 0)
              - reward.time_cost(scenario.max_steps)).astype(np.float32)
    dist = euclidean_to(scenario.width, scenario.length, np.array([cell]))
    reached = np.where(new == cell, 0, -1)
    q = np.ascontiguousarray(values[:, goal, :])[None, :, :, None]
    # From below: values only rise, each sweep nearest first settles them (what the column
    # knew of another cell would take hundreds of sweeps to unlearn, bounded by gamma).
    q[0, order] = PESSIMISTIC
    none = np.empty((0, 0), dtype=np.int64)
    for sweep in range(1, PLANNING_SWEEPS + 1):
        before = q[0, order, :, 0].copy()
        q_update(q, old, actions, new, np.ones(old.shape, dtype=bool), shared, dist, reached,
                 np.float32(reward.poi_reward), np.float32(settings.learning.gamma),
                 np.float32(reward.alpha), np.float32(1.0), np.empty((0, 0, 0), dtype=bool),
                 none, none, HOVER)
        if np.abs(q[0, order, :, 0] - before).max() < tolerance:
            break
    values[:, goal, :] = q[0, :, :, 0]
    return sweep
