"""The fast trainer: every UAV's table learns from batches of parallel episodes in numpy.

Each step of a batch moves every UAV of every episode (:class:`BatchWorld`), and every
transition updates the UAV's table for *all* goals at once
(:class:`replanner_uav.learning.GoalUpdate`). The behaviour is each planner's own:
``qlearning`` heads for the open POI its table values most, ``economic`` follows its tour
over the contracts the market gave it at the start of the batch. Exploration is
epsilon-greedy, epsilon decayed per episode.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from replanner_world.reward import step_reward
from replanner_world.rules import HOVER, N_ACTIONS, shortest_steps
from replanner_world.scenario import Scenario
from replanner_world.world import BatchWorld

from .config import Settings
from .mission import allocate
from .kernels import best_goals, greedy_actions, tour_targets
from .learning import GoalUpdate
from .qtable import QTable, action_max
from .uav import PLANNERS


@dataclass
class TrainStats:
    episodes: int = 0
    agent_steps: int = 0
    seconds: float = 0.0
    ear: list = field(default_factory=list)
    gc: list = field(default_factory=list)
    exploring: list = field(default_factory=list)
    """Per episode: did it start from random cells (exploring starts)?"""


class Trainer:
    """Trains one table per UAV of ``scenario`` for ``planner``."""

    def __init__(self, scenario: Scenario, settings: Settings, planner: str,
                 tables: list[QTable] | None = None):
        if planner not in PLANNERS:
            raise ValueError(f'planner must be one of {PLANNERS}')
        self.scenario = scenario
        self.settings = settings
        self.planner = planner
        cfg = settings.learning
        self.rng = np.random.default_rng([cfg.seed, scenario.seed, PLANNERS.index(planner)])
        if tables is None:
            tables = [QTable.fresh(scenario, u, cfg.q_init, self.rng)
                      for u in range(scenario.n_uavs)]
        self.tables = tables
        self.q = np.stack([t.values for t in tables])   # (uavs, cells, goals, actions)
        for u, table in enumerate(tables):
            table.values = self.q[u]                    # the tables view the trainer's array
        self.episodes_done = int(tables[0].meta.get('episodes', 0))
        self.update = GoalUpdate(scenario, settings)
        self.dist = self.update.dist
        region = shortest_steps(scenario.grid, int(scenario.start_cells[0])) >= 0
        region[scenario.poi_cells] = False
        self.start_region = np.flatnonzero(region)

    def train(self, episodes: int, progress=None) -> TrainStats:
        stats = TrainStats()
        started = time.perf_counter()
        batch = self.settings.learning.parallel_episodes
        left = episodes
        while left > 0:
            n = min(batch, left)
            ear, gc, exploring, steps = self._batch(n)
            stats.ear.extend(ear.tolist())
            stats.gc.extend(gc.tolist())
            stats.exploring.extend(exploring.tolist())
            stats.agent_steps += steps
            stats.episodes += n
            left -= n
            if progress is not None:
                progress(n)
        stats.seconds = time.perf_counter() - started
        for table in self.tables:
            table.meta.update(episodes=self.episodes_done, planner=self.planner,
                              settings=self.settings.to_json())
        return stats

    # -- one batch of parallel episodes --------------------------------------------------------

    def _batch(self, n: int):
        s, cfg = self.scenario, self.settings.learning
        world = BatchWorld(s, n)
        exploring = self.rng.random(n) < cfg.exploring_starts
        world.reset(self._starts(exploring))
        first = self.episodes_done
        epsilon = cfg.epsilon * cfg.epsilon_decay ** np.arange(first, first + n)
        self.episodes_done += n
        behaviour = self._behaviour(n)
        total = np.zeros((n, s.n_uavs))
        remaining = np.zeros((n, s.n_pois), dtype=np.int64)
        live = np.arange(n)                     # batch rows still simulated -> episode ids
        agent_steps = 0
        v_here = action_max(self.q[np.arange(s.n_uavs)[None, :], world.cells])
        for t in range(1, min(cfg.episode_steps, s.max_steps) + 1):
            moving = world.alive & world.running[:, None]
            targets, goals = behaviour.targets(world, v_here)
            actions = self._explore(world.cells, targets, epsilon[live])
            old = world.cells
            out = world.step(actions)
            rewarded = (out.visited >= 0) & behaviour.rewards(out.visited)
            total[live] += step_reward(self.settings.reward, cfg.gamma, s.max_steps, t,
                                       self.dist, old, out, targets, goals, rewarded, moving)
            v_here = self._update(old, actions, out, moving)
            agent_steps += int(moving.sum())
            if 2 * world.running.sum() < world.n:  # shed finished episodes: less work per step
                remaining[live] = world.remaining
                keep = np.flatnonzero(world.running)
                world.select(keep)
                behaviour.select(keep)
                v_here, live = v_here[keep], live[keep]
            if not world.running.any():
                break
        remaining[live] = world.remaining
        gc = 100.0 * (1.0 - remaining.sum(axis=1) / s.total_visits)
        return total.mean(axis=1), gc, exploring, agent_steps

    def _starts(self, exploring: np.ndarray) -> np.ndarray:
        """The scenario's starts, or for exploring episodes distinct random free cells of
        the region the UAVs fly in (never a POI: a visit must be flown to)."""
        s = self.scenario
        starts = np.repeat(s.start_cells[None, :], len(exploring), axis=0)
        for e in np.flatnonzero(exploring):
            starts[e] = self.rng.choice(self.start_region, size=s.n_uavs, replace=False)
        return starts

    def _explore(self, cells, targets, epsilon) -> np.ndarray:
        n, uavs = targets.shape
        greedy = greedy_actions(self.q, cells, targets, HOVER)
        explore = self.rng.random((n, uavs)) < epsilon[:, None]
        random = self.rng.integers(0, N_ACTIONS, size=(n, uavs))
        return np.where(explore, random, greedy)

    def _update(self, old, actions, out, moving) -> np.ndarray:
        """One Q-learning update per transition, for every goal; returns V at the new cells
        (the next step's behaviour reads it)."""
        n, uavs = old.shape
        v_next = self.update(self.q, np.tile(np.arange(uavs), n), old.ravel(), actions.ravel(),
                             out.cells.ravel(), moving.ravel(), out.travel.ravel(),
                             out.violations.ravel(), out.collisions.ravel())
        return v_next.reshape(n, uavs, self.scenario.n_pois)

    def _behaviour(self, n: int):
        if self.planner == 'qlearning':
            return _Greedy(self.scenario)
        seed = int(self.rng.integers(2**31))
        tours = allocate(self.scenario, [t.values for t in self.tables], self.settings, seed)
        return _Tours(self.scenario, tours, n, self.rng)


class _Greedy:
    """qlearning: head for the open POI the UAV's table values most; rewarded for any visit."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario

    def targets(self, world: BatchWorld, v_here):
        goals = (world.remaining[:, None, :] > 0) & ~world.visited
        return best_goals(v_here, goals), goals

    def rewards(self, visited) -> np.ndarray:
        return np.ones(visited.shape, dtype=bool)

    def select(self, rows) -> None:
        pass


class _Tours:
    """economic: follow the tour over held contracts; rewarded only for visits it holds.

    A UAV whose tour is done practises instead of hovering: it flies to a POI drawn at
    random, then another, so that its table also learns routes it may need after a trade.
    """

    def __init__(self, scenario: Scenario, tours: list[list[int]], n: int,
                 rng: np.random.Generator):
        length = max([len(t) for t in tours] + [1])
        self.tour = np.full((scenario.n_uavs, length + 1), -1, dtype=np.int64)
        self.held = np.zeros((scenario.n_uavs, scenario.n_pois), dtype=bool)
        for u, tour in enumerate(tours):
            self.tour[u, :len(tour)] = tour
            self.held[u, tour] = True
        self.pointer = np.zeros((n, scenario.n_uavs), dtype=np.int64)
        self.uavs = np.arange(scenario.n_uavs)[None, :]
        self.rng = rng
        self.poi_cells = scenario.poi_cells
        self.practice = rng.integers(0, scenario.n_pois, size=(n, scenario.n_uavs))

    def targets(self, world: BatchWorld, v_here):
        there = self.poi_cells[self.practice] == world.cells
        if there.any():
            self.practice[there] = self.rng.integers(0, len(self.poi_cells), size=int(there.sum()))
        targets = tour_targets(self.tour, self.pointer, world.remaining, world.visited,
                               self.practice)
        goals = self.held[None] & (world.remaining[:, None, :] > 0) & ~world.visited
        return targets, goals

    def rewards(self, visited) -> np.ndarray:
        return self.held[self.uavs, np.maximum(visited, 0)]

    def select(self, rows) -> None:
        self.pointer = self.pointer[rows]
        self.practice = self.practice[rows]
