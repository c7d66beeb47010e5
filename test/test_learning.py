"""Q-learning: routes around walls, the fused update against its numpy statement, tables."""
import dataclasses
from types import SimpleNamespace

import numba
import numpy as np
import pytest

from replanner_msgs_py.schema import InputError
from replanner_uav.config import Settings
from replanner_uav.kernels import q_update, q_update_reference
from replanner_uav.learning import GoalUpdate, OnlineLearner
from replanner_uav.mission import fly
from replanner_uav.qtable import QTable, action_argmax, action_max, greedy_legs
from replanner_uav.trainer import Trainer
from replanner_world.rules import N_ACTIONS, shortest_steps
from replanner_world.scenario import Scenario

WALL = Scenario(name='wall', seed=1, width=9, length=9, max_steps=40,
                uav_starts=((1, 1),), pois=((7, 1),), redundancy=(1,),
                no_fly_zones=tuple((4, y) for y in range(7)))


def wall_settings(episodes):
    return Settings().with_learning(episodes=episodes, episode_steps=40, parallel_episodes=32,
                                    epsilon_decay=0.995)


@pytest.mark.parametrize('planner', ['qlearning', 'economic'])
def test_learns_the_shortest_route_around_a_wall(planner):
    trainer = Trainer(WALL, wall_settings(2000), planner)
    stats = trainer.train(2000)
    assert stats.episodes == 2000 and stats.agent_steps > 0
    table = trainer.tables[0].values
    legs = greedy_legs(table, WALL, WALL.start_cells, WALL.max_steps)
    shortest = shortest_steps(WALL.grid, int(WALL.start_cells[0]))[WALL.poi_cells[0]]
    assert legs.steps[0, 0] == shortest
    result = fly(WALL, [table], planner, wall_settings(2000))
    assert result['gc'] == 100.0 and result['ttr'] == shortest
    assert result['nfz_violations'] == 0
    assert max(y for _, y in result['paths'][0]) >= 7    # it went round the wall's end


def test_untrained_table_does_not_find_the_way():
    trainer = Trainer(WALL, wall_settings(0), 'qlearning')
    legs = greedy_legs(trainer.tables[0].values, WALL, WALL.start_cells, WALL.max_steps)
    assert not np.isfinite(legs.steps[0, 0])


def test_learning_curve_rises():
    trainer = Trainer(WALL, wall_settings(640), 'qlearning')
    ear = np.array(trainer.train(640).ear)
    assert ear[-64:].mean() > ear[:64].mean() + 20


def test_fused_update_matches_numpy_statement():
    rng = np.random.default_rng(0)
    uavs, cells, goals, actions, n = 2, 30, 4, 9, 6
    q = rng.normal(size=(uavs, cells, actions, goals)).astype(np.float32)
    # Distinct updated (uav, cell) rows, bootstrapping from rows never updated: then the
    # fused kernel's in-order application cannot differ from the batch statement.
    old = np.stack([rng.choice(cells // 2, size=n, replace=False) for _ in range(uavs)], 1)
    acts = rng.integers(0, actions, size=(n, uavs))
    new = rng.integers(cells // 2, cells, size=(n, uavs))
    moving = rng.random((n, uavs)) < 0.8
    shared = rng.normal(size=(n, uavs)).astype(np.float32)
    dist = rng.random((cells, goals)).astype(np.float32)
    reached = np.where(rng.random((n, uavs)) < 0.3, rng.integers(0, goals, size=(n, uavs)), -1)
    args = (old, acts, new, moving, shared, dist, reached, np.float32(50.0),
            np.float32(0.95), np.float32(0.5), np.float32(0.1))
    masks = rng.random((n, uavs, goals)) < 0.6                  # the goals to choose from
    before = q.copy()
    q_ref = q.copy()
    v_ref = q_update_reference(q_ref, *args)
    best, greedy = np.empty((2, n, uavs), dtype=np.int64)
    q_update(q, *args, masks, best, greedy, 0)
    assert (q != before).sum() == goals * moving.sum()           # a row per move
    np.testing.assert_allclose(q, q_ref, rtol=1e-6, atol=1e-6)
    want = np.where(masks.any(axis=2), np.where(masks, v_ref, -np.inf).argmax(axis=2), -1)
    np.testing.assert_array_equal(best, want)
    uav = np.broadcast_to(np.arange(uavs), (n, uavs))
    moves = q[uav, new, :, np.maximum(best, 0)].argmax(axis=-1)
    np.testing.assert_array_equal(greedy, np.where(best >= 0, moves, 0))
    nothing = np.empty((0, 0), dtype=np.int64)                    # no goals: no choice
    q_update(q, *args, np.empty((0, 0, 0), dtype=bool), nothing, nothing, 0)


def test_action_max_and_argmax_match_numpy():
    q = np.random.default_rng(1).normal(size=(5, 3, 4, 9)).astype(np.float32)
    q[0, 0, 0, :] = 1.0                     # ties go to the first action
    np.testing.assert_array_equal(action_max(q), q.max(axis=-1))
    np.testing.assert_array_equal(action_argmax(q), q.argmax(axis=-1))


def test_table_round_trip(tmp_path):
    table = QTable.fresh(WALL, 0, 0.01, np.random.default_rng(0))
    path = tmp_path / 'uav_0.npz'
    table.save(path)
    again = QTable.load(path, WALL, 0)
    np.testing.assert_array_equal(again.values, table.values)
    assert again.meta['scenario'] == WALL.digest


def test_table_for_another_scenario_is_refused(tmp_path):
    other = dataclasses.replace(WALL, pois=((7, 2),))
    table = QTable.fresh(other, 0, 0.01, np.random.default_rng(0))
    table.save(tmp_path / 't.npz')
    with pytest.raises(InputError) as caught:
        QTable.load(tmp_path / 't.npz', WALL, 0)
    assert caught.value.field.endswith('meta.scenario')
    with pytest.raises(InputError) as caught:
        QTable.load(tmp_path / 't.npz', other, 1)
    assert caught.value.field.endswith('meta.uav')


@pytest.mark.parametrize('content', [b'', b'not a zip', b'PK\x03\x04garbage'])
def test_unreadable_table_is_refused(tmp_path, content):
    path = tmp_path / 'bad.npz'
    path.write_bytes(content)
    with pytest.raises(InputError) as caught:
        QTable.load(path, WALL, 0)
    assert str(path) in caught.value.field


def test_table_with_wrong_shape_or_nan_is_refused(tmp_path):
    table = QTable.fresh(WALL, 0, 0.01, np.random.default_rng(0))
    table.values = table.values[:, :, :5].copy()
    table.save(tmp_path / 'short.npz')
    with pytest.raises(InputError, match='values'):
        QTable.load(tmp_path / 'short.npz', WALL, 0)
    table = QTable.fresh(WALL, 0, 0.01, np.random.default_rng(0))
    table.values[3, 0, 0] = np.nan
    table.save(tmp_path / 'nan.npz')
    with pytest.raises(InputError, match='non-finite'):
        QTable.load(tmp_path / 'nan.npz', WALL, 0)


def test_training_is_reproducible():
    runs = []
    for _ in range(2):
        trainer = Trainer(WALL, wall_settings(64), 'economic')
        stats = trainer.train(64)
        runs.append((trainer.q_by_action.copy(), stats.ear))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]


def _greedy_legs_reference(values, scenario, sources, horizon):
    """greedy_legs as a plain walk: every (source, goal) leg one step at a time, to the
    horizon, the goal, or a move that goes nowhere."""
    grid, goal_cells = scenario.grid, scenario.poi_cells
    steps = np.full((len(sources), scenario.n_pois), np.inf)
    distance = steps.copy()
    for r, source in enumerate(sources):
        for g, goal_cell in enumerate(goal_cells):
            cell, flown = int(source), 0.0
            if cell == goal_cell:
                steps[r, g] = distance[r, g] = 0.0
                continue
            for t in range(1, horizon + 1):
                action = int(np.argmax(values[cell, g]))
                flown += grid.travel[cell, action]
                nxt = int(grid.next_cell[cell, action])
                if nxt == goal_cell:
                    steps[r, g], distance[r, g] = t, flown
                    break
                if nxt == cell:
                    break
                cell = nxt
    return steps, distance


@pytest.mark.parametrize('horizon', [0, 3, 40])
def test_greedy_legs_match_a_plain_walk(small_scenario, small_tables, horizon):
    s = small_scenario
    sources = np.concatenate([s.start_cells, s.poi_cells])
    untrained = QTable.fresh(s, 0, 1.0, np.random.default_rng(2)).values
    flown = []
    for values in small_tables['economic'] + [untrained]:
        legs = greedy_legs(values, s, sources, horizon)
        steps, distance = _greedy_legs_reference(values, s, sources, horizon)
        np.testing.assert_array_equal(legs.steps, steps)
        np.testing.assert_array_equal(legs.distance, distance)
        flown.append(steps)
    if horizon == 40:                       # legs that arrive, and legs that do not
        flown = np.concatenate(flown)
        assert ((flown > 0) & np.isfinite(flown)).any() and np.isinf(flown).any()


def test_trainer_tables_view_one_array_and_save_as_tables(tmp_path):
    trainer = Trainer(WALL, wall_settings(64), 'qlearning')
    trainer.train(64)
    table = trainer.tables[0]
    assert np.shares_memory(table.values, trainer.q_by_action)
    np.testing.assert_array_equal(table.values, trainer.q_by_action[0].transpose(0, 2, 1))
    table.save(tmp_path / 'uav_0.npz')
    loaded = QTable.load(tmp_path / 'uav_0.npz', WALL, 0)
    assert loaded.values.flags.c_contiguous
    np.testing.assert_array_equal(loaded.values, table.values)
    again = Trainer(WALL, wall_settings(64), 'qlearning', [loaded])   # --resume
    np.testing.assert_array_equal(again.q_by_action, trainer.q_by_action)
    assert np.shares_memory(loaded.values, again.q_by_action) and again.episodes_done == 64


def test_fresh_table_fills_the_array_it_is_given():
    rng = np.random.default_rng(0)
    shape = (WALL.grid.n_cells, N_ACTIONS, WALL.n_pois)
    out = np.zeros(shape, dtype=np.float32).transpose(0, 2, 1)     # a trainer's view
    table = QTable.fresh(WALL, 0, 0.01, rng, out=out)
    assert table.values is out and np.abs(out).max() <= 0.01 and out.any()
    alone = QTable.fresh(WALL, 0, 0.01, np.random.default_rng(0)).values
    np.testing.assert_array_equal(out, alone)
    with pytest.raises(ValueError, match='float32'):
        QTable.fresh(WALL, 0, 0.01, rng, out=np.zeros(out.shape))


def test_table_of_another_dtype_is_refused(tmp_path):
    table = QTable.fresh(WALL, 0, 0.01, np.random.default_rng(0))
    table.values = table.values.astype(np.float64)
    table.save(tmp_path / 'f64.npz')
    with pytest.raises(InputError, match='float32') as caught:
        QTable.load(tmp_path / 'f64.npz', WALL, 0)
    assert caught.value.field.endswith('values')


def test_online_learning_updates_the_table_as_training_would():
    settings = wall_settings(0)
    table = QTable.fresh(WALL, 0, 1.0, np.random.default_rng(3)).values
    batch = table.transpose(0, 2, 1)[None].copy()           # the trainer's layout
    learner = OnlineLearner(0, table, WALL, settings)
    grid = WALL.grid
    before = SimpleNamespace(cells=[(3, 1)], alive=[True], pois=())
    after = SimpleNamespace(cells=[(3, 2)], alive=[True], pois=())
    action = 1                                              # N: (3, 1) -> (3, 2)
    learner.learn(before, action, after)
    old, new = grid.index((3, 1)), grid.index((3, 2))
    one = lambda x: np.asarray(x).reshape(1, 1)             # noqa: E731
    GoalUpdate(WALL, settings)(batch, one(old), one(action), one(new), one(True),
                               one(grid.travel[old, action]), one(False), one(0))
    np.testing.assert_array_equal(table, batch[0].transpose(0, 2, 1))
    assert learner.transitions == 1


def test_training_does_not_depend_on_the_number_of_threads():
    runs = []
    for threads in (1, numba.config.NUMBA_NUM_THREADS):
        numba.set_num_threads(threads)
        trainer = Trainer(WALL, wall_settings(64), 'economic')
        stats = trainer.train(64)
        runs.append((trainer.q_by_action.copy(), stats.ear))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]


def _train_a_little(_=None):
    trainer = Trainer(WALL, wall_settings(32), 'qlearning')
    trainer.train(32)
    return float(trainer.q_by_action.sum())


def test_a_forked_worker_trains_after_its_parent_did():
    # The evaluation forks its workers, sometimes after training in the parent: the
    # parallel kernels' threading layer must survive that (GNU OpenMP's does not).
    import multiprocessing
    here = _train_a_little()
    pool = multiprocessing.get_context('fork').Pool(1)
    try:
        assert pool.apply_async(_train_a_little).get(timeout=120) == here
    finally:
        pool.terminate()
    assert numba.threading_layer() != 'omp'
