"""Q-learning: routes around walls, the fused update against its numpy statement, tables."""
import dataclasses

import numpy as np
import pytest

from replanner_msgs_py.schema import InputError
from replanner_uav.config import Settings
from replanner_uav.kernels import q_update, q_update_reference
from replanner_uav.mission import fly
from replanner_uav.qtable import QTable, action_argmax, action_max, greedy_legs
from replanner_uav.trainer import Trainer
from replanner_world.rules import shortest_steps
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
    legs = greedy_legs(trainer.q[0], WALL, WALL.start_cells, WALL.max_steps)
    shortest = shortest_steps(WALL.grid, int(WALL.start_cells[0]))[WALL.poi_cells[0]]
    assert legs.steps[0, 0] == shortest
    result = fly(WALL, [trainer.q[0]], planner, wall_settings(2000))
    assert result['gc'] == 100.0 and result['ttr'] == shortest
    assert result['nfz_violations'] == 0
    assert max(y for _, y in result['paths'][0]) >= 7    # it went round the wall's end


def test_untrained_table_does_not_find_the_way():
    trainer = Trainer(WALL, wall_settings(0), 'qlearning')
    legs = greedy_legs(trainer.q[0], WALL, WALL.start_cells, WALL.max_steps)
    assert not np.isfinite(legs.steps[0, 0])


def test_learning_curve_rises():
    trainer = Trainer(WALL, wall_settings(640), 'qlearning')
    ear = np.array(trainer.train(640).ear)
    assert ear[-64:].mean() > ear[:64].mean() + 20


def test_fused_update_matches_numpy_statement():
    rng = np.random.default_rng(0)
    uavs, cells, goals, actions, k = 2, 30, 4, 9, 12
    q = rng.normal(size=(uavs, cells, goals, actions)).astype(np.float32)
    # Distinct updated (uav, cell) rows, bootstrapping from rows never updated: then the
    # fused kernel's in-order application cannot differ from the batch statement.
    rows = rng.choice(uavs * (cells // 2), size=k, replace=False)
    who, old = np.divmod(rows, cells // 2)
    acts = rng.integers(0, actions, size=k)
    new = rng.integers(cells // 2, cells, size=k)
    moving = rng.random(k) < 0.8
    shared = rng.normal(size=k).astype(np.float32)
    dist = rng.random((cells, goals)).astype(np.float32)
    reached = np.where(rng.random(k) < 0.3, rng.integers(0, goals, size=k), -1)
    args = (who, old, acts, new, moving, shared, dist, reached, np.float32(50.0),
            np.float32(0.95), np.float32(0.5), np.float32(0.1))
    q_ref = q.copy()
    v_ref = q_update_reference(q_ref, *args)
    v = np.empty((k, goals), dtype=np.float32)
    q_update(q, *args, v)
    np.testing.assert_allclose(q, q_ref, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(v, v_ref, rtol=1e-6)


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
        runs.append((trainer.q.copy(), stats.ear))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
