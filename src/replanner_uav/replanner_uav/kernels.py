"""The trainer's inner loop, compiled by numba.

The trainer keeps every UAV's table in one (uavs, cells, actions, goals) array, actions
before goals: an update (one cell, one action, every goal) then writes one contiguous run
instead of one value per goal 36 bytes apart, and the max over the actions runs across the
goals side by side. Each :class:`~replanner_uav.qtable.QTable` views its UAV's part as
(cells, goals, actions).

The kernels marked parallel split their work so that no two threads write the same value
and each thread applies its share in the order the serial loop would: the results do not
depend on the number of threads or their timing. :func:`q_update_reference` is the
plain-numpy statement of the update, which the tests hold the kernel to.
"""
from __future__ import annotations

import numba
import numpy as np

from replanner_world.world import prefetch

if numba.config.THREADING_LAYER == 'default':
    # GNU OpenMP, numba's first choice on Linux, aborts a forked child that runs parallel
    # code after its parent did; the evaluation and the benchmarks fork their workers,
    # sometimes after training in the parent.
    numba.config.THREADING_LAYER = 'forksafe'

PREFETCH_AHEAD = 6
"""How many transitions ahead :func:`q_update` asks for the table rows it will need."""


@numba.njit(cache=True, nogil=True)
def _prefetch_rows(table, cell, first, last):
    """Prefetch every cache line of ``table[cell, first:last]``, a (cells, actions, goals)
    table's rows (16 float32 to a 64-byte line)."""
    for b in range(first, last):
        for g in range(0, table.shape[2], 16):
            prefetch(table, (cell, b, g))
        prefetch(table, (cell, b, table.shape[2] - 1))


@numba.njit(cache=True, nogil=True, parallel=True)
def q_update(q, old, actions, new, moving, shared, dist, reached, poi_value, gamma, alpha,
             learning_rate, goals, targets, greedy, hover):
    """Update ``q`` (uavs, cells, actions, goals) in place for every transition and goal.

    Transition ``[e, u]`` is UAV ``u`` of episode ``e`` taking ``actions[e, u]`` from cell
    ``old[e, u]`` to ``new[e, u]``, with the goal-independent reward ``shared[e, u]``;
    ``reached[e, u]`` is the goal whose POI it arrived at (-1: none); only transitions with
    ``moving[e, u]`` learn. The UAVs learn in parallel, each from its transitions in
    episode order.

    Unless ``targets`` is empty, also steers each UAV's next step while its rows are in
    the cache: unless ``goals`` is empty too, it picks ``targets[e, u]`` as qlearning
    does, the goal of the mask ``goals[e, u]`` with the highest V at the new cell,
    max_a Q(new, a, goal), as the transition found it (first on ties, -1: none); then
    ``greedy[e, u]`` is the best action from the new cell towards ``targets[e, u]`` on the
    table as the update leaves it (``hover`` for no target).
    """
    n, n_actions, n_goals = old.shape[0], q.shape[2], q.shape[3]
    choose, steer = goals.shape[0] > 0, targets.shape[0] > 0
    for u in numba.prange(q.shape[0]):
        table = q[u]
        v, masked = np.empty(n_goals, dtype=q.dtype), np.empty(n_goals, dtype=q.dtype)
        written = np.full(table.shape[0] if steer else 0, -1)   # last transition per row
        for e in range(n):
            # The rows are scattered over hundreds of megabytes: without asking for
            # them ahead, the update mostly waits for memory.
            if e + PREFETCH_AHEAD < n:
                ahead = e + PREFETCH_AHEAD
                _prefetch_rows(table, new[ahead, u], 0, n_actions)
                _prefetch_rows(table, old[ahead, u], actions[ahead, u],
                               actions[ahead, u] + 1)
            s, a, s2 = old[e, u], actions[e, u], new[e, u]
            # Plain loops over the goals, here: helpers taking array views kept LLVM
            # from vectorizing them (three times slower).
            v[:] = table[s2, 0]
            for b in range(1, n_actions):
                for g in range(n_goals):
                    v[g] = table[s2, b, g] if table[s2, b, g] > v[g] else v[g]
            if choose:                  # mask first: a branch per goal would mispredict
                for g in range(n_goals):
                    masked[g] = v[g] if goals[e, u, g] else -np.inf
                chosen, value = -1, -np.inf
                for g in range(n_goals):
                    if masked[g] > value:
                        chosen, value = g, masked[g]
                targets[e, u] = chosen
            if moving[e, u]:
                for g in range(n_goals):
                    bootstrap = poi_value if g == reached[e, u] else gamma * v[g]
                    target = shared[e, u] + alpha * (dist[s, g] - gamma * dist[s2, g]) \
                        + bootstrap
                    table[s, a, g] += learning_rate * (target - table[s, a, g])
                if steer:
                    written[s] = e
            if steer:
                greedy[e, u] = _greedy_action(table, s2, targets[e, u], hover)
        if steer:                       # a move whose row a later transition changed
            for e in range(n):
                if written[new[e, u]] > e:
                    greedy[e, u] = _greedy_action(table, new[e, u], targets[e, u], hover)


@numba.njit(cache=True, nogil=True)
def _greedy_action(table, cell, goal, hover):
    """argmax_a table[cell, a, goal] of a (cells, actions, goals) table, the first on
    ties; ``hover`` for no goal (-1)."""
    if goal < 0:
        return hover
    best = 0
    for a in range(1, table.shape[1]):
        if table[cell, a, goal] > table[cell, best, goal]:
            best = a
    return best


def q_update_reference(q, old, actions, new, moving, shared, dist, reached, poi_value,
                       gamma, alpha, learning_rate):
    """The same update for transitions that touch distinct (uav, cell) rows, in numpy."""
    uavs = np.broadcast_to(np.arange(q.shape[0]), old.shape)
    v_next = q[uavs, new].max(axis=-2)
    bootstrap = gamma * v_next
    e, u = np.nonzero(reached >= 0)
    bootstrap[e, u, reached[e, u]] = poi_value
    target = shared[..., None] + alpha * (dist[old] - gamma * dist[new]) + bootstrap
    e, u = np.nonzero(moving)
    current = q[u, old[e, u], actions[e, u]]
    q[u, old[e, u], actions[e, u]] = current + learning_rate * (target[e, u] - current)
    return v_next


@numba.njit(cache=True, nogil=True, parallel=True)
def cell_values(q, cells):
    """Per (episode, uav): V at its cell for every goal, max_a Q[uav, cell, a, goal] (the
    first of equal values, as :func:`q_update` keeps it)."""
    n, uavs = cells.shape
    out = np.empty((n, uavs, q.shape[3]), dtype=q.dtype)
    for e in numba.prange(n):
        for u in range(uavs):
            v, rows = out[e, u], q[u, cells[e, u]]
            v[:] = rows[0]
            for a in range(1, rows.shape[0]):
                for g in range(v.shape[0]):
                    v[g] = rows[a, g] if rows[a, g] > v[g] else v[g]
    return out


@numba.njit(cache=True, nogil=True, parallel=True)
def greedy_actions(q, cells, targets, hover):
    """Per (episode, uav): argmax_a Q[uav, cell, a, target] (first on ties); ``hover``
    where the UAV has no target."""
    n, uavs = cells.shape
    out = np.empty((n, uavs), dtype=np.int64)
    for e in numba.prange(n):
        if e + 1 < n:                   # the next episode's values, one line per action
            for u in range(uavs):
                if targets[e + 1, u] >= 0:
                    for a in range(q.shape[2]):
                        prefetch(q, (u, cells[e + 1, u], a, targets[e + 1, u]))
        for u in range(uavs):
            out[e, u] = _greedy_action(q[u], cells[e, u], targets[e, u], hover)
    return out


@numba.njit(cache=True, nogil=True, parallel=True)
def open_goals(held, remaining, visited):
    """Per (episode, uav, goal): the UAV holds the goal (``held``, (uavs, goals)), it still
    needs visits and this UAV has not made one."""
    n, uavs, n_goals = visited.shape
    out = np.empty((n, uavs, n_goals), dtype=np.bool_)
    for e in numba.prange(n):
        for u in range(uavs):
            for g in range(n_goals):
                out[e, u, g] = held[u, g] and remaining[e, g] > 0 and not visited[e, u, g]
    return out


@numba.njit(cache=True, nogil=True)
def close_goals(goals, made, remaining):
    """:func:`open_goals` of the next step from this step's, in place: a UAV's visit
    closes the goal for it, and a POI that needs no more visits for every UAV. ``made`` is
    the step's visits (-1: none), ``remaining`` the visits still needed after them."""
    n, uavs = made.shape
    for e in range(n):
        for u in range(uavs):
            g = made[e, u]
            if g >= 0:
                goals[e, u, g] = False
                if remaining[e, g] == 0:
                    goals[e, :, g] = False


@numba.njit(cache=True, nogil=True, parallel=True)
def best_goals(values, goals):
    """Per (episode, uav): the goal with the highest value among ``goals`` (first on ties),
    -1 when there is none."""
    n, uavs, n_goals = values.shape
    out = np.full((n, uavs), -1, dtype=np.int64)
    for e in numba.prange(n):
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


@numba.njit(cache=True, nogil=True)
def _nearer_shares(dist, cells, goals, alive, shares, nearest):
    """One world's :func:`replanner_world.reward.others_nearer` into ``shares``. Another
    live UAV is strictly nearer to a goal exactly when the nearest live UAV is (a UAV is
    never nearer than itself): one minimum per goal, O(uavs x goals) instead of O(uavs^2 x
    goals). ``nearest`` is scratch, one value per goal."""
    uavs, n_goals = goals.shape
    nearest[:] = np.inf
    for v in range(uavs):
        if alive[v]:
            row = dist[cells[v]]
            for g in range(n_goals):
                nearest[g] = row[g] if row[g] < nearest[g] else nearest[g]
    for u in range(uavs):
        row = dist[cells[u]]
        count = 0
        nearer = 0
        for g in range(n_goals):
            count += goals[u, g]
            nearer += goals[u, g] and nearest[g] < row[g]
        shares[u] = nearer / count if count else 0.0


@numba.njit(cache=True, nogil=True)
def _prefetch_distances(dist, old, new, targets):
    """Prefetch the ``dist`` rows of a world's new cells and its targets' old distances."""
    last = dist.shape[1] - 1
    for u in range(new.shape[0]):
        for g in range(0, last + 1, 16):
            prefetch(dist, (new[u], g))
        prefetch(dist, (new[u], last))
        prefetch(dist, (old[u], max(targets[u], 0)))


@numba.njit(cache=True, nogil=True, parallel=True)
def add_step_rewards(total, rows, base, poi_value, rewarded, dist, old, new, targets, goals,
                     moving, alpha, gamma, beta):
    """``total[rows[e], u] +=`` UAV ``u``'s reward for one step of episode ``e``, the
    arithmetic of :func:`replanner_world.reward.step_reward` step for step: ``base`` is
    the reward's shared part, ``poi_value`` a rewarded visit's worth this step, ``alpha``
    and ``gamma`` float32 like the shaping's distances. Rows are distinct episodes."""
    n, uavs = old.shape
    shares = np.empty((n, uavs))
    nearest = np.empty((n, dist.shape[1]), dtype=dist.dtype)
    for e in numba.prange(n):
        if e + 2 < n:                   # the update between two steps evicts ``dist``
            _prefetch_distances(dist, old[e + 2], new[e + 2], targets[e + 2])
        _nearer_shares(dist, new[e], goals[e], moving[e], shares[e], nearest[e])
        for u in range(uavs):
            if not moving[e, u]:
                continue
            r = base[e, u] + (poi_value if rewarded[e, u] else 0.0)
            g = targets[e, u]
            if g >= 0:
                r = r + np.float64(alpha * (dist[old[e, u], g] - gamma * dist[new[e, u], g]))
            total[rows[e], u] += r - beta * shares[e, u]
