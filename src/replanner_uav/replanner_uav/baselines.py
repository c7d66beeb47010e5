"""Classic planners to measure REPlanner against, all with exact shortest paths (no learning).

- ``greedy``: every UAV heads for the nearest open POI, with no coordination (the oracle
  version of the ``qlearning`` baseline);
- ``ssi``: a sequential single-item auction, the classic market baseline: POIs are
  allocated one at a time, each to the UAV whose tour it lengthens least (MiniSum) or whose
  finish time it delays least (MiniMax), then every UAV flies its tour;
- ``ortools``: the centralized near-optimal reference, OR-Tools vehicle routing over the
  exact step counts (open routes from each UAV's start, the visits of one POI on distinct
  UAVs), once minimizing the makespan and once the total steps flown.

They fly under the same world rules and the same safety filter as the learned planners,
and write the same ``replanner.result/1`` documents (with ``planner`` set to their name).
"""
from __future__ import annotations

import numpy as np

from replanner_msgs_py.messages import ActionReport
from replanner_world.referee import Referee
from replanner_world.rules import HOVER, shortest_steps
from replanner_world.scenario import Scenario

from .config import Settings
from .uav import flight_priorities, safe_action

BASELINES = ('greedy', 'ssi-minisum', 'ssi-minimax', 'ortools-makespan', 'ortools-distance')
REFERENCE_SOLUTIONS = 300
"""Improving solutions OR-Tools' guided local search may go through for one scenario."""
REFERENCE_SECONDS = 60.0
"""A safety cap on that search (it ends on the solution count well before)."""


class ExactPaths:
    """Fewest steps between every cell and every POI, under the move rules."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        to_poi = np.array([shortest_steps(scenario.grid, int(c)) for c in scenario.poi_cells])
        self.to_poi = np.where(to_poi < 0, np.iinfo(np.int64).max // 4, to_poi)  # (pois, cells)

    def legs(self, sources: np.ndarray) -> np.ndarray:
        """Steps from each source cell to each POI: (sources, pois)."""
        return self.to_poi[:, sources].T

    def ranked_actions(self, cell: int, poi: int) -> np.ndarray:
        """Actions best first towards ``poi``: fewest steps left, then shortest move."""
        grid = self.scenario.grid
        nxt = grid.next_cell[cell]
        left = self.to_poi[poi, nxt] + np.where(grid.refused[cell], 10**6, 0)
        return np.lexsort((grid.travel[cell], left))


def tour_steps(lead: np.ndarray, leg: np.ndarray, uav: int, order) -> int:
    """Steps UAV ``uav`` flies through ``order`` from its start, given the start-to-POI
    (``lead``) and POI-to-POI (``leg``) step counts."""
    steps, prev = 0, None
    for poi in order:
        steps += lead[uav, poi] if prev is None else leg[prev, poi]
        prev = poi
    return int(steps)


def exact_finish(paths: ExactPaths, scenario: Scenario, tours) -> list[int]:
    """Steps each UAV needs to fly its tour (in order, from its start) by shortest paths."""
    lead, leg = paths.legs(scenario.start_cells), paths.legs(scenario.poi_cells)
    return [tour_steps(lead, leg, u, tour) for u, tour in enumerate(tours)]


def ssi_tours(paths: ExactPaths, scenario: Scenario, minimax: bool) -> list[list[int]]:
    """Allocate every POI visit by sequential single-item auction over exact tour costs."""
    starts = scenario.start_cells
    lead = paths.legs(starts)                              # (uavs, pois)
    leg = paths.legs(scenario.poi_cells)                   # (pois, pois)
    tours: list[list[int]] = [[] for _ in starts]

    def cost(u, order):
        return tour_steps(lead, leg, u, order)

    def best_insert(u, poi):
        order = tours[u]
        options = [(cost(u, order[:at] + [poi] + order[at:]), at) for at in range(len(order) + 1)]
        return min(options)

    open_visits = [poi for poi, k in enumerate(scenario.redundancy) for _ in range(k)]
    while open_visits:
        bids = []
        for i, poi in enumerate(open_visits):
            for u in range(len(starts)):
                if poi in tours[u]:
                    continue
                new_cost, at = best_insert(u, poi)
                bid = new_cost if minimax else new_cost - cost(u, tours[u])
                bids.append((bid, u, i, at))
        bid, u, i, at = min(bids)
        tours[u].insert(at, open_visits.pop(i))
    return tours


def reference_tours(paths: ExactPaths, scenario: Scenario, makespan: bool,
                    solutions: int = REFERENCE_SOLUTIONS) -> list[list[int]]:
    """Near-optimal tours by OR-Tools routing: one vehicle per UAV, one node per POI visit."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    visits = [poi for poi, k in enumerate(scenario.redundancy) for _ in range(k)]
    n_uavs = scenario.n_uavs
    # Nodes: the UAV starts, then the visits, then one shared free end (open routes).
    cells = list(scenario.start_cells) + [scenario.poi_cells[p] for p in visits]
    end = len(cells)
    steps = np.zeros((end + 1, end + 1), dtype=np.int64)
    for j, poi in enumerate(visits):
        steps[:end, n_uavs + j] = paths.to_poi[poi, cells]
    manager = pywrapcp.RoutingIndexManager(end + 1, n_uavs, list(range(n_uavs)),
                                           [end] * n_uavs)
    routing = pywrapcp.RoutingModel(manager)
    arc = routing.RegisterTransitCallback(
        lambda a, b: int(steps[manager.IndexToNode(a), manager.IndexToNode(b)]))
    routing.SetArcCostEvaluatorOfAllVehicles(arc)
    routing.AddDimension(arc, 0, scenario.max_steps * 10, True, 'time')
    if makespan:
        routing.GetDimensionOrDie('time').SetGlobalSpanCostCoefficient(1000)
    solver = routing.solver()
    for a in range(len(visits)):
        for b in range(a + 1, len(visits)):
            if visits[a] == visits[b]:   # k visits of one POI need k distinct UAVs
                solver.Add(routing.VehicleVar(manager.NodeToIndex(n_uavs + a))
                           != routing.VehicleVar(manager.NodeToIndex(n_uavs + b)))
    search = pywrapcp.DefaultRoutingSearchParameters()
    search.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    search.local_search_metaheuristic = \
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    # A solution count, not a clock, ends the search, so the same scenario always gets the
    # same routes; the time limits only guard against a pathological case. (Each large
    # neighbourhood's completion search has a clock of its own, 100 ms by default, which a
    # busy machine can hit: the same map once got 41 steps instead of 31.)
    search.solution_limit = solutions
    search.time_limit.FromMilliseconds(int(REFERENCE_SECONDS * 1000))
    search.lns_time_limit.FromMilliseconds(int(REFERENCE_SECONDS * 1000))
    solution = routing.SolveWithParameters(search)
    if solution is None:
        raise RuntimeError(f'OR-Tools found no routes for {scenario.name}')
    tours = []
    for u in range(n_uavs):
        tour, index = [], solution.Value(routing.NextVar(routing.Start(u)))
        while not routing.IsEnd(index):
            tour.append(visits[manager.IndexToNode(index) - n_uavs])
            index = solution.Value(routing.NextVar(index))
        tours.append(tour)
    return tours


def fly_baseline(scenario: Scenario, planner: str, settings: Settings,
                 solutions: int = REFERENCE_SOLUTIONS, paths: ExactPaths | None = None) -> dict:
    """Fly one mission with a baseline planner; returns its ``replanner.result/1``
    (``solutions``: how far the OR-Tools search may go; ``paths``: the scenario's exact
    paths, if already computed)."""
    if planner not in BASELINES:
        raise ValueError(f'planner must be one of {BASELINES}')
    paths = paths or ExactPaths(scenario)
    tours = None
    if planner.startswith('ssi'):
        tours = ssi_tours(paths, scenario, planner == 'ssi-minimax')
    elif planner.startswith('ortools'):
        tours = reference_tours(paths, scenario, planner == 'ortools-makespan', solutions)
    referee = Referee(scenario, settings.reward, settings.learning.gamma, planner)
    while not referee.done:
        tick = referee.tick()
        cells = np.array([scenario.grid.index(c) for c in tick.cells])
        remaining = np.array(tick.remaining)
        targets = []
        for u in range(scenario.n_uavs):
            visited = set(tick.visited[u])
            open_goals = [p for p in range(scenario.n_pois)
                          if remaining[p] > 0 and p not in visited]
            if tours is not None:
                tours[u] = [p for p in tours[u] if p in open_goals]
                goals = tours[u]
                target = goals[0] if goals else None
            else:
                goals = open_goals
                target = min(goals, key=lambda p: (paths.to_poi[p, cells[u]], p)) \
                    if goals else None
            targets.append((target, goals))
        priorities = flight_priorities([t is None for t, _ in targets], tick.step)
        reports = {}
        for u, (target, goals) in enumerate(targets):
            others = [(int(cells[v]), priorities[v]) for v in range(scenario.n_uavs) if v != u]
            action = HOVER if target is None else safe_action(
                scenario, int(cells[u]), paths.ranked_actions(int(cells[u]), target),
                priorities[u], others)
            reports[u] = ActionReport(u, tick.step, int(action),
                                      -1 if target is None else target, (), (),
                                      target is None)
        referee.apply(reports, {u: goals for u, (_, goals) in enumerate(targets)})
    return referee.result()
