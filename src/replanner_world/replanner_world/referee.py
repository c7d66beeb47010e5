"""The world's side of a mission, with no transport: publish a tick, take every live UAV's
action report, step the world, score it, and audit the market it overhears. The in-process
engine and the world node both run a mission through a :class:`Referee`.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from replanner_msgs_py.messages import ActionReport, Tick

from .audit import MarketAudit
from .metrics import build_result
from .reward import RewardConfig, step_reward
from .rules import HOVER, radio_groups
from .scenario import Scenario
from .world import World


class Referee:
    """One mission: the world, the UAVs' last reports, and the reward each UAV has earned."""

    def __init__(self, scenario: Scenario, reward: RewardConfig, gamma: float, planner: str,
                 comm_range: float = 0.0):
        self.scenario = scenario
        self.planner = planner
        self.comm_range = comm_range
        """The market's radio range (``market.comm_range``; 0: unlimited)."""
        self.unheld_while_split: list[str] = []
        """POIs whose contracts no live UAV held while the swarm was split into radio
        groups, as ``step N: ...`` (a lost UAV's, until a roll call reaches everyone)."""
        self.audit = MarketAudit(scenario.n_uavs)
        self.breaches: list[str] = []
        """Market audit findings, as ``step N: ...``."""
        self.reward = reward
        self.gamma = gamma
        self.world = World(scenario)
        self.rewards = np.zeros(scenario.n_uavs)
        self.roster = 0
        """The step from which the current set of live UAVs holds."""
        self.idle = np.zeros(scenario.n_uavs, dtype=bool)
        self.held: dict[int, tuple[tuple[int, ...], tuple[int, ...]]] = {}
        """Each UAV's contracts and contracts in trust, from its latest report."""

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
        w, grid, s = self.world, self.scenario.grid, self.scenario
        pois = s.board_cells(w.step_count) if s.dynamic else ()
        return Tick(
            step=w.step_count,
            roster=self.roster,
            cells=tuple(grid.cell(c) for c in w.cells),
            alive=tuple(bool(a) for a in w.alive),
            remaining=tuple(int(r) for r in self.world.known_remaining),
            visited=tuple(tuple(int(j) for j in np.flatnonzero(row)) for row in w.visited),
            idle=tuple(bool(i) for i in self.idle),
            done=w.done,
            pois=pois,
            board=s.last_change(w.step_count),
        )

    def lose(self, uav: int, ticked: bool = True) -> None:
        """A UAV is gone; when this step's tick is already out, the set of live UAVs holds
        from the next step."""
        self.world.lose(uav)
        self.roster = self.step + ticked

    def revive(self, uav: int) -> None:
        """A UAV is back, from the step about to be ticked."""
        self.world.revive(uav)
        self.roster = self.step

    def apply(self, reports: dict[int, ActionReport], assigned=None) -> None:
        """Step the world with the reports of this step; a live UAV without one hovers.

        Rewards follow the audited holdings: a UAV is rewarded for a POI only if its report
        holds a contract of it that no other live UAV's report also holds (economic), or
        if the POI is open and it has not visited it yet (qlearning). A centralized
        baseline gives the POIs it ``assigned`` to each UAV instead."""
        s, w = self.scenario, self.world
        self._check_market(reports)
        self.held.update({u: (r.contracts, r.trust) for u, r in reports.items()})
        actions = np.full(s.n_uavs, HOVER, dtype=np.int64)
        targets = np.full((1, s.n_uavs), -1, dtype=np.int64)
        goals = self._goals(reports, assigned)
        for uav, report in reports.items():
            actions[uav] = report.action
            targets[0, uav] = report.target
            self.idle[uav] = report.idle
        old, alive = w.cells[None].copy(), w.alive[None].copy()
        out = w.step(actions)
        visited = out.visited[0]
        rewarded = (visited >= 0) & goals[0, np.arange(s.n_uavs), np.maximum(visited, 0)]
        self.rewards += step_reward(self.reward, self.gamma, s.max_steps, w.step_count,
                                    w.distances, old, out, targets, goals, rewarded[None],
                                    alive)[0]

    def _goals(self, reports: dict[int, ActionReport], assigned) -> np.ndarray:
        s, w = self.scenario, self.world
        goals = np.zeros((1, s.n_uavs, s.n_pois), dtype=bool)
        if assigned is not None:
            for uav, pois in assigned.items():
                goals[0, uav, list(pois)] = True
            return goals
        if self.planner != 'economic':
            for uav in reports:
                goals[0, uav] = (self.world.known_remaining > 0) & ~w.visited[uav]
            return goals
        claims = Counter(c for r in reports.values() for c in {*r.contracts, *r.trust})
        for uav, report in reports.items():
            pois = [s.contract_pois[c] for c in report.contracts
                    if 0 <= c < len(s.contract_pois) and claims[c] == 1]
            goals[0, uav, pois] = True
        return goals

    def _check_market(self, reports: dict[int, ActionReport]) -> None:
        """Audit the holdings the UAVs settled on for this step (economic planner only)."""
        w = self.world
        if self.planner != 'economic' or self.roster > w.step_count:
            return   # a UAV was lost during this step: the next step's roll call re-places
        holdings = {u: tuple({*r.contracts, *r.trust}) for u, r in reports.items()
                    if w.alive[u]}
        twice, short = self.audit.findings(holdings, w.known_remaining,
                                           self.scenario.contract_pois)
        split = self.comm_range > 0 and len(radio_groups(
            [self.scenario.grid.cell(c) for c in w.cells], w.alive, self.comm_range)) > 1
        stamp = f'step {w.step_count}: '
        # Split into radio groups, no UAV can know that a contract has no holder (a lost
        # UAV's): not a breach of the market, until the swarm is one group again.
        (self.unheld_while_split if split else self.breaches).extend(stamp + b for b in short)
        self.breaches.extend(stamp + b for b in twice)

    def result(self) -> dict:
        result = build_result(self.scenario, self.planner, self.world, self.rewards,
                              self.audit.summary())
        result['market_breaches'] = list(self.breaches)
        result['market_excluded'] = self.audit.excluded()
        if self.comm_range > 0:
            result['unheld_while_split'] = list(self.unheld_while_split)
        result['unserved'] = self.unserved()
        return result

    def unserved(self) -> list[dict]:
        """The POIs still needing visits, with who held their contracts at the last report:
        ``holders`` meant to fly there, ``in_trust`` could find no UAV able to."""
        w, pois = self.world, self.scenario.contract_pois
        out = []
        for j in np.flatnonzero(w.remaining > 0):
            holders = [u for u, (own, _) in sorted(self.held.items())
                       if w.alive[u] and any(pois[c] == j for c in own if c < len(pois))]
            trust = [u for u, (_, kept) in sorted(self.held.items())
                     if w.alive[u] and any(pois[c] == j for c in kept if c < len(pois))]
            out.append({'poi': int(j), 'visits_left': int(w.remaining[j]), 'holders': holders,
                        'in_trust': trust})
        return out
