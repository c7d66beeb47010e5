"""The compiled helpers against plain statements of what they compute."""
from types import SimpleNamespace

import numba
import numpy as np
import pytest

from replanner_uav.kernels import (add_step_rewards, best_goals, cell_values, close_goals,
                                   greedy_actions, open_goals, q_update, tour_targets)
from replanner_world.reward import RewardConfig, euclidean_to, others_nearer, step_reward
from replanner_world.rules import HOVER, collisions_of
from replanner_world.scenario import Scenario
from replanner_world.world import BatchWorld


def test_others_nearer_counts_goals_another_live_uav_is_strictly_nearer_to():
    rng = np.random.default_rng(0)
    dist = rng.integers(0, 5, size=(30, 6)).astype(np.float32)   # ties on purpose
    cells = rng.integers(0, 30, size=(40, 4))
    goals = rng.random((40, 4, 6)) < 0.5
    alive = rng.random((40, 4)) < 0.8
    share = others_nearer(dist, cells, goals, alive)
    for w in range(40):
        for u in range(4):
            mine = [g for g in range(6) if goals[w, u, g]]
            nearer = [g for g in mine
                      if any(alive[w, v] and dist[cells[w, v], g] < dist[cells[w, u], g]
                             for v in range(4) if v != u)]
            assert share[w, u] == (len(nearer) / len(mine) if mine else 0.0)


def test_greedy_actions_and_best_goals():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(3, 10, 9, 4)).astype(np.float32)   # (uavs, cells, actions, goals)
    q[0, 2, :, 1] = 0.0                                         # a tie: first action wins
    cells = rng.integers(0, 10, size=(7, 3))
    cells[0, 0] = 2
    targets = rng.integers(-1, 4, size=(7, 3))
    targets[0, 0] = 1
    actions = greedy_actions(q, cells, targets, 0)
    for e in range(7):
        for u in range(3):
            want = 0 if targets[e, u] < 0 else \
                int(np.argmax(q[u, cells[e, u], :, targets[e, u]]))
            assert actions[e, u] == want
    assert actions[0, 0] == 0
    values = rng.normal(size=(7, 3, 4)).astype(np.float32)
    goals = rng.random((7, 3, 4)) < 0.5
    best = best_goals(values, goals)
    for e in range(7):
        for u in range(3):
            if goals[e, u].any():
                assert best[e, u] == int(np.argmax(np.where(goals[e, u], values[e, u], -np.inf)))
            else:
                assert best[e, u] == -1


def test_tour_targets_skip_done_entries():
    tours = np.array([[2, 0, 1, -1], [3, -1, -1, -1]])
    pointer = np.zeros((2, 2), dtype=np.int64)
    remaining = np.array([[1, 1, 0, 1], [0, 1, 1, 0]])
    visited = np.zeros((2, 2, 4), dtype=bool)
    visited[1, 0, 2] = True
    fallback = np.array([[9, 8], [7, 6]])
    targets = tour_targets(tours, pointer, remaining, visited, fallback)
    assert targets.tolist() == [[0, 3], [1, 6]]
    assert pointer.tolist() == [[1, 0], [2, 1]]


def test_cell_values_and_open_goals():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(3, 10, 9, 4)).astype(np.float32)
    cells = rng.integers(0, 10, size=(7, 3))
    values = cell_values(q, cells)
    np.testing.assert_array_equal(values, q[np.arange(3)[None, :], cells].max(axis=2))
    held = rng.random((3, 4)) < 0.7
    remaining = rng.integers(0, 2, size=(7, 4))
    visited = rng.random((7, 3, 4)) < 0.3
    np.testing.assert_array_equal(open_goals(held, remaining, visited),
                                  held[None] & (remaining[:, None, :] > 0) & ~visited)


@pytest.mark.parametrize('seed', range(5))
def test_step_rewards_are_step_reward_exactly(seed):
    rng = np.random.default_rng(seed)
    n, uavs, goals_n = 40, 5, 7
    dist = euclidean_to(9, 8, rng.choice(72, goals_n, replace=False))
    old, new = rng.integers(0, 72, size=(2, n, uavs))
    new[:, 1] = new[:, 0]                                   # ties: not strictly nearer
    out = SimpleNamespace(cells=new, travel=rng.choice([0.0, 1.0, np.sqrt(2)], (n, uavs)),
                          violations=rng.integers(0, 2, (n, uavs)),
                          collisions=rng.integers(0, 3, (n, uavs)))
    targets = rng.integers(-1, goals_n, size=(n, uavs))
    goals = rng.random((n, uavs, goals_n)) < 0.5
    moving = rng.random((n, uavs)) < 0.8
    rewarded = rng.random((n, uavs)) < 0.2
    cfg, step = RewardConfig(), int(rng.integers(1, 200))
    rows = rng.permutation(n + 3)[:n]                       # into some episodes' totals
    want = np.zeros((n + 3, uavs))
    want[rows] += step_reward(cfg, 0.95, 200, step, dist, old, out, targets, goals, rewarded,
                              moving)
    got = np.zeros((n + 3, uavs))
    add_step_rewards(got, rows, cfg.base(out.travel, out.violations, out.collisions),
                     cfg.poi_value(step, 200), rewarded, dist, old, new, targets, goals, moving,
                     np.float32(cfg.alpha), np.float32(0.95), cfg.beta)
    np.testing.assert_array_equal(got, want)


def _first_best(values, mask):
    """The first index of the highest of ``values`` where ``mask`` (-1: none)."""
    return int(np.argmax(np.where(mask, values, -np.inf))) if mask.any() else -1


def test_parallel_update_does_not_depend_on_the_threads():
    rng = np.random.default_rng(4)
    n, uavs, cells, goals_n = 64, 4, 6, 5                  # few cells: rows are shared
    q0 = rng.normal(size=(uavs, cells, 9, goals_n)).astype(np.float32)
    old, new = rng.integers(0, cells, size=(2, n, uavs))
    goals = rng.random((n, uavs, goals_n)) < 0.5
    args = (old, rng.integers(0, 9, size=(n, uavs)), new, rng.random((n, uavs)) < 0.9,
            rng.normal(size=(n, uavs)).astype(np.float32),
            rng.random((cells, goals_n)).astype(np.float32),
            rng.integers(-1, goals_n, size=(n, uavs)), np.float32(50.0), np.float32(0.95),
            np.float32(0.5), np.float32(0.1), goals)
    runs = []
    for threads in (1, numba.config.NUMBA_NUM_THREADS):
        numba.set_num_threads(threads)
        q, best, greedy = q0.copy(), *np.empty((2, n, uavs), dtype=np.int64)
        q_update(q, *args, best, greedy, HOVER)
        runs.append((q, best, greedy))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    for one, other in zip(*runs):
        np.testing.assert_array_equal(one, other)
    # ... and each UAV's transitions applied in episode order, as a plain loop would:
    q = q0.copy()
    move, shared, dist, reached = args[3], args[4], args[5], args[6]
    for e in range(n):
        for u in range(uavs):
            s, a, s2 = old[e, u], args[1][e, u], new[e, u]
            v = q[u, s2].max(axis=0)
            assert runs[0][1][e, u] == _first_best(v, goals[e, u])
            if move[e, u]:
                bootstrap = np.where(np.arange(goals_n) == reached[e, u], np.float32(50.0),
                                     np.float32(0.95) * v)
                target = shared[e, u] + np.float32(0.5) * (
                    dist[s] - np.float32(0.95) * dist[s2]) + bootstrap
                q[u, s, a] += np.float32(0.1) * (target - q[u, s, a])
    np.testing.assert_array_equal(q, runs[0][0])
    best = runs[0][1]
    assert (best >= 0).any() and (best < 0).any()
    # The moves towards those targets, on the table as the step left it:
    np.testing.assert_array_equal(runs[0][2], greedy_actions(q, new, best, HOVER))
    # Targets given (the tours'), not picked: the moves towards them.
    given = rng.integers(-1, goals_n, size=(n, uavs))
    q, greedy = q0.copy(), np.empty((n, uavs), dtype=np.int64)
    q_update(q, *args[:-1], np.empty((0, 0, 0), dtype=bool), given.copy(), greedy, HOVER)
    np.testing.assert_array_equal(q, runs[0][0])
    np.testing.assert_array_equal(greedy, greedy_actions(q, new, given, HOVER))


def _reference_step(world: BatchWorld, actions: np.ndarray):
    """BatchWorld.step as numpy once said it (collisions by rules.collisions_of)."""
    grid, poi_of_cell = world.scenario.grid, world._poi_of_cell
    moving = world.alive & world.running[:, None]
    actions = np.where(moving, actions, HOVER)
    old = world.cells
    new = grid.next_cell[old, actions]
    violations = grid.refused[old, actions].astype(np.int64)
    travel = grid.travel[old, actions]
    collisions, _ = collisions_of(old, new, moving)
    remaining, visited = world.remaining.copy(), world.visited.copy()
    rows = np.arange(world.n)
    made = np.full(old.shape, -1, dtype=np.int64)
    for uav in range(old.shape[1]):
        poi = poi_of_cell[new[:, uav]]
        at = np.maximum(poi, 0)
        ok = moving[:, uav] & (poi >= 0) & (remaining[rows, at] > 0) & ~visited[rows, uav, at]
        visited[rows[ok], uav, at[ok]] = True
        remaining[rows[ok], at[ok]] -= 1
        made[ok, uav] = poi[ok]
    running = world.running & remaining.any(axis=1)
    return new, violations, travel, collisions, made, remaining, visited, running


def test_batch_world_step_follows_the_rules():
    # A crowded 5x5 map: UAVs meet, swap, bump into the NFZ and the edges, share POIs.
    s = Scenario(name='crowd', seed=1, width=5, length=5, max_steps=50,
                 uav_starts=((0, 0), (1, 0), (0, 1), (4, 4), (3, 4), (4, 3)),
                 pois=((2, 2), (1, 1), (3, 3), (0, 4)), redundancy=(2, 1, 2, 1),
                 no_fly_zones=((2, 0), (2, 4), (4, 0)))
    rng = np.random.default_rng(5)
    world = BatchWorld(s, 30)
    world.alive[rng.random(world.alive.shape) < 0.1] = False
    for _ in range(40):
        actions = rng.integers(0, 9, size=(world.n, s.n_uavs))
        want = _reference_step(world, actions)
        out = world.step(actions)
        got = (out.cells, out.violations, out.travel, out.collisions, out.visited,
               world.remaining, world.visited, world.running)
        for name, a, b in zip(('cells', 'violations', 'travel', 'collisions', 'visited',
                               'remaining', 'visited so far', 'running'), got, want):
            np.testing.assert_array_equal(a, b, err_msg=name)
    assert not world.running.all()                  # some worlds finished on the way


def test_goals_close_with_the_visits():
    s = Scenario(name='crowd', seed=1, width=4, length=4, max_steps=50,
                 uav_starts=((0, 0), (3, 3), (0, 3)), pois=((1, 1), (2, 2), (1, 2)),
                 redundancy=(2, 1, 3), no_fly_zones=())
    rng = np.random.default_rng(6)
    world = BatchWorld(s, 20)
    held = rng.random((s.n_uavs, s.n_pois)) < 0.7
    goals = open_goals(held, world.remaining, world.visited)
    closed = 0
    for _ in range(30):
        out = world.step(rng.integers(0, 9, size=(world.n, s.n_uavs)))
        before = goals.sum()
        close_goals(goals, out.visited, world.remaining)
        closed += before - goals.sum()
        np.testing.assert_array_equal(goals, open_goals(held, world.remaining, world.visited))
    assert closed > 0
