"""The world rules of ../shared/formats.md, once, for scalar and batched callers.

A cell ``[x, y]`` is also addressed by its flat index ``x * length + y``. Action 0 hovers;
actions 1..8 are the king moves N, NE, E, SE, S, SW, W, NW (y grows to the north).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ACTION_NAMES = ('hover', 'N', 'NE', 'E', 'SE', 'S', 'SW', 'W', 'NW')
MOVES = np.array(
    [(0, 0), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)],
    dtype=np.int64,
)
N_ACTIONS = len(MOVES)
HOVER = 0
MOVE_LENGTH = np.array([math.hypot(int(dx), int(dy)) for dx, dy in MOVES])


@dataclass(frozen=True)
class Grid:
    """A grid with its no-fly zones and the move table every rule is derived from.

    ``next_cell[c, a]`` is where action ``a`` takes a UAV at flat cell ``c``: the target, or
    ``c`` itself when the move is refused. ``refused[c, a]`` says the move counts as a
    violation; ``travel[c, a]`` is the distance flown (0 for hover and refused moves).
    """

    width: int
    length: int
    nfz: np.ndarray
    next_cell: np.ndarray
    refused: np.ndarray
    travel: np.ndarray

    @classmethod
    def build(cls, width: int, length: int, nfz_cells) -> 'Grid':
        nfz = np.zeros((width, length), dtype=bool)
        for x, y in nfz_cells:
            nfz[x, y] = True
        next_cell, refused = _move_table(nfz)
        travel = np.where(refused, 0.0, MOVE_LENGTH[None, :])
        travel[:, HOVER] = 0.0
        for array in (nfz, next_cell, refused, travel):
            array.setflags(write=False)
        return cls(width, length, nfz, next_cell, refused, travel)

    @property
    def n_cells(self) -> int:
        return self.width * self.length

    def index(self, cell) -> int:
        x, y = cell
        return int(x) * self.length + int(y)

    def cell(self, index: int) -> tuple[int, int]:
        return divmod(int(index), self.length)

    def free_flat(self) -> np.ndarray:
        return ~self.nfz.reshape(-1)


def _move_table(nfz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    width, length = nfz.shape
    xs, ys = np.meshgrid(np.arange(width), np.arange(length), indexing='ij')
    xs, ys = xs.reshape(-1), ys.reshape(-1)
    n_cells = width * length
    next_cell = np.empty((n_cells, N_ACTIONS), dtype=np.int64)
    refused = np.zeros((n_cells, N_ACTIONS), dtype=bool)

    def blocked(x, y):
        outside = (x < 0) | (x >= width) | (y < 0) | (y >= length)
        inside = np.where(outside, False, nfz[np.clip(x, 0, width - 1), np.clip(y, 0, length - 1)])
        return outside | inside

    here = xs * length + ys
    for action, (dx, dy) in enumerate(MOVES):
        tx, ty = xs + dx, ys + dy
        bad = blocked(tx, ty)
        if dx and dy:  # no corner cutting past an NFZ (or off-grid) orthogonal neighbour
            bad |= blocked(xs + dx, ys) | blocked(xs, ys + dy)
        if action == HOVER:
            bad[:] = False
        refused[:, action] = bad
        next_cell[:, action] = np.where(bad, here, tx * length + ty)
    return next_cell, refused


def collisions_of(old: np.ndarray, new: np.ndarray,
                  alive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Collisions for a batch of worlds: ``old``/``new`` are (worlds, uavs) flat cells.

    Returns per-UAV collision counts (worlds, uavs) and colliding pairs per world. A pair
    collides when both end in one cell, or when they swap cells in the step.
    """
    per_uav = np.zeros(old.shape, dtype=np.int64)
    n = old.shape[1]
    for i in range(n):  # pairs in a loop: a handful of UAVs, hundreds of worlds
        for j in range(i + 1, n):
            same = new[:, i] == new[:, j]
            swap = (new[:, i] == old[:, j]) & (new[:, j] == old[:, i]) & (old[:, i] != old[:, j])
            hit = (same | swap) & alive[:, i] & alive[:, j]
            per_uav[:, i] += hit
            per_uav[:, j] += hit
    return per_uav, per_uav.sum(axis=1) // 2


def shortest_steps(grid: Grid, source: int) -> np.ndarray:
    """Fewest steps from ``source`` to every flat cell under the move rules (-1: unreachable).

    A breadth-first search over the move table; the scenario generator uses it to guarantee
    reachability and the checkers to validate. No planner of ours reads it.
    """
    dist = np.full(grid.n_cells, -1, dtype=np.int64)
    dist[source] = 0
    frontier = np.array([source], dtype=np.int64)
    depth = 0
    while frontier.size:
        depth += 1
        reached = np.unique(grid.next_cell[frontier][~grid.refused[frontier]])
        reached = reached[dist[reached] < 0]
        dist[reached] = depth
        frontier = reached
    return dist


def path_distance(cells_path) -> float:
    """Distance flown along a path of ``[x, y]`` cells under the distance rule."""
    total = 0.0
    for (x0, y0), (x1, y1) in zip(cells_path, cells_path[1:]):
        dx, dy = abs(x1 - x0), abs(y1 - y0)
        total += math.sqrt(2.0) if dx and dy else float(dx + dy)
    return total


def radio_groups(cells, alive, comm_range: float) -> list[list[int]]:
    """The live UAVs in groups whose members all hear each other: in id order, each UAV not
    yet grouped founds a group, which every later one within ``comm_range`` of all its
    members joins. A pure function of the tick, so every UAV finds the same groups."""
    cells = np.asarray(cells, dtype=float)
    near = np.hypot(*(cells[:, None, :] - cells[None, :, :]).transpose(2, 0, 1)) <= comm_range
    left = [u for u, a in enumerate(alive) if a]
    groups = []
    while left:
        group = [left.pop(0)]
        for u in list(left):
            if near[u, group].all():
                group.append(u)
                left.remove(u)
        groups.append(group)
    return groups
