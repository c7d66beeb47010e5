"""The world rules as a PettingZoo ``ParallelEnv``, one agent per UAV, for other learners.

The same :class:`~replanner_world.world.World` (moves, no-fly zones, collisions, POI
completion) and the same reward function as every mission here (:func:`step_reward`), with
no market: each UAV's goals are the open POIs it has not visited yet (the uncoordinated
``qlearning`` setting of the paper), its shaping target the nearest of them.

- ``possible_agents``: ``uav_0`` ... ``uav_{n-1}``; a lost UAV is never lost here.
- action: ``Discrete(9)``, hover then the king moves N, NE, E, SE, S, SW, W, NW; an agent
  left out of ``step``'s actions hovers, and an action outside the space (or an unknown
  agent) raises ``ValueError``.
- observation: a dict of ``observation``, float32 in [0, 1]: the UAV's own cell (x, y
  scaled to the grid), the step as a share of ``max_steps``, then every UAV's cell, and
  every POI's cell, the share of its visits still needed and whether this UAV has visited
  it (a POI that has not appeared yet shows as cell (0, 0) needing nothing: no agent knows
  of it; one that moved shows where it is now); and ``action_mask`` (int8): 1 for every action the rules do not refuse from here (a
  move into a no-fly zone or off the grid is refused: the UAV stays and pays
  ``nfz_penalty``).
- the episode ends (terminations) when every POI has had its visits, or is cut off
  (truncations) at ``max_steps``; then ``agents`` is empty.

``env.result(planner)`` is the ``replanner.result/1`` document of the episode so far (GC,
TTR, DT, EAR, collisions, NFZ violations), as the world node writes it.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .metrics import build_result
from .reward import RewardConfig, step_reward
from .rules import N_ACTIONS
from .scenario import Scenario, load_scenario, scenario_from_json
from .world import World

GAMMA = 0.95
"""The discount of the shaping term (``learning.gamma`` of config/replanner.yaml)."""


def parallel_env(scenario, reward: RewardConfig = RewardConfig(), gamma: float = GAMMA):
    """The environment of ``scenario``: a path (a config YAML with a ``scenario`` block, or a
    ``replanner.scenario/1`` JSON), a ``replanner.scenario/1`` dict, or a Scenario."""
    return ReplannerParallelEnv(_scenario(scenario), reward, gamma)


def _scenario(scenario) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, dict):
        return scenario_from_json(scenario)
    if isinstance(scenario, (str, Path)):
        return load_scenario(scenario)
    raise TypeError(f'expected a scenario path, dict or Scenario, got {type(scenario).__name__}')


class ReplannerParallelEnv(ParallelEnv):
    metadata = {'name': 'replanner_v0', 'render_modes': [], 'is_parallelizable': True}

    def __init__(self, scenario: Scenario, reward: RewardConfig = RewardConfig(),
                 gamma: float = GAMMA):
        self.scenario = scenario
        self.reward_config = reward
        self.gamma = gamma
        self.render_mode = None
        self.possible_agents = [f'uav_{u}' for u in range(scenario.n_uavs)]
        self._index = {agent: u for u, agent in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._world = World(scenario)
        grid = scenario.grid
        self._scale = np.array([max(grid.width - 1, 1), max(grid.length - 1, 1)], np.float32)
        self._needed = np.array(scenario.redundancy, dtype=np.float32)
        self._rewards = np.zeros(scenario.n_uavs)

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str):
        s = self.scenario
        size = 3 + 2 * s.n_uavs + 4 * s.n_pois
        return spaces.Dict({
            'observation': spaces.Box(0.0, 1.0, (size,), dtype=np.float32),
            'action_mask': spaces.Box(0, 1, (N_ACTIONS,), dtype=np.int8)})

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str):
        return spaces.Discrete(N_ACTIONS)

    def reset(self, seed=None, options=None):
        """A new episode from the scenario's starts (the world is deterministic: ``seed``
        only seeds the action spaces' sampling)."""
        self._world.reset()
        self._rewards[:] = 0.0
        self.agents = list(self.possible_agents)
        if seed is not None:
            for i, agent in enumerate(self.possible_agents):
                self.action_space(agent).seed(seed + i)
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions: dict):
        s, w = self.scenario, self._world
        if not self.agents:
            raise RuntimeError('the episode is over: reset the environment')
        if not isinstance(actions, dict):
            raise ValueError(f'actions: a dict of agent -> action, not {type(actions).__name__}')
        chosen = np.zeros(s.n_uavs, dtype=np.int64)     # an agent not in actions hovers
        for agent, action in actions.items():
            if agent not in self.agents:
                raise ValueError(f'actions[{agent!r}]: no such agent in this episode '
                                 f'(agents: {", ".join(self.agents)})')
            if not self.action_space(agent).contains(action):
                raise ValueError(f'actions[{agent!r}]: {action!r} is not an action of '
                                 f'{self.action_space(agent)} (0 hovers, 1-8 move)')
            chosen[self._index[agent]] = int(action)
        goals = ((w.known_remaining > 0) & ~w.visited)[None]
        old, moving = w.cells[None].copy(), w.alive[None].copy()
        out = w.step(chosen)
        visited = out.visited[0]
        rewarded = (visited >= 0) & goals[0, np.arange(s.n_uavs), np.maximum(visited, 0)]
        step_rewards = step_reward(self.reward_config, self.gamma, s.max_steps, w.step_count,
                                   w.distances, old, out, self._targets(old[0], goals[0]),
                                   goals, rewarded[None], moving)[0]
        self._rewards += step_rewards
        agents = self.agents
        observations = self._observations()
        rewards = {a: float(step_rewards[self._index[a]]) for a in agents}
        terminations = {a: bool(w.terminated) for a in agents}
        truncations = {a: bool(w.truncated) for a in agents}
        infos = {a: {} for a in agents}
        if w.done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _targets(self, cells: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Each UAV's nearest goal (straight line), -1 for none: its shaping target."""
        far = np.where(goals, self._world.distances[cells], np.inf)
        return np.where(goals.any(axis=1), far.argmin(axis=1), -1)[None]

    def _observations(self) -> dict:
        w, s = self._world, self.scenario
        grid = s.grid
        cells = np.array([grid.cell(c) for c in w.cells], dtype=np.float32) / self._scale
        where = np.array([c or (0, 0) for c in s.board_cells(w.step_count)], np.float32)
        pois = np.column_stack([where / self._scale, w.known_remaining / self._needed])
        clock = np.float32(min(w.step_count / s.max_steps, 1.0))
        refused = grid.refused[w.cells]
        out = {}
        for agent in self.agents:
            u = self._index[agent]
            vector = np.concatenate([cells[u], [clock], cells.ravel(),
                                     np.column_stack([pois, w.visited[u]]).ravel()])
            out[agent] = {'observation': vector.astype(np.float32),
                          'action_mask': (~refused[u]).astype(np.int8)}
        return out

    def result(self, planner: str = 'external') -> dict:
        """The ``replanner.result/1`` document of the episode so far."""
        return build_result(self.scenario, planner, self._world, self._rewards, {})

    def render(self):
        return None

    def close(self):
        pass
