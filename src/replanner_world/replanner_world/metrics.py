"""The paper's metrics (TTR, GC, DT, EAR) and the ``replanner.result/1`` document.

:func:`replay` recomputes what it can from a result's paths alone, under the rules, so that
anyone can check a mission without the code that flew it.
"""
from __future__ import annotations

import numpy as np

from replanner_msgs_py.schema import InputError, ignore_unknown, require

from .fields import read_json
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


RESULT_FIELDS = {'format', 'scenario', 'planner', 'steps', 'ttr', 'gc', 'dt', 'ear',
                 'collisions', 'nfz_violations', 'paths', 'visits', 'messages', 'per_uav',
                 'market_breaches', 'market_excluded', 'unserved', 'faults',
                 'unheld_while_split'}


def read_result(path) -> dict:
    """A ``replanner.result/1`` document from a file; fields this reader does not know are
    dropped with a warning."""
    data = read_json(path)
    require(data.get('format') == FORMAT, f'{path}: format', f'must be "{FORMAT}"')
    for key in ('scenario', 'steps', 'ttr', 'gc', 'dt', 'collisions', 'paths', 'visits'):
        require(key in data, f'{path}: {key}', 'missing')
    return ignore_unknown(data, RESULT_FIELDS, str(path))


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
    steps = max(len(p) for p in paths) - 1
    for t in range(1, steps + 1):
        if t == 1 or t in scenario.change_steps:
            poi_at = _pois_at(scenario, t)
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


def _pois_at(scenario: Scenario, step: int) -> dict[tuple[int, int], int]:
    """POI id by cell, of the POIs there at ``step``."""
    return {cell: j for j, cell in enumerate(scenario.board_cells(step)) if cell}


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
"""Exit code of a mission that ended with POIs left (every POI of a valid scenario is
reachable from every start)."""
EXIT_BREACHES = 4
"""Exit code of a mission whose contract audit found breaches (never allowed)."""


def outcome(result: dict, allow_incomplete: bool = False) -> tuple[int, str]:
    """(exit code, one line saying why) for a finished mission's result."""
    scenario = scenario_from_json(result['scenario'], 'result.scenario')
    visits = [0] * scenario.n_pois
    for visit in result['visits']:
        visits[int(visit['poi'])] += 1
    left = sum(done < need for done, need in zip(visits, scenario.redundancy))
    steps = int(result['steps'])
    lost = sum(len(path) - 1 < steps for path in result['paths'])
    breaches = result.get('market_breaches') or []
    if breaches:
        return EXIT_BREACHES, f'{len(breaches)} market breaches, the first: {breaches[0]}'
    if not left:
        return 0, 'complete'
    why = (f'incomplete: {left} of {scenario.n_pois} POIs left at step {steps} '
           f'(GC {result["gc"]}%' + (f', {lost} UAVs lost by then)' if lost else ')'))
    if allow_incomplete:
        return 0, f'{why}, as allowed'
    return EXIT_INCOMPLETE, f'{why}; pass --allow-incomplete if the experiment expects it'
