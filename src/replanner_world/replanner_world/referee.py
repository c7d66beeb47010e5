"""The world's side of a mission, with no transport: publish a tick, take every live UAV's
action report, step the world, score it, and audit the market it overhears. The in-process
engine and the world node both run a mission through a :class:`Referee`.
"""
from __future__ import annotations

import numpy as np

from replanner_msgs_py.messages import ActionReport, Tick

from .audit import MarketAudit
from .metrics import build_result
from .reward import RewardConfig, euclidean_to, step_reward
from .rules import HOVER
from .scenario import Scenario
from .world import World


class Referee:
    """One mission: the world, the UAVs' last reports, and the reward each UAV has earned."""

    def __init__(self, scenario: Scenario, reward: RewardConfig, gamma: float, planner: str):
        self.scenario = scenario
        self.planner = planner
        self.audit = MarketAudit()
        self.breaches: list[str] = []
        """Market audit findings, as ``step N: ...``."""
        self.reward = reward
        self.gamma = gamma
        self.world = World(scenario)
        self.dist = euclidean_to(scenario.width, scenario.length, scenario.poi_cells)
        self.rewards = np.zeros(scenario.n_uavs)
        self._alive_checked = tuple([True] * scenario.n_uavs)
        self.idle = np.zeros(scenario.n_uavs, dtype=bool)

    @property
    def done(self) -> bool:
        return self.world.done

    @property
    def step(self) -> int:
        return self.world.step_count

    def hear(self, message) -> None:
        """A market message or heartbeat the world overheard."""
        self.audit.hear(message)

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

    def revive(self, uav: int) -> None:
        self.world.revive(uav)

    def apply(self, reports: dict[int, ActionReport]) -> None:
        """Step the world with the reports of this step; a live UAV without one hovers."""
        s, w = self.scenario, self.world
        self._check_market()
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

    def _check_market(self) -> None:
        """Audit the holdings the UAVs settled on for this step (economic planner only)."""
        w = self.world
        changed, self._alive_checked = self._alive_checked != tuple(w.alive), tuple(w.alive)
        if self.planner != 'economic' or changed:
            return   # a UAV was just lost: its contracts are shared out at the next tick
        found = self.audit.breaches(w.step_count, w.alive, w.remaining,
                                    self.scenario.contract_pois)
        self.breaches.extend(f'step {w.step_count}: {b}' for b in found)

    def result(self) -> dict:
        result = build_result(self.scenario, self.planner, self.world, self.rewards,
                              self.audit.summary())
        result['market_breaches'] = list(self.breaches)
        return result
