"""The paper's metrics (TTR, GC, DT, EAR) and the ``replanner.result/1`` document.

:func:`replay` recomputes what it can from a result's paths alone, under the rules, so that
anyone can check a mission without the code that flew it.
"""
from __future__ import annotations

import numpy as np

from replanner_msgs_py.schema import InputError

from .rules import MOVES, path_distance
from .scenario import Scenario, scenario_from_json

FORMAT = 'replanner.result/1'


def _round(value: float) -> float:
    return round(float(value), 6)


def build_result(scenario: Scenario, planner: str, world, rewards, messages: dict) -> dict:
    """The result document of a finished :class:`~replanner_world.world.World`."""
    grid = scenario.grid
    visits = [{'poi': v.poi, 'uav': v.uav, 'step': v.step} for v in world.visits]
    done = len(visits)
    ttr = visits[-1]['step'] if done == scenario.total_visits else None
    return {
        'format': FORMAT,
        'scenario': scenario.to_json(),
        'planner': planner,
        'steps': world.step_count,
        'ttr': ttr,
        'gc': _round(100.0 * done / scenario.total_visits),
        'dt': _round(world.distance.sum()),
        'ear': _round(np.mean(rewards)),
        'collisions': world.collision_pairs,
        'nfz_violations': int(world.violations.sum()),
        'paths': [[list(grid.cell(c)) for c in path] for path in world.paths],
        'visits': visits,
        'messages': messages,
        'per_uav': {
            'distance': [_round(d) for d in world.distance],
            'reward': [_round(r) for r in rewards],
            'nfz_violations': [int(v) for v in world.violations],
            'collisions': [int(c) for c in world.collisions],
        },
    }


def replay(result: dict) -> dict:
    """Recompute dt, visits, gc, ttr and collisions from ``result['paths']`` under the rules.

    Raises :class:`InputError` if a path makes a move the rules forbid.
    """
    scenario = scenario_from_json(result['scenario'], 'result.scenario')
    paths = [[tuple(c) for c in p] for p in result['paths']]
    _check_moves(scenario, paths)
    remaining = list(scenario.redundancy)
    visited = set()
    visits = []
    collisions = 0
    poi_at = {tuple(p): j for j, p in enumerate(scenario.pois)}
    steps = max(len(p) for p in paths) - 1
    for t in range(1, steps + 1):
        live = [u for u, p in enumerate(paths) if len(p) > t]
        for u in live:
            j = poi_at.get(paths[u][t])
            if j is not None and (u, j) not in visited and remaining[j] > 0:
                visited.add((u, j))
                remaining[j] -= 1
                visits.append({'poi': j, 'uav': u, 'step': t})
        collisions += _collisions_at(paths, live, t)
    complete = sum(remaining) == 0
    return {
        'dt': _round(sum(path_distance(p) for p in paths)),
        'visits': visits,
        'gc': _round(100.0 * len(visits) / scenario.total_visits),
        'ttr': visits[-1]['step'] if complete and visits else None,
        'collisions': collisions,
    }


def _check_moves(scenario: Scenario, paths) -> None:
    grid = scenario.grid
    steps = {(int(dx), int(dy)): a for a, (dx, dy) in enumerate(MOVES)}
    for u, path in enumerate(paths):
        if tuple(path[0]) != tuple(scenario.uav_starts[u]):
            raise InputError(f'result.paths[{u}][0]', 'does not start at the UAV start')
        for t, (a, b) in enumerate(zip(path, path[1:]), start=1):
            action = steps.get((b[0] - a[0], b[1] - a[1]))
            if action is None or grid.next_cell[grid.index(a), action] != grid.index(b):
                raise InputError(f'result.paths[{u}][{t}]', f'illegal move {list(a)} -> {list(b)}')


def _collisions_at(paths, live, t: int) -> int:
    count = 0
    for i in live:
        for j in live:
            if j <= i:
                continue
            same = paths[i][t] == paths[j][t]
            swap = (paths[i][t] == paths[j][t - 1] and paths[j][t] == paths[i][t - 1]
                    and paths[i][t - 1] != paths[j][t - 1])
            count += same or swap
    return count


EXIT_INCOMPLETE = 3
"""Exit code of a mission that ended with POIs left that a surviving UAV could have served."""
EXIT_BREACHES = 4
"""Exit code of a mission whose contract audit found breaches (never allowed)."""


def outcome(result: dict, allow_incomplete: bool = False) -> tuple[int, str]:
    """(exit code, one line saying why) for a finished mission's result.

    A POI counts as left only if it could still have been completed: the UAVs that visited
    it and those still flying at the end are at least as many as its redundancy needs. POIs
    that only lost UAVs could have served are reported but are not a failure.
    """
    scenario = scenario_from_json(result['scenario'], 'result.scenario')
    steps = int(result['steps'])
    survivors = {u for u, path in enumerate(result['paths']) if len(path) - 1 >= steps}
    visitors: dict[int, set[int]] = {}
    for visit in result['visits']:
        visitors.setdefault(int(visit['poi']), set()).add(int(visit['uav']))
    left = [j for j, need in enumerate(scenario.redundancy)
            if len(visitors.get(j, ())) < need]
    servable = [j for j in left if len(visitors.get(j, set()) | survivors)
                >= scenario.redundancy[j]]
    breaches = result.get('market_breaches') or []
    if breaches:
        return EXIT_BREACHES, f'{len(breaches)} market breaches, the first: {breaches[0]}'
    lost_only = len(left) - len(servable)
    why = f' ({lost_only} that only lost UAVs could have served)' if lost_only else ''
    if servable and not allow_incomplete:
        return EXIT_INCOMPLETE, (f'incomplete: {len(servable)} of {scenario.n_pois} POIs left '
                                 f'that a surviving UAV could have served{why}; pass '
                                 '--allow-incomplete if the experiment expects it')
    if left:
        return 0, f'incomplete{" as allowed" if servable else ""}: {len(left)} POIs left{why}'
    return 0, 'complete'
