"""The world's side of a mission, with no transport: publish a tick, take every live UAV's
action report, step the world, score it. The in-process engine and the world node both run
a mission through a :class:`Referee`.
"""
from __future__ import annotations

import numpy as np

from replanner_msgs_py.messages import ActionReport, Tick

from .metrics import build_result
from .reward import RewardConfig, euclidean_to, step_reward
from .rules import HOVER
from .scenario import Scenario
from .world import World


class Referee:
    """One mission: the world, the UAVs' last reports, and the reward each UAV has earned."""

    def __init__(self, scenario: Scenario, reward: RewardConfig, gamma: float):
        self.scenario = scenario
        self.reward = reward
        self.gamma = gamma
        self.world = World(scenario)
        self.dist = euclidean_to(scenario.width, scenario.length, scenario.poi_cells)
        self.rewards = np.zeros(scenario.n_uavs)
        self.idle = np.zeros(scenario.n_uavs, dtype=bool)

    @property
    def done(self) -> bool:
        return self.world.done

    @property
    def step(self) -> int:
        return self.world.step_count

    def tick(self) -> Tick:
        w, grid = self.world, self.scenario.grid
        return Tick(
            step=w.step_count,
            cells=tuple(grid.cell(c) for c in w.cells),
            alive=tuple(bool(a) for a in w.alive),
            remaining=tuple(int(r) for r in w.remaining),
            visited=tuple(tuple(int(j) for j in np.flatnonzero(row)) for row in w.visited),
            idle=tuple(bool(i) for i in self.idle),
            done=w.done,
        )

    def lose(self, uav: int) -> None:
        self.world.lose(uav)

    def apply(self, reports: dict[int, ActionReport]) -> None:
        """Step the world with the reports of this step; a live UAV without one hovers."""
        s, w = self.scenario, self.world
        actions = np.full(s.n_uavs, HOVER, dtype=np.int64)
        targets = np.full((1, s.n_uavs), -1, dtype=np.int64)
        goals = np.zeros((1, s.n_uavs, s.n_pois), dtype=bool)
        for uav, report in reports.items():
            actions[uav] = report.action
            targets[0, uav] = report.target
            goals[0, uav, list(report.goals)] = True
            self.idle[uav] = report.idle
        old, alive = w.cells[None].copy(), w.alive[None].copy()
        out = w.step(actions)
        visited = out.visited[0]
        rewarded = (visited >= 0) & goals[0, np.arange(s.n_uavs), np.maximum(visited, 0)]
        self.rewards += step_reward(self.reward, self.gamma, s.max_steps, w.step_count,
                                    self.dist, old, out, targets, goals, rewarded[None],
                                    alive)[0]

    def result(self, planner: str, messages: dict) -> dict:
        return build_result(self.scenario, planner, self.world, self.rewards, messages)
