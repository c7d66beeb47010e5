"""The fast trainer: every UAV's table learns from batches of parallel episodes in numpy.

Each step of a batch moves every UAV of every episode (:class:`BatchWorld`), and every
transition updates the UAV's table for *all* goals at once
(:class:`replanner_uav.learning.GoalUpdate`, on the layout :mod:`replanner_uav.kernels`
describes). The behaviour is each planner's own:
``qlearning`` heads for the open POI its table values most, ``economic`` follows its tour
over the contracts the market gave it at the start of the batch. Exploration is
epsilon-greedy, epsilon decayed per episode.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from replanner_world.rules import HOVER, N_ACTIONS, shortest_steps
from replanner_world.scenario import Scenario
from replanner_world.world import BatchWorld

from .config import Settings
from .mission import allocate
from .kernels import (add_step_rewards, best_goals, cell_values, close_goals, greedy_actions,
                      open_goals, tour_targets)
from .learning import GoalUpdate
from .qtable import QTable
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
        # Every UAV's table in one (uavs, cells, actions, goals) array; each QTable views its
        # part (its values stay (cells, goals, actions)).
        self.q_by_action = np.empty(
            (scenario.n_uavs, scenario.grid.n_cells, N_ACTIONS, scenario.n_pois), np.float32)
        if tables is None:
            tables = [QTable.fresh(scenario, u, cfg.q_init, self.rng, out=self._view(u))
                      for u in range(scenario.n_uavs)]
        else:
            for u, table in enumerate(tables):
                view = self._view(u)
                if table.values.shape != view.shape or table.values.dtype != view.dtype:
                    raise ValueError(f'table of UAV {u}: expected {view.dtype} {view.shape}, '
                                     f'got {table.values.dtype} {table.values.shape}')
                view[...] = table.values
                table.values = view
        self.tables = tables
        self.episodes_done = int(tables[0].meta.get('episodes', 0))
        self.update = GoalUpdate(scenario, settings)
        self.dist = self.update.dist
        region = shortest_steps(scenario.grid, int(scenario.start_cells[0])) >= 0
        region[scenario.poi_cells] = False
        self.start_region = np.flatnonzero(region)

    def _view(self, uav: int) -> np.ndarray:
        """UAV ``uav``'s table as (cells, goals, actions), a view of :attr:`q_by_action`."""
        return self.q_by_action[uav].transpose(0, 2, 1)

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
        goals = open_goals(behaviour.held, world.remaining, world.visited)
        targets = behaviour.first_targets(self.q_by_action, world, goals)
        greedy = greedy_actions(self.q_by_action, world.cells, targets, HOVER)
        steps = min(cfg.episode_steps, s.max_steps)
        for t in range(1, steps + 1):
            moving = world.alive & world.running[:, None]
            actions = self._explore(greedy, epsilon[live])
            old = world.cells
            out = world.step(actions)
            self._add_rewards(total, live, t, old, out, targets, goals, behaviour, moving)
            close_goals(goals, out.visited, world.remaining)        # the goals of step t + 1
            agent_steps += int(moving.sum())
            kept = slice(None)
            if 2 * world.running.sum() < world.n:  # shed finished episodes: less work per step
                remaining[live] = world.remaining
                kept = np.flatnonzero(world.running)
                world.select(kept)
                behaviour.select(kept)
                live = live[kept]
            targets, greedy = self._learn(behaviour, world, kept, t < steps, goals, old,
                                          actions, out, moving)
            goals = goals[kept]
            if not world.running.any():
                break
        remaining[live] = world.remaining
        gc = 100.0 * (1.0 - remaining.sum(axis=1) / s.total_visits)
        return total.mean(axis=1), gc, exploring, agent_steps

    def _learn(self, behaviour, world, kept, more, goals, old, actions, out, moving):
        """The update of this step's transitions. It also picks the next step's greedy
        moves (and for qlearning its targets) while the rows are in the cache: returns
        targets and moves for the ``kept`` episodes. The economic targets come from the
        tours, which may draw practice POIs at random: they are drawn here, where the next
        step would draw them, and not at all after the last step (``more`` false)."""
        if behaviour.by_value:
            targets = None
        else:
            targets = np.full(old.shape, -1, dtype=np.int64)
            if more:
                targets[kept] = behaviour.targets(world)
        targets, greedy = self.update(self.q_by_action, old, actions, out.cells, moving,
                                      out.travel, out.violations, out.collisions,
                                      goals if behaviour.by_value else None, targets)
        return targets[kept], greedy[kept]

    def _add_rewards(self, total, live, t, old, out, targets, goals, behaviour, moving):
        """Each UAV's reward for step ``t`` (:func:`replanner_world.reward.step_reward`) into
        its episode's ``total``."""
        reward, gamma = self.settings.reward, self.settings.learning.gamma
        rewarded = (out.visited >= 0) & behaviour.rewards(out.visited)
        add_step_rewards(total, live, reward.base(out.travel, out.violations, out.collisions),
                         reward.poi_value(t, self.scenario.max_steps), rewarded, self.dist,
                         old, out.cells, targets, goals, moving, np.float32(reward.alpha),
                         np.float32(gamma), reward.beta)

    def _starts(self, exploring: np.ndarray) -> np.ndarray:
        """The scenario's starts, or for exploring episodes distinct random free cells of
        the region the UAVs fly in (never a POI: a visit must be flown to)."""
        s = self.scenario
        starts = np.repeat(s.start_cells[None, :], len(exploring), axis=0)
        for e in np.flatnonzero(exploring):
            starts[e] = self.rng.choice(self.start_region, size=s.n_uavs, replace=False)
        return starts

    def _explore(self, greedy, epsilon) -> np.ndarray:
        n, uavs = greedy.shape
        explore = self.rng.random((n, uavs)) < epsilon[:, None]
        random = self.rng.integers(0, N_ACTIONS, size=(n, uavs))
        return np.where(explore, random, greedy)

    def _behaviour(self, n: int):
        if self.planner == 'qlearning':
            return _Greedy(self.scenario)
        seed = int(self.rng.integers(2**31))
        tours = allocate(self.scenario, [t.values for t in self.tables], self.settings, seed)
        return _Tours(self.scenario, tours, n, self.rng)


class _Greedy:
    """qlearning: head for the open POI the UAV's table values most; rewarded for any visit.

    The update, which has V at the UAVs' new cells at hand, picks the next targets.
    """

    by_value = True     # the targets are picked by value, in the update

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.held = np.ones((scenario.n_uavs, scenario.n_pois), dtype=bool)

    def first_targets(self, q, world: BatchWorld, goals):
        return best_goals(cell_values(q, world.cells), goals)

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

    by_value = False

    def first_targets(self, q, world: BatchWorld, goals):
        return self.targets(world)

    def targets(self, world: BatchWorld):
        there = self.poi_cells[self.practice] == world.cells
        if there.any():
            self.practice[there] = self.rng.integers(0, len(self.poi_cells), size=int(there.sum()))
        return tour_targets(self.tour, self.pointer, world.remaining, world.visited,
                            self.practice)

    def rewards(self, visited) -> np.ndarray:
        return self.held[self.uavs, np.maximum(visited, 0)]

    def select(self, rows) -> None:
        self.pointer = self.pointer[rows]
        self.practice = self.practice[rows]
