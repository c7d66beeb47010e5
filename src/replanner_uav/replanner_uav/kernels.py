"""The trainer's inner loop, fused by numba: one all-goals Q-learning update per transition.

In numpy the same update needs a dozen temporaries of shape (episodes, uavs, goals) per
step and ran at about 0.9M agent-steps/s on the case study; fused it is no longer the
bottleneck. :func:`q_update_reference` is the plain-numpy statement of the same update,
which the tests hold the kernel to.
"""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def q_update(q, uavs, old, actions, new, moving, shared, dist, reached, poi_value, gamma,
             alpha, learning_rate, v_next):
    """Update ``q`` (uavs, cells, goals, actions) in place for every transition and goal.

    Transition ``k`` is UAV ``uavs[k]`` taking ``actions[k]`` from cell ``old[k]`` to
    ``new[k]``, with the goal-independent reward ``shared[k]``; ``reached[k]`` is the goal
    whose POI it arrived at (-1: none). Writes max_a Q(new, g, a) into ``v_next[k, g]`` for
    every transition, and updates only those with ``moving[k]``. Transitions apply in order.
    """
    n_goals = q.shape[2]
    n_actions = q.shape[3]
    for k in range(old.shape[0]):
        u, s, a, s2 = uavs[k], old[k], actions[k], new[k]
        for g in range(n_goals):
            best = q[u, s2, g, 0]
            for b in range(1, n_actions):
                if q[u, s2, g, b] > best:
                    best = q[u, s2, g, b]
            v_next[k, g] = best
            if not moving[k]:
                continue
            bootstrap = poi_value if g == reached[k] else gamma * best
            target = shared[k] + alpha * (dist[s, g] - gamma * dist[s2, g]) + bootstrap
            q[u, s, g, a] += learning_rate * (target - q[u, s, g, a])


def q_update_reference(q, uavs, old, actions, new, moving, shared, dist, reached, poi_value,
                       gamma, alpha, learning_rate):
    """The same update for transitions that touch distinct (uav, cell) rows, in numpy."""
    v_next = q[uavs, new].max(axis=-1)
    bootstrap = gamma * v_next
    rows = np.flatnonzero(reached >= 0)
    bootstrap[rows, reached[rows]] = poi_value
    target = shared[:, None] + alpha * (dist[old] - gamma * dist[new]) + bootstrap
    k = np.flatnonzero(moving)
    current = q[uavs[k], old[k], :, actions[k]]
    q[uavs[k], old[k], :, actions[k]] = current + learning_rate * (target[k] - current)
    return v_next


@numba.njit(cache=True, nogil=True)
def greedy_actions(q, cells, targets, hover):
    """Per (episode, uav): argmax_a Q[uav, cell, target, a] (first on ties); ``hover``
    where the UAV has no target."""
    n, uavs = cells.shape
    out = np.empty((n, uavs), dtype=np.int64)
    for e in range(n):
        for u in range(uavs):
            g = targets[e, u]
            if g < 0:
                out[e, u] = hover
                continue
            row = q[u, cells[e, u], g]
            best = 0
            for a in range(1, row.shape[0]):
                if row[a] > row[best]:
                    best = a
            out[e, u] = best
    return out


@numba.njit(cache=True, nogil=True)
def best_goals(values, goals):
    """Per (episode, uav): the goal with the highest value among ``goals`` (first on ties),
    -1 when there is none."""
    n, uavs, n_goals = values.shape
    out = np.full((n, uavs), -1, dtype=np.int64)
    for e in range(n):
        for u in range(uavs):
            for g in range(n_goals):
                if goals[e, u, g] and (out[e, u] < 0 or values[e, u, g] > values[e, u, out[e, u]]):
                    out[e, u] = g
    return out


@numba.njit(cache=True, nogil=True)
def tour_targets(tours, pointer, remaining, visited, fallback):
    """Per (episode, uav): advance ``pointer`` past tour entries already done (visited by
    this UAV, or needing no more visits) and return the POI it points at; ``fallback``
    where the tour is done. ``tours`` is (uavs, length) padded with -1."""
    n, uavs = pointer.shape
    out = np.empty((n, uavs), dtype=np.int64)
    for e in range(n):
        for u in range(uavs):
            p = pointer[e, u]
            while tours[u, p] >= 0 and (remaining[e, tours[u, p]] == 0
                                        or visited[e, u, tours[u, p]]):
                p += 1
            pointer[e, u] = p
            out[e, u] = tours[u, p] if tours[u, p] >= 0 else fallback[e, u]
    return out
