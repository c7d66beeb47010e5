"""The compiled helpers against plain statements of what they compute."""
import numpy as np

from replanner_uav.kernels import best_goals, greedy_actions, tour_targets
from replanner_world.reward import others_nearer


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
    q = rng.normal(size=(3, 10, 4, 9)).astype(np.float32)
    q[0, 2, 1, :] = 0.0                                         # a tie: first action wins
    cells = rng.integers(0, 10, size=(7, 3))
    cells[0, 0] = 2
    targets = rng.integers(-1, 4, size=(7, 3))
    targets[0, 0] = 1
    actions = greedy_actions(q, cells, targets, 0)
    for e in range(7):
        for u in range(3):
            want = 0 if targets[e, u] < 0 else int(np.argmax(q[u, cells[e, u], targets[e, u]]))
            assert actions[e, u] == want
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
