"""The mission world: moves, collisions and POI completion for a batch of worlds.

:class:`BatchWorld` is the one implementation of the rules of ../shared/formats.md; the
trainer steps hundreds of worlds at once with it, and :class:`World` (one mission, with its
paths and visit log, shaped like a PettingZoo ParallelEnv) is a batch of one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rules import HOVER, collisions_of
from .scenario import Scenario


@dataclass
class BatchStep:
    """What one step did, per world and UAV."""

    cells: np.ndarray
    violations: np.ndarray
    travel: np.ndarray
    collisions: np.ndarray
    visited: np.ndarray
    """(worlds, uavs) POI id whose visit the UAV made this step, -1 for none."""


class BatchWorld:
    """``n`` independent missions on one scenario, stepped together."""

    def __init__(self, scenario: Scenario, n: int):
        self.scenario = scenario
        self.n = n
        self._poi_of_cell = np.full(scenario.grid.n_cells, -1, dtype=np.int64)
        self._poi_of_cell[scenario.poi_cells] = np.arange(scenario.n_pois)
        self.reset()

    def reset(self, starts: np.ndarray | None = None) -> None:
        """Start every world afresh, from the scenario's starts or from ``starts`` (worlds,
        uavs) flat cells."""
        s, n = self.scenario, self.n
        self.cells = np.repeat(s.start_cells[None, :], n, axis=0) if starts is None \
            else np.array(starts, dtype=np.int64)
        self.alive = np.ones((n, s.n_uavs), dtype=bool)
        self.remaining = np.repeat(np.array(s.redundancy, dtype=np.int64)[None, :], n, axis=0)
        self.visited = np.zeros((n, s.n_uavs, s.n_pois), dtype=bool)
        self.running = np.ones(n, dtype=bool)
        self.step_count = 0

    def select(self, rows: np.ndarray) -> None:
        """Keep only the worlds ``rows`` (in that order): a batch sheds finished worlds."""
        for name in ('cells', 'alive', 'remaining', 'visited', 'running'):
            setattr(self, name, getattr(self, name)[rows])
        self.n = len(rows)

    def step(self, actions: np.ndarray) -> BatchStep:
        """Move every live UAV of every running world; finished worlds stay frozen."""
        grid = self.scenario.grid
        moving = self.alive & self.running[:, None]
        actions = np.where(moving, actions, HOVER)
        old = self.cells
        new = grid.next_cell[old, actions]
        violations = grid.refused[old, actions].astype(np.int64)
        travel = grid.travel[old, actions]
        collisions, _ = collisions_of(old, new, moving)
        self.cells = new
        self.step_count += 1
        visited = self._complete(moving)
        self.running &= self.remaining.any(axis=1)
        return BatchStep(new, violations, travel, collisions, visited)

    def _complete(self, moving: np.ndarray) -> np.ndarray:
        rows = np.arange(self.n)
        made = np.full(self.cells.shape, -1, dtype=np.int64)
        for uav in range(self.scenario.n_uavs):  # in id order, as the rules settle ties
            poi = self._poi_of_cell[self.cells[:, uav]]
            at = np.maximum(poi, 0)
            ok = (moving[:, uav] & (poi >= 0) & (self.remaining[rows, at] > 0)
                  & ~self.visited[rows, uav, at])
            self.visited[rows[ok], uav, at[ok]] = True
            self.remaining[rows[ok], at[ok]] -= 1
            made[ok, uav] = poi[ok]
        return made


@dataclass(frozen=True)
class Visit:
    poi: int
    uav: int
    step: int


class World:
    """One mission: a :class:`BatchWorld` of one, plus the record the result is made of."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self._batch = BatchWorld(scenario, 1)
        self.reset()

    def reset(self) -> None:
        self._batch.reset()
        n = self.scenario.n_uavs
        self.visits: list[Visit] = []
        self.paths: list[list[int]] = [[int(c)] for c in self.cells]
        self.distance = np.zeros(n)
        self.violations = np.zeros(n, dtype=np.int64)
        self.collisions = np.zeros(n, dtype=np.int64)

    @property
    def cells(self) -> np.ndarray:
        return self._batch.cells[0]

    @property
    def alive(self) -> np.ndarray:
        return self._batch.alive[0]

    @property
    def remaining(self) -> np.ndarray:
        return self._batch.remaining[0]

    @property
    def visited(self) -> np.ndarray:
        """(uavs, pois): which UAV's visit of which POI has counted."""
        return self._batch.visited[0]

    @property
    def step_count(self) -> int:
        return self._batch.step_count

    @property
    def terminated(self) -> bool:
        return not self.remaining.any()

    @property
    def truncated(self) -> bool:
        return self.step_count >= self.scenario.max_steps and not self.terminated

    @property
    def done(self) -> bool:
        return self.terminated or self.step_count >= self.scenario.max_steps

    @property
    def collision_pairs(self) -> int:
        return int(self.collisions.sum() // 2)

    def lose(self, uav: int) -> None:
        """A UAV is gone: it stops, its path ends, it no longer collides."""
        self._batch.alive[0, uav] = False

    def revive(self, uav: int) -> None:
        """A lost UAV is back where it stopped; its path holds that cell for the steps it
        missed, so that path index and step still agree."""
        self._batch.alive[0, uav] = True
        path = self.paths[uav]
        path.extend([path[-1]] * (self.step_count + 1 - len(path)))

    def step(self, actions) -> BatchStep:
        alive = self.alive.copy()
        out = self._batch.step(np.asarray(actions, dtype=np.int64)[None, :])
        self.distance += out.travel[0]
        self.violations += out.violations[0]
        self.collisions += out.collisions[0]
        for uav in np.flatnonzero(alive):
            self.paths[uav].append(int(self.cells[uav]))
        for uav in np.flatnonzero(out.visited[0] >= 0):
            self.visits.append(Visit(int(out.visited[0, uav]), int(uav), self.step_count))
        return out
