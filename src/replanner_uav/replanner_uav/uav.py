"""One UAV's mind: its table, its wallet and tour, its market agent and how it picks moves.

The same :class:`UavBrain` flies in the in-process engine and inside the ROS node; it only
ever sees what a real UAV would: the public map, the world's broadcast state (positions,
which POIs still need visits) and the market's messages.
"""
from __future__ import annotations

import numpy as np

from replanner_msgs_py.messages import ActionReport, Caught, Heartbeat, Tick
from replanner_world.rules import HOVER, shortest_steps
from replanner_world.scenario import Scenario

from .config import PLANNERS, Settings
from .learning import learn_goal, tick_board
from .market import Bus, Holdings, MarketAgent
from .qtable import Legs, greedy_legs
from .tour import CostModel, Tour, TourValuer



class UavBrain:
    """Target choice and move choice for one UAV, and (economic planner) its market side."""

    def __init__(self, uav: int, scenario: Scenario, values: np.ndarray, planner: str,
                 settings: Settings, bus: Bus | None = None, training: bool = False):
        if planner not in PLANNERS:
            raise ValueError(f'planner must be one of {PLANNERS}, got {planner!r}')
        self.uav = uav
        self.bus = bus
        self.scenario = scenario
        self.values = values
        self.planner = planner
        self.settings = settings
        self.cell = int(scenario.start_cells[uav])
        self.step = 0
        self.remaining = np.array(scenario.redundancy, dtype=np.int64)
        self.visited = np.zeros(scenario.n_pois, dtype=bool)
        self.poi_cells = scenario.board(0)
        """Where this UAV knows the POIs are (-1: not known): the start's, then the ticks'."""
        self.appeared: set[int] = set()
        """The POIs that appeared at the latest tick's step (this UAV saw the step before)."""
        self._legs: Legs | None = None
        self._regroup: tuple | None = None
        """The cell idle UAVs regroup at, with every cell's steps to it."""
        self.valuer = TourValuer(Tour(self._model()), self.can_serve,
                                 needs_route=not training)
        self.wallet = Holdings(capital=settings.market.capital, valuer=self.valuer)
        """Everything the UAV holds, kept in step with its tour (the market changes it)."""
        self.market = MarketAgent(uav, scenario.n_uavs, self.wallet, settings.market, bus,
                                  scenario.contract_pois, scenario.max_steps) \
            if planner == 'economic' else None

    # -- what the UAV knows ------------------------------------------------------------------

    @property
    def legs(self) -> Legs:
        """POI-to-POI legs of this UAV's greedy policy; computed once per table."""
        if self._legs is None:
            known = self.poi_cells[self.poi_cells >= 0]
            legs = greedy_legs(self.values, self.scenario, known, self.scenario.max_steps,
                               self.poi_cells)
            self._legs = Legs(*(self._from_known(a) for a in (legs.steps, legs.distance)))
        return self._legs

    def _from_known(self, rows: np.ndarray) -> np.ndarray:
        """(known POIs, POIs) legs as (POIs, POIs): none from a POI not known."""
        out = np.full((self.scenario.n_pois, rows.shape[1]), np.inf)
        out[self.poi_cells >= 0] = rows
        return out

    def forget_legs(self) -> None:
        """The table has learned since; recompute the legs when next needed."""
        self._legs = None

    def _model(self) -> CostModel:
        lead = greedy_legs(self.values, self.scenario, np.array([self.cell]),
                           max(self.scenario.max_steps - self.step, 0), self.poi_cells)
        return CostModel(Legs(lead.steps[0], lead.distance[0]), self.legs, self.step,
                         self.scenario.max_steps, self.settings.reward,
                         self.settings.market.latency_price)

    def deal(self, contracts: dict[int, int]) -> None:
        """Receive the initial contracts and plan a tour over them."""
        self.wallet.deal(contracts)
        self.tour.improve()

    def observe(self, step: int, cell: int, remaining: np.ndarray, visited: np.ndarray) -> None:
        """The world's state: drop contracts that are fulfilled or no longer needed."""
        self.step, self.cell = step, int(cell)
        self.remaining = np.asarray(remaining)
        self.visited = np.asarray(visited, dtype=bool)
        self.wallet.drop_needless(
            lambda poi, own: self.remaining[poi] > 0 and not (own and self.visited[poi]))

    def _follow_pois(self, board: np.ndarray) -> set[int]:
        """The POIs as the world's tick shows them: a POI that appeared or moved is first
        learned as a goal (:func:`~replanner_uav.learning.learn_goal`), then costed.
        Returns those that appeared."""
        changed = np.flatnonzero(board != self.poi_cells)
        appeared = {int(j) for j in changed if self.poi_cells[j] < 0}
        for poi in changed:
            if board[poi] >= 0:
                learn_goal(self.values, self.scenario, self.settings, int(poi), int(board[poi]))
        if changed.size:
            self.poi_cells = board
            self.forget_legs()
        return appeared

    def release(self) -> None:
        """The world counts this UAV lost: it lets everything go (the others re-place it)."""
        self.wallet.release()
        if self.market is not None:
            self.market.release()

    def open_goals(self) -> np.ndarray:
        """POIs this UAV may still be rewarded for: its goal set."""
        if self.planner == 'economic':
            mask = np.zeros(self.scenario.n_pois, dtype=bool)
            mask[list(self.wallet.contracts.values())] = True
            return mask
        return (self.remaining > 0) & ~self.visited

    # -- the market's valuation ------------------------------------------------------------

    @property
    def tour(self) -> Tour:
        return self.valuer.tour

    def prepare_market(self) -> None:
        """Re-cost the tour from where the UAV is now, and tidy its order."""
        self.valuer.tour = Tour(self._model(), self.tour.order)
        self.tour.improve()

    def can_serve(self, poi: int) -> bool:
        return bool(not self.visited[poi] and self.remaining[poi] > 0)

    # -- flying ------------------------------------------------------------------------------

    def target(self) -> int | None:
        if self.planner == 'economic':
            return self.tour.next_target()
        goals = np.flatnonzero(self.open_goals())
        if goals.size == 0:
            return None
        best = self.values[self.cell, goals].max(axis=1)
        return int(goals[np.argmax(best)])

    def observe_tick(self, tick: Tick) -> None:
        appeared = self._follow_pois(tick_board(self.scenario.grid, tick.pois)) \
            if tick.pois else set()
        # A UAV that missed steps (it just joined) cannot tell new from new to it.
        self.appeared = appeared if tick.step == self.step + 1 else set()
        visited = np.zeros(self.scenario.n_pois, dtype=bool)
        visited[list(tick.visited[self.uav])] = True
        cell = self.scenario.grid.index(tick.cells[self.uav])
        self.observe(tick.step, cell, np.array(tick.remaining), visited)

    def report(self, tick: Tick, regroup: int | None = None) -> ActionReport:
        """This step's move, chosen with the priorities every UAV derives from the tick
        (:func:`flight_priorities`); with nothing to fly to, towards the flat cell
        ``regroup`` if given."""
        grid = self.scenario.grid
        cells = np.array([grid.index(c) for c in tick.cells])
        priorities = flight_priorities(tick.idle, tick.step)
        goal = self.target()
        action = self.act(cells, priorities, np.array(tick.alive), regroup)
        trust = self.wallet.trust
        return ActionReport(self.uav, tick.step, action, -1 if goal is None else goal,
                            tuple(sorted(self.wallet.contracts)), tuple(sorted(trust)),
                            goal is None)

    def heartbeat(self, step: int, trading: bool) -> Heartbeat:
        """Liveness, with what it holds (its own contracts, in trust and in escrow), and the
        members it caught breaking the market's rules."""
        held = self.wallet.answers_for()
        caught = () if self.market is None else tuple(
            Caught(b.uav, b.offence, b.auction) for _, b in sorted(self.market.breaches.items()))
        return Heartbeat(self.uav, step, held, round(float(self.wallet.capital), 6), trading,
                         caught)

    def act(self, cells: np.ndarray, priorities: list, alive: np.ndarray,
            regroup: int | None = None) -> int:
        """The best action of the table for the target that keeps clear of the other UAVs;
        with no target, the one that brings it nearest ``regroup`` (or hovering)."""
        goal = self.target()
        if goal is not None:
            ranked = np.argsort(-self.values[self.cell, goal], kind='stable')
        elif regroup is not None and regroup != self.cell:
            ranked = self._toward(regroup)
        else:
            return HOVER
        mine = priorities[self.uav]
        others = [(int(cells[j]), priorities[j]) for j in range(len(cells))
                  if j != self.uav and alive[j]]
        return safe_action(self.scenario, self.cell, ranked, mine, others)


    def _toward(self, cell: int) -> np.ndarray:
        """Actions by the steps to ``cell`` they leave over the public map, fewest first."""
        if self._regroup is None or self._regroup[0] != cell:
            self._regroup = cell, shortest_steps(self.scenario.grid, cell)
        steps = self._regroup[1][self.scenario.grid.next_cell[self.cell]]
        return np.argsort(np.where(steps < 0, np.iinfo(np.int64).max, steps), kind='stable')


FLIGHT_RULES = 2
"""Version of how UAVs give way to each other in flight (bumped when a change alters the
missions of every planner; the evaluation's cached cells key on it)."""


def flight_priorities(idle, step: int) -> list[tuple[int, int]]:
    """Every UAV's priority this step (lower goes first): busy UAVs before idle ones, then
    in an order that turns by one place every step. With a fixed order two UAVs could
    block each other for good: the lower one waiting beside the path of the higher one,
    which stepped around it and back again (a tuning map lost 26 steps so)."""
    n = len(idle)
    return [(int(bool(is_idle)), (j - step) % n) for j, is_idle in enumerate(idle)]


def safe_action(scenario: Scenario, cell: int, ranked, priority, others) -> int:
    """First action in ``ranked`` that cannot collide with any other UAV this step.

    A UAV never moves into another UAV's cell, nor next to a UAV of higher priority (which
    may move there). Hovering is always safe: no UAV moves into an occupied cell. Since the
    higher-priority UAV of any pair keeps out of the other's cell and the lower-priority one
    keeps out of everywhere the first can reach, no two UAVs share a cell or swap.
    """
    grid = scenario.grid
    forbidden = set()
    for other_cell, other_priority in others:
        forbidden.add(other_cell)
        if other_priority < priority:
            forbidden.update(int(c) for c in grid.next_cell[other_cell])
    for action in ranked:
        target = int(grid.next_cell[cell, action])
        if target == cell or target not in forbidden:
            return int(action)
    return HOVER
