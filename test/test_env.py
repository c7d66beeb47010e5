"""The world rules as a PettingZoo ParallelEnv."""
import warnings

import numpy as np
import pytest

pytest.importorskip('pettingzoo')

from pettingzoo.test import parallel_api_test  # noqa: E402

from replanner_world.env import parallel_env  # noqa: E402
from replanner_world.reward import RewardConfig  # noqa: E402
from replanner_world.rules import HOVER, N_ACTIONS  # noqa: E402


def test_the_environment_passes_the_pettingzoo_parallel_api_test(small_scenario):
    with warnings.catch_warnings():
        warnings.simplefilter('error')          # what the API test only warns about, too
        parallel_api_test(parallel_env(small_scenario.to_json()), num_cycles=300)


def test_a_live_mission_passes_the_api_test_and_shows_no_poi_before_it_appears(
        small_scenario):
    import dataclasses

    from replanner_world.scenario import generate

    from conftest import SMALL
    scenario = generate(dataclasses.replace(SMALL, appear_count=2, move_count=2,
                                            change_window=(3, 6)))
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        parallel_api_test(parallel_env(scenario), num_cycles=100)
    env = parallel_env(scenario)
    observations, _ = env.reset()
    late = np.flatnonzero(scenario.appear_steps > 0)
    pois = observations['uav_0']['observation'][3 + 2 * scenario.n_uavs:].reshape(-1, 4)
    assert (pois[late] == 0).all() and (pois[scenario.appear_steps == 0, 2] == 1).all()
    for _ in range(6):
        observations, *_ = env.step({a: 0 for a in env.agents})
    pois = observations['uav_0']['observation'][3 + 2 * scenario.n_uavs:].reshape(-1, 4)
    scale = np.array([scenario.width - 1, scenario.length - 1])
    board = scenario.board(6)
    for j in range(scenario.n_pois):
        assert np.allclose(pois[j, :2] * scale, scenario.grid.cell(int(board[j])))


def test_a_scenario_file_makes_the_same_environment(tmp_path, small_scenario):
    from replanner_world.fields import write_json
    write_json(tmp_path / 's.json', small_scenario.to_json())
    env = parallel_env(tmp_path / 's.json')
    assert env.possible_agents == [f'uav_{u}' for u in range(small_scenario.n_uavs)]
    assert env.scenario.digest == small_scenario.digest


def test_the_mask_refuses_exactly_the_moves_the_rules_refuse(small_scenario):
    env = parallel_env(small_scenario)
    observations, _ = env.reset(seed=1)
    grid = small_scenario.grid
    for u, agent in enumerate(env.possible_agents):
        mask = observations[agent]['action_mask']
        cell = small_scenario.start_cells[u]
        assert mask.shape == (N_ACTIONS,) and mask[HOVER] == 1
        assert np.array_equal(mask == 0, grid.refused[cell])


def test_a_random_masked_policy_flies_an_episode_the_world_scores(small_scenario):
    """An episode ends by completion or at max_steps, with the world's own result: the
    visits made and the rewards handed out agree with it, and a masked policy never
    breaks a rule."""
    env = parallel_env(small_scenario)
    observations, _ = env.reset(seed=3)
    rng = np.random.default_rng(3)
    total, steps = dict.fromkeys(env.possible_agents, 0.0), 0
    while env.agents:
        actions = {a: int(rng.choice(np.flatnonzero(observations[a]['action_mask'])))
                   for a in env.agents}
        observations, rewards, terminations, truncations, _ = env.step(actions)
        for agent, r in rewards.items():
            total[agent] += r
            assert env.observation_space(agent).contains(observations[agent])
        steps += 1
    result = env.result('random')
    assert steps == result['steps'] <= small_scenario.max_steps
    assert result['nfz_violations'] == 0
    assert result['ear'] == pytest.approx(np.mean(list(total.values())), abs=1e-3)
    assert result['gc'] == pytest.approx(100.0 * len(result['visits'])
                                         / small_scenario.total_visits, abs=0.1)
    assert all(terminations.values()) == (result['ttr'] is not None)
    with pytest.raises(RuntimeError):
        env.step({})


def test_a_visit_earns_the_poi_reward_once(small_scenario):
    """Flying a UAV straight onto a POI pays the POI reward that step, and only to it."""
    from replanner_world.rules import MOVES
    env = parallel_env(small_scenario)
    env.reset()
    s, grid = small_scenario, small_scenario.grid
    start = grid.cell(s.start_cells[0])
    poi = min(range(s.n_pois), key=lambda j: max(abs(s.pois[j][0] - start[0]),
                                                 abs(s.pois[j][1] - start[1])))
    rewards = {}
    for _ in range(s.max_steps):
        x, y = grid.cell(env._world.cells[0])
        dx, dy = np.sign(s.pois[poi][0] - x), np.sign(s.pois[poi][1] - y)
        move = [i for i, m in enumerate(MOVES) if tuple(m) == (dx, dy)][0]
        if grid.refused[env._world.cells[0], move]:
            pytest.skip('a no-fly zone lies on the straight line')
        _, rewards, _, _, _ = env.step({a: (move if a == 'uav_0' else HOVER)
                                        for a in env.agents})
        if env._world.visited[0, poi]:
            break
    assert env._world.visited[0, poi]
    lowest_poi_reward = RewardConfig().poi_value(s.max_steps, s.max_steps)   # 50
    assert rewards['uav_0'] > lowest_poi_reward - 10            # less a step's costs
    assert all(r < 0 for a, r in rewards.items() if a != 'uav_0')


@pytest.mark.parametrize('action', [9, -1, 1000, 1.7, 'N', None])
def test_an_action_outside_the_space_is_refused_and_changes_nothing(small_scenario, action):
    env = parallel_env(small_scenario)
    env.reset()
    with pytest.raises(ValueError, match="actions\\['uav_0'\\]"):
        env.step({'uav_0': action})
    with pytest.raises(ValueError, match='no such agent'):
        env.step({'uav_9': 0})
    with pytest.raises(ValueError, match='a dict of agent'):
        env.step([0, 0, 0])
    assert env.result()['steps'] == 0 and env.result()['dt'] == 0.0
    env.step({'uav_1': np.int64(HOVER)})          # the others hover
    assert env.result()['steps'] == 1
