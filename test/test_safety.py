"""The move filter that keeps UAVs apart: no collision whatever the tables want."""
import numpy as np
from hypothesis import given, settings, strategies as st

from replanner_uav.uav import safe_action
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
    for _ in range(10):
        priorities = [(int(idle[u]), u) for u in range(n)]
        actions = []
        for u in range(n):
            ranked = rng.permutation(N_ACTIONS)
            others = [(int(positions[v]), priorities[v]) for v in range(n) if v != u]
            actions.append(safe_action(s, int(positions[u]), ranked, priorities[u], others))
        new = s.grid.next_cell[positions, actions]
        per_uav, pairs = collisions_of(positions[None], new[None], np.ones((1, n), bool))
        assert pairs[0] == 0
        positions = new
