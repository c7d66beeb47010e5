"""The classic baselines: exact shortest paths, the same rules, replayable results."""
import numpy as np
import pytest

from replanner_uav.baselines import BASELINES, ExactPaths, exact_finish, fly_baseline, ssi_tours
from replanner_uav.config import Settings
from replanner_world.metrics import replay
from replanner_world.rules import shortest_steps
from replanner_world.scenario import Scenario, ScenarioConfig, generate


@pytest.mark.parametrize('planner', BASELINES)
def test_baselines_complete_and_replay(small_scenario, planner):
    result = fly_baseline(small_scenario, planner, Settings())
    assert result['planner'] == planner and result['gc'] == 100.0
    assert result['collisions'] == 0 and result['nfz_violations'] == 0
    again = replay(result)
    for key in ('dt', 'gc', 'ttr', 'collisions', 'visits'):
        assert again[key] == result[key], key


def test_exact_paths_agree_with_breadth_first_search(small_scenario):
    paths = ExactPaths(small_scenario)
    for j, poi in enumerate(small_scenario.poi_cells):
        bfs = shortest_steps(small_scenario.grid, int(poi))
        reachable = bfs >= 0
        np.testing.assert_array_equal(paths.to_poi[j][reachable], bfs[reachable])


@pytest.mark.parametrize('minimax', [False, True])
def test_ssi_allocates_every_visit_once_to_distinct_uavs(minimax):
    s = generate(ScenarioConfig(width=16, length=16, uav_count=4, poi_count=9,
                                redundancy=(1, 2, 3, 1, 1, 2, 1, 1, 4), seed=4))
    tours = ssi_tours(ExactPaths(s), s, minimax)
    for tour in tours:
        assert len(set(tour)) == len(tour)
    counts = np.bincount([p for t in tours for p in t], minlength=s.n_pois)
    assert counts.tolist() == list(s.redundancy)


def test_a_lone_greedy_uav_flies_the_nearest_neighbour_tour():
    s = Scenario('line', 0, 12, 3, 40, ((0, 1),), ((3, 1), (11, 1), (6, 1)), (1, 1, 1), ())
    result = fly_baseline(s, 'greedy', Settings())
    assert [v['poi'] for v in result['visits']] == [0, 2, 1]
    assert result['ttr'] == 11 and result['dt'] == 11.0


@pytest.mark.parametrize('makespan', [False, True])
def test_reference_routes_cover_every_visit_on_distinct_uavs(makespan):
    from replanner_uav.baselines import reference_tours
    s = generate(ScenarioConfig(width=16, length=16, uav_count=4, poi_count=9,
                                redundancy=(1, 2, 3, 1, 1, 2, 1, 1, 4), seed=4))
    paths = ExactPaths(s)
    tours = reference_tours(paths, s, makespan, solutions=100)
    for tour in tours:
        assert len(set(tour)) == len(tour)
    counts = np.bincount([p for t in tours for p in t], minlength=s.n_pois)
    assert counts.tolist() == list(s.redundancy)
    assert tours == reference_tours(paths, s, makespan, solutions=100)   # reproducible


def test_reference_beats_the_auction_at_its_own_objective(small_scenario):
    from replanner_uav.baselines import reference_tours
    paths = ExactPaths(small_scenario)

    def finish(tours):
        ends = []
        for u, tour in enumerate(tours):
            cells = [small_scenario.start_cells[u]] + [small_scenario.poi_cells[p] for p in tour]
            ends.append(sum(paths.to_poi[p, c] for p, c in zip(tour, cells)))
        return max(ends), sum(ends)
    makespan = finish(reference_tours(paths, small_scenario, True, solutions=200))[0]
    total = finish(reference_tours(paths, small_scenario, False, solutions=200))[1]
    assert makespan <= finish(ssi_tours(paths, small_scenario, True))[0]
    assert total <= finish(ssi_tours(paths, small_scenario, False))[1]


def test_exact_finish_of_tours_on_an_open_map():
    # No NFZ: the fewest king moves between two cells is their Chebyshev distance.
    scenario = generate(ScenarioConfig(width=12, length=12, uav_count=2, poi_count=4,
                                       nfz_fraction=0.0, seed=3))
    def cheb(a, b):
        return max(abs(a[0] - b[0]), abs(a[1] - b[1]))
    tours = [[2, 0, 3], []]
    start = scenario.uav_starts[0]
    pois = scenario.pois
    expected = cheb(start, pois[2]) + cheb(pois[2], pois[0]) + cheb(pois[0], pois[3])
    assert exact_finish(ExactPaths(scenario), scenario, tours) == [expected, 0]


def test_the_lower_bound_is_the_farthest_poi_from_its_kth_nearest_start(small_scenario):
    from replanner_uav.allocbench import lower_bound
    line = Scenario(name='line', seed=0, width=12, length=1, max_steps=50,
                    uav_starts=((0, 0), (11, 0)), pois=((3, 0), (7, 0)), redundancy=(1, 2),
                    no_fly_zones=())
    # POI 0: nearest start 3 steps away; POI 1 needs both UAVs, the farther is 7 away.
    assert lower_bound(line) == 7
    bound = lower_bound(small_scenario)
    for planner in BASELINES:
        result = fly_baseline(small_scenario, planner, Settings())
        assert result['ttr'] is None or result['ttr'] >= bound, planner
