"""One UAV's goal-conditioned Q-table, Q[cell, goal POI, action], and what it can tell.

Besides acting, the table is the UAV's only source of route costs: :func:`greedy_legs`
flies its own greedy policy in its head (the map and the move rules are public) and
reports how many steps and how much distance each leg takes. A leg whose greedy policy
does not arrive within the horizon is unreachable for this UAV.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass

import numba
import numpy as np

from replanner_msgs_py.schema import InputError
from replanner_world.fields import atomic_write
from replanner_world.rules import N_ACTIONS
from replanner_world.scenario import Scenario

FORMAT = 'replanner.qtable/1'


@dataclass
class QTable:
    """``values`` is (cells, goals, actions) float32; ``meta`` travels with the file."""

    values: np.ndarray
    meta: dict

    @classmethod
    def fresh(cls, scenario: Scenario, uav: int, q_init: float,
              rng: np.random.Generator, out: np.ndarray | None = None) -> 'QTable':
        """A table of random values in [-q_init, q_init]; written into ``out`` (a float32
        (cells, goals, actions) array or view) when given."""
        shape = (scenario.grid.n_cells, scenario.n_pois, N_ACTIONS)
        values = np.empty(shape, dtype=np.float32) if out is None else out
        if values.shape != shape or values.dtype != np.float32:
            raise ValueError(f'a table is float32 {shape}, not {values.dtype} {values.shape}')
        values[...] = rng.uniform(-q_init, q_init, size=shape)
        meta = {'format': FORMAT, 'scenario': scenario.digest, 'uav': uav, 'episodes': 0}
        return cls(values, meta)

    def widened(self, scenario: Scenario, columns: np.ndarray) -> 'QTable':
        """This table, trained on ``scenario.start_view()``, as a table of ``scenario``: its
        goals become the POIs ``columns``; the goals of POIs that appear later are blank
        (a UAV learns each when it appears, see :func:`replanner_uav.learning.learn_goal`)."""
        values = np.zeros((scenario.grid.n_cells, scenario.n_pois, N_ACTIONS), np.float32)
        values[:, columns, :] = self.values
        return QTable(values, {**self.meta, 'scenario': scenario.digest})

    def narrowed(self, columns: np.ndarray) -> 'QTable':
        """The inverse of :meth:`widened`: the goals ``columns`` only (to train on)."""
        return QTable(np.ascontiguousarray(self.values[:, columns, :]), dict(self.meta))

    def save(self, path) -> None:
        def dump(tmp):
            with open(tmp, 'wb') as handle:
                np.savez(handle, values=self.values, meta=np.array(json.dumps(self.meta)))
        atomic_write(path, dump)

    @classmethod
    def load(cls, path, scenario: Scenario, uav: int) -> 'QTable':
        """Load and check that the table was made for this scenario's map and this UAV."""
        name = str(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                values = data['values']
                meta = json.loads(str(data['meta']))
        except FileNotFoundError:
            raise InputError(name, 'no such Q-table file') from None
        except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as error:
            raise InputError(name, f'not a REPlanner Q-table: {error}') from None
        if not isinstance(meta, dict) or meta.get('format') != FORMAT:
            raise InputError(f'{name}: meta.format', f'expected {FORMAT}')
        if meta.get('scenario') != scenario.digest:
            raise InputError(f'{name}: meta.scenario',
                             f'table made for scenario {meta.get("scenario")}, '
                             f'not {scenario.digest} ({scenario.name})')
        if meta.get('uav') != uav:
            raise InputError(f'{name}: meta.uav', f'table of UAV {meta.get("uav")}, not {uav}')
        shape = (scenario.grid.n_cells, scenario.n_pois, N_ACTIONS)
        if values.shape != shape or values.dtype != np.float32:
            raise InputError(f'{name}: values', f'expected float32 {shape}, got '
                             f'{values.dtype} {values.shape}')
        if not np.isfinite(values).all():
            raise InputError(f'{name}: values', 'holds non-finite numbers')
        return cls(values, meta)


def action_max(q: np.ndarray) -> np.ndarray:
    """``q.max(axis=-1)`` over the 9 actions, as 8 elementwise maxima.

    numpy reduces a short last axis one element at a time, which made this the trainer's
    bottleneck (1.2 ms against 70 us for a (256, 3, 20, 9) batch).
    """
    best = q[..., 0]
    for action in range(1, q.shape[-1]):
        best = np.maximum(best, q[..., action])
    return best


def action_argmax(q: np.ndarray) -> np.ndarray:
    """``q.argmax(axis=-1)`` over the actions (first best on ties), elementwise like
    :func:`action_max`."""
    best = q[..., 0]
    arg = np.zeros(best.shape, dtype=np.int64)
    for action in range(1, q.shape[-1]):
        better = q[..., action] > best
        best = np.where(better, q[..., action], best)
        arg[better] = action
    return arg


@dataclass(frozen=True)
class Legs:
    """Greedy-policy legs from some sources to every goal: steps and distance (inf: none)."""

    steps: np.ndarray
    distance: np.ndarray


def greedy_legs(values: np.ndarray, scenario: Scenario, sources: np.ndarray,
                horizon: int, goal_cells: np.ndarray | None = None) -> Legs:
    """Fly the greedy policy from each source cell towards each goal POI for ``horizon`` steps.

    ``values`` is one UAV's (cells, goals, actions) table; ``goal_cells`` where the POIs are
    (default: the scenario's cells; -1: unknown, never reached); the result is
    (sources, goals).
    """
    grid = scenario.grid
    sources = np.asarray(sources, dtype=np.int64).reshape(-1)
    goal_cells = scenario.poi_cells if goal_cells is None else goal_cells
    shape = (len(sources), scenario.n_pois)
    steps, distance = np.full(shape, np.inf), np.full(shape, np.inf)
    _fly_legs(values, grid.next_cell, grid.travel, np.asarray(goal_cells, dtype=np.int64),
              sources, int(horizon), steps, distance)
    return Legs(steps, distance)


@numba.njit(cache=True, nogil=True)
def _fly_legs(values, next_cell, travel, goal_cells, sources, horizon, steps, distance):
    # A greedy policy is deterministic: once a walk comes back to a cell it has flown
    # through (hovering or a refused move included), it circles for good. Stopping there
    # gives the same legs as walking out the horizon, and most unreachable legs circle.
    seen = np.zeros(next_cell.shape[0], dtype=np.int64)   # walk number that last saw a cell
    walk = 0
    for r in range(sources.shape[0]):
        for g in range(goal_cells.shape[0]):
            cell, flown = sources[r], 0.0
            if goal_cells[g] < 0:
                continue
            if cell == goal_cells[g]:
                steps[r, g] = distance[r, g] = 0.0
                continue
            walk += 1
            seen[cell] = walk
            for t in range(1, horizon + 1):
                row = values[cell, g]
                action = 0
                for a in range(1, row.shape[0]):
                    if row[a] > row[action]:
                        action = a
                flown += travel[cell, action]
                cell = next_cell[cell, action]
                if cell == goal_cells[g]:
                    steps[r, g], distance[r, g] = t, flown
                    break
                if seen[cell] == walk:
                    break
                seen[cell] = walk
