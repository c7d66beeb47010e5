"""The mission world: moves, collisions and POI completion for a batch of worlds.

:class:`BatchWorld` is the one implementation of the rules of ../shared/formats.md; the
trainer steps hundreds of worlds at once with it, and :class:`World` (one mission, with its
paths and visit log, shaped like a PettingZoo ParallelEnv) is a batch of one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from .reward import euclidean_to
from .rules import HOVER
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
        self.reset()

    def _place_pois(self, step: int) -> None:
        """Where each POI is at ``step`` (those not there yet are nowhere)."""
        board = self.scenario.board(step)
        self._poi_of_cell = np.full(self.scenario.grid.n_cells, -1, dtype=np.int64)
        present = board >= 0
        self._poi_of_cell[board[present]] = np.flatnonzero(present)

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
        self._place_pois(0)

    def select(self, rows: np.ndarray) -> None:
        """Keep only the worlds ``rows`` (in that order): a batch sheds finished worlds."""
        for name in ('cells', 'alive', 'remaining', 'visited', 'running'):
            setattr(self, name, getattr(self, name)[rows])
        self.n = len(rows)

    def step(self, actions: np.ndarray) -> BatchStep:
        """Move every live UAV of every running world; finished worlds stay frozen."""
        grid = self.scenario.grid
        if self.step_count + 1 in self.scenario.change_steps:
            self._place_pois(self.step_count + 1)
        shape = self.cells.shape
        out = BatchStep(np.empty(shape, dtype=np.int64), np.empty(shape, dtype=np.int64),
                        np.empty(shape), np.empty(shape, dtype=np.int64),
                        np.empty(shape, dtype=np.int64))
        _step_worlds(grid.next_cell, grid.refused, grid.travel, self._poi_of_cell,
                     np.asarray(actions, dtype=np.int64), self.cells, self.alive, self.running,
                     self.remaining, self.visited, out.cells, out.violations, out.travel,
                     out.collisions, out.visited)
        self.cells = out.cells
        self.step_count += 1
        return out


@intrinsic
def prefetch(typingctx, array, index):
    """In numba code: ask the CPU to start loading the cache line of ``array[index]``
    (``index`` a tuple), for a loop that knows its next random reads early. A hint: it
    returns at once and never faults."""
    def codegen(context, builder, signature, args):
        array_type, index_type = signature.args
        data = context.make_array(array_type)(context, builder, args[0])
        indices = cgutils.unpack_tuple(builder, args[1], len(index_type))
        pointer = cgutils.get_item_pointer(context, builder, array_type, data, indices,
                                           wraparound=False)
        byte_pointer, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
        llvm_prefetch = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [byte_pointer, i32, i32, i32]),
            'llvm.prefetch.p0i8')
        # read, keep in every cache level, data cache
        builder.call(llvm_prefetch,
                     [builder.bitcast(pointer, byte_pointer), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()
    return types.void(array, index), codegen


@numba.njit(cache=True, nogil=True)
def _prefetch_moves(next_cell, refused, travel, cells):
    """Prefetch the move tables' rows of ``cells`` (a world's UAVs)."""
    last = next_cell.shape[1] - 1
    for c in cells:
        prefetch(next_cell, (c, 0))
        prefetch(next_cell, (c, last))
        prefetch(travel, (c, 0))
        prefetch(travel, (c, last))
        prefetch(refused, (c, 0))
        prefetch(refused, (c, last))


@numba.njit(cache=True, nogil=True)
def _step_worlds(next_cell, refused, travel, poi_of_cell, actions, cells, alive, running,
                 remaining, visited, new, violations, flown, collisions, made):
    """:meth:`BatchWorld.step` world by world: moves, collisions (as
    :func:`~replanner_world.rules.collisions_of` counts them), then the visits in UAV id
    order, as the rules settle ties. Fills ``new`` .. ``made``; updates the world state."""
    n, uavs = cells.shape
    moving = np.empty(uavs, dtype=np.bool_)
    for w in range(n):
        if w + 2 < n:    # a trainer's update between two steps evicts the move tables
            _prefetch_moves(next_cell, refused, travel, cells[w + 2])
        for u in range(uavs):
            moving[u] = alive[w, u] and running[w]
            action = actions[w, u] if moving[u] else HOVER
            new[w, u] = next_cell[cells[w, u], action]
            violations[w, u] = refused[cells[w, u], action]
            flown[w, u] = travel[cells[w, u], action]
        _collide(cells[w], new[w], moving, collisions[w])
        for u in range(uavs):
            poi = poi_of_cell[new[w, u]]
            made[w, u] = -1
            if moving[u] and poi >= 0 and remaining[w, poi] > 0 and not visited[w, u, poi]:
                visited[w, u, poi] = True
                remaining[w, poi] -= 1
                made[w, u] = poi
        running[w] = running[w] and (remaining[w] > 0).any()


@numba.njit(cache=True, nogil=True)
def _collide(old, new, moving, collisions):
    """One world's collision count per UAV: a pair of moving UAVs collides when both end in
    one cell, or when they swap cells."""
    collisions[:] = 0
    for i in range(old.shape[0]):
        for j in range(i + 1, old.shape[0]):
            if not (moving[i] and moving[j]):
                continue
            swap = new[i] == old[j] and new[j] == old[i] and old[i] != old[j]
            if new[i] == new[j] or swap:
                collisions[i] += 1
                collisions[j] += 1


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
        self.distances = self._poi_distances()
        """Straight-line distance from every cell to each POI where it is now, (cells,
        POIs): the reward's shaping (a POI not there yet, never a goal, counts at its
        first cell)."""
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
    def known_remaining(self) -> np.ndarray:
        """Visits each POI still needs as the UAVs may know it: none yet for a POI that has
        not appeared."""
        return np.where(self.scenario.appear_steps <= self.step_count, self.remaining, 0)

    def _poi_distances(self) -> np.ndarray:
        s = self.scenario
        board = s.board(self.step_count)
        return euclidean_to(s.width, s.length, np.where(board >= 0, board, s.poi_cells))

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
        if self.step_count in self.scenario.change_steps:
            self.distances = self._poi_distances()
        self.distance += out.travel[0]
        self.violations += out.violations[0]
        self.collisions += out.collisions[0]
        for uav in np.flatnonzero(alive):
            self.paths[uav].append(int(self.cells[uav]))
        for uav in np.flatnonzero(out.visited[0] >= 0):
            self.visits.append(Visit(int(out.visited[0, uav]), int(uav), self.step_count))
        return out
