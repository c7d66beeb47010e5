"""The move filter that keeps UAVs apart: no collision whatever the tables want."""
import numpy as np
from hypothesis import given, settings, strategies as st

from replanner_uav.uav import flight_priorities, safe_action
from replanner_world.rules import N_ACTIONS, collisions_of
from replanner_world.scenario import Scenario


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(2, 8), idle=st.lists(st.booleans(),
                                                                        min_size=8, max_size=8))
def test_no_two_uavs_ever_meet_or_swap(seed, n, idle):
    rng = np.random.default_rng(seed)
    size = 6
    cells = rng.choice(size * size, size=n + 3, replace=False)
    starts = [divmod(int(c), size) for c in cells[:n]]
    s = Scenario('t', 0, size, size, 10, tuple(starts), (divmod(int(cells[n]), size),), (1,),
                 tuple(divmod(int(c), size) for c in cells[n + 1:]))
    positions = np.array([s.grid.index(c) for c in starts])
    for step in range(10):
        priorities = flight_priorities(idle[:n], step)
        actions = []
        for u in range(n):
            ranked = rng.permutation(N_ACTIONS)
            others = [(int(positions[v]), priorities[v]) for v in range(n) if v != u]
            actions.append(safe_action(s, int(positions[u]), ranked, priorities[u], others))
        new = s.grid.next_cell[positions, actions]
        per_uav, pairs = collisions_of(positions[None], new[None], np.ones((1, n), bool))
        assert pairs[0] == 0
        positions = new


def toward(s: Scenario, cell: int, goal: int) -> list[int]:
    """Actions by how close they bring a UAV to ``goal`` (hovering before moving away)."""
    gx, gy = divmod(goal, s.length)

    def after(action):
        x, y = divmod(int(s.grid.next_cell[cell, action]), s.length)
        return max(abs(x - gx), abs(y - gy)), np.hypot(x - gx, y - gy), action
    return sorted(range(N_ACTIONS), key=after)


def fly_two(priorities_at, steps=40):
    """UAV 0 from (0, 0) to (1, 2), UAV 1 from (0, 1) to (2, 1): each ends up in the way of
    the other. The step both have arrived at, None if they never do."""
    s = Scenario('t', 0, 7, 7, 50, ((0, 0), (0, 1)), ((6, 6),), (1,), ())
    index = s.grid.index
    cells, goals = [index((0, 0)), index((0, 1))], [index((1, 2)), index((2, 1))]
    for step in range(steps):
        idle = [cells[u] == goals[u] for u in range(2)]
        if all(idle):
            return step
        priorities = priorities_at(idle, step)
        actions = [safe_action(s, cells[u], toward(s, cells[u], goals[u]), priorities[u],
                               [(cells[1 - u], priorities[1 - u])]) for u in range(2)]
        cells = [int(s.grid.next_cell[c, a]) for c, a in zip(cells, actions)]
    return None


def test_priorities_that_turn_every_step_free_two_uavs_a_fixed_order_blocks_for_good():
    # With UAV 0 always first, UAV 1 waits beside it on UAV 0's goal and UAV 0 waits for it.
    assert fly_two(lambda idle, step: [(int(i), u) for u, i in enumerate(idle)]) is None
    assert fly_two(flight_priorities) <= 4


def test_busy_uavs_go_before_idle_ones_and_each_busy_one_first_in_turn():
    idle = [False, True, False, False]
    firsts = set()
    for step in range(4):
        order = sorted(range(4), key=flight_priorities(idle, step).__getitem__)
        assert order[-1] == 1
        firsts.add(order[0])
        assert len(set(flight_priorities(idle, step))) == 4
    assert firsts == {0, 2, 3}
