"""The reward function, written once for the learner, the engine and the world's EAR.

Per UAV and step:

    r = - step_cost - move_cost * distance - nfz_penalty * violations
        - collision_penalty * collisions
        + poi_value(t)                          if the UAV is rewarded for a visit this step
        + alpha * (d(s, g) - gamma * d(s', g))  own proximity to its target g (shaping)
        - beta * share of its goals that another UAV is nearer to

``d`` is the straight-line distance in cells. The alpha term is potential-based shaping
(Ng et al., 1999), so it speeds learning without changing which routes are best. The beta
term compares the UAV's goals with the others' positions; the goal-conditioned table has no
other UAVs in its state, so this term enters the episode reward (EAR) but not the Q-target.
Nor has the table a clock: it learns the falling POI reward as the equivalent cost per step
(:meth:`RewardConfig.time_cost`) plus the full reward on arrival.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from replanner_msgs_py.schema import require


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward (the ``reward`` block of config/replanner.yaml)."""

    poi_reward: float = 100.0
    """Reward for a visit at step 0."""
    time_decay: float = 0.5
    """Share of ``poi_reward`` lost, linearly, by the step limit: the reward falls with time."""
    step_cost: float = 1.0
    """Cost of every step a UAV spends in the mission."""
    move_cost: float = 0.1
    """Cost per cell of distance flown (diagonals count sqrt 2)."""
    nfz_penalty: float = 10.0
    """Penalty per refused move into a no-fly zone or off the grid."""
    collision_penalty: float = 20.0
    """Penalty per collision the UAV is part of."""
    alpha: float = 0.5
    """Weight of the UAV's own proximity to its target (potential-based shaping)."""
    beta: float = 0.5
    """Weight of the others' proximity to the UAV's goals."""

    def __post_init__(self):
        require(self.poi_reward > 0, 'reward.poi_reward', 'must be positive')
        require(0.0 <= self.time_decay <= 1.0, 'reward.time_decay', 'must be in [0, 1]')
        for name in ('step_cost', 'move_cost', 'nfz_penalty', 'collision_penalty', 'alpha',
                     'beta'):
            require(getattr(self, name) >= 0, f'reward.{name}', 'must be non-negative')

    def poi_value(self, step, max_steps: int):
        """Reward of a visit made at ``step`` (scalar or array)."""
        return self.poi_reward * (1.0 - self.time_decay * np.minimum(step, max_steps) / max_steps)

    def time_cost(self, max_steps: int) -> float:
        """What a step of delay takes off a visit's reward: a reward falling linearly with
        time is, summed over an approach, a constant cost per step until arrival. The
        goal-conditioned table, whose state has no clock, learns the fall in this form."""
        return self.poi_reward * self.time_decay / max_steps

    def base(self, travel, violations, collisions):
        """The part of the reward that every goal shares."""
        return (-self.step_cost - self.move_cost * travel - self.nfz_penalty * violations
                - self.collision_penalty * collisions)

    def shaping(self, gamma: float, before, after):
        return self.alpha * (before - gamma * after)


def euclidean_to(grid_width: int, grid_length: int, targets: np.ndarray) -> np.ndarray:
    """Straight-line distance from every flat cell to each target flat cell: (cells, targets)."""
    xs, ys = np.divmod(np.arange(grid_width * grid_length), grid_length)
    tx, ty = np.divmod(np.asarray(targets), grid_length)
    return np.hypot(xs[:, None] - tx[None, :], ys[:, None] - ty[None, :]).astype(np.float32)


@numba.njit(cache=True, nogil=True)
def others_nearer(dist, cells, goals, alive):
    """Per world and UAV, the share of its goals that another live UAV is strictly nearer to.

    ``dist`` is (cells, goals); ``cells`` and ``alive`` are (worlds, uavs); ``goals`` is a
    (worlds, uavs, goals) mask. UAVs without goals get 0. (Plain loops, compiled: in numpy
    this one term cost as much as the rest of a training step.)
    """
    worlds, uavs, n_goals = goals.shape
    share = np.zeros((worlds, uavs))
    for w in range(worlds):
        for u in range(uavs):
            count = 0
            nearer = 0
            for g in range(n_goals):
                if not goals[w, u, g]:
                    continue
                count += 1
                mine = dist[cells[w, u], g]
                for v in range(uavs):
                    if v != u and alive[w, v] and dist[cells[w, v], g] < mine:
                        nearer += 1
                        break
            if count:
                share[w, u] = nearer / count
    return share


def step_reward(cfg: RewardConfig, gamma: float, max_steps: int, step: int,
                dist: np.ndarray, old_cells: np.ndarray, out, targets: np.ndarray,
                goals: np.ndarray, rewarded: np.ndarray, moving: np.ndarray) -> np.ndarray:
    """Each UAV's reward for one step of a batch of worlds, as the module docstring defines.

    ``out`` is the world's :class:`~replanner_world.world.BatchStep`; ``targets`` (worlds,
    uavs) the POI each UAV flew towards (-1: none); ``goals`` its goal set; ``rewarded``
    whether its visit this step earns the POI reward; ``moving`` who took part in the step.
    """
    r = cfg.base(out.travel, out.violations, out.collisions)
    r = r + np.where(rewarded, cfg.poi_value(step, max_steps), 0.0)
    target = np.maximum(targets, 0)
    before, after = dist[old_cells, target], dist[out.cells, target]
    r = r + np.where(targets >= 0, cfg.shaping(gamma, before, after), 0.0)
    r = r - cfg.beta * others_nearer(dist, out.cells, goals, moving)
    return np.where(moving, r, 0.0)
