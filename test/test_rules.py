"""The world rules of shared/formats.md, step by step on hand-made maps."""
import math

import numpy as np
import pytest

from replanner_world.rules import ACTION_NAMES, HOVER, Grid, path_distance, shortest_steps
from replanner_world.scenario import Scenario
from replanner_world.world import BatchWorld, World

A = {name: i for i, name in enumerate(ACTION_NAMES)}


def scenario(starts, pois, nfz=(), redundancy=None, size=(6, 6), max_steps=20):
    return Scenario(name='t', seed=0, width=size[0], length=size[1], max_steps=max_steps,
                    uav_starts=tuple(starts), pois=tuple(pois),
                    redundancy=tuple(redundancy or [1] * len(pois)),
                    no_fly_zones=tuple(nfz))


def cell_of(world, uav):
    return world.scenario.grid.cell(world.cells[uav])


def test_moves_follow_the_compass():
    world = World(scenario([(2, 2)], [(5, 5)]))
    world.step([A['N']])
    assert cell_of(world, 0) == (2, 3)
    world.step([A['SE']])
    assert cell_of(world, 0) == (3, 2)
    world.step([A['hover']])
    assert cell_of(world, 0) == (3, 2)
    assert world.distance[0] == pytest.approx(1 + math.sqrt(2))
    assert world.violations[0] == 0


def test_move_into_nfz_or_off_grid_is_refused_and_counted():
    world = World(scenario([(0, 0)], [(5, 5)], nfz=[(1, 0)]))
    world.step([A['E']])          # into the NFZ
    world.step([A['W']])          # off the grid
    world.step([A['S']])
    assert cell_of(world, 0) == (0, 0)
    assert world.violations[0] == 3
    assert world.distance[0] == 0.0


def test_no_corner_cutting_past_an_nfz_cell():
    # From (0,0) to (1,1) passes between (1,0) and (0,1); (1,0) is NFZ.
    world = World(scenario([(0, 0)], [(5, 5)], nfz=[(1, 0)]))
    world.step([A['NE']])
    assert cell_of(world, 0) == (0, 0)
    assert world.violations[0] == 1
    # With both orthogonal neighbours free the diagonal goes through.
    free = World(scenario([(0, 0)], [(5, 5)], nfz=[(3, 3)]))
    free.step([A['NE']])
    assert cell_of(free, 0) == (1, 1)


def test_same_cell_is_a_collision():
    world = World(scenario([(0, 0), (2, 0)], [(5, 5)]))
    world.step([A['E'], A['W']])
    assert world.collision_pairs == 1
    assert list(world.collisions) == [1, 1]


def test_swapping_cells_is_a_collision():
    world = World(scenario([(0, 0), (1, 0)], [(5, 5)]))
    world.step([A['E'], A['W']])
    assert world.collision_pairs == 1


def test_following_into_a_vacated_cell_is_not_a_collision():
    world = World(scenario([(0, 0), (1, 0)], [(5, 5)]))
    world.step([A['E'], A['E']])
    assert world.collision_pairs == 0


def test_refused_move_into_a_waiting_uav_still_collides_only_if_cells_meet():
    # UAV 1 tries to move into the NFZ and stays; UAV 0 moves onto it: same cell.
    world = World(scenario([(0, 0), (1, 0)], [(5, 5)], nfz=[(2, 0)]))
    world.step([A['E'], A['E']])
    assert cell_of(world, 1) == (1, 0)
    assert world.collision_pairs == 1
    assert world.violations.tolist() == [0, 1]


def test_poi_completes_at_the_first_step_a_uav_stands_on_it():
    world = World(scenario([(0, 0)], [(1, 1), (5, 5)]))
    world.step([A['NE']])
    assert [(v.poi, v.uav, v.step) for v in world.visits] == [(0, 0, 1)]
    world.step([A['hover']])
    assert len(world.visits) == 1


def test_redundancy_needs_distinct_uavs():
    world = World(scenario([(0, 0), (2, 2)], [(1, 1), (5, 5)], redundancy=[2, 1]))
    world.step([A['NE'], A['hover']])
    world.step([A['SW'], A['hover']])   # leave
    world.step([A['NE'], A['hover']])   # the same UAV again: does not count twice
    assert world.remaining.tolist() == [1, 1]
    world.step([A['E'], A['SW']])       # the second UAV arrives
    assert world.remaining.tolist() == [0, 1]
    assert [(v.poi, v.uav) for v in world.visits] == [(0, 0), (0, 1)]


def test_a_lost_uav_stops_its_path_ends_and_it_never_collides():
    world = World(scenario([(0, 0), (2, 0)], [(5, 5)]))
    world.lose(1)
    world.step([A['E'], A['W']])
    world.step([A['E'], A['W']])
    assert cell_of(world, 0) == (2, 0)
    assert world.collision_pairs == 0
    assert len(world.paths[0]) == 3 and len(world.paths[1]) == 1


def test_mission_terminates_when_every_visit_is_done():
    world = World(scenario([(0, 0)], [(1, 0)]))
    world.step([A['E']])
    assert world.terminated and world.done and not world.truncated


def test_batch_world_steps_worlds_independently():
    s = scenario([(0, 0), (3, 3)], [(1, 0), (4, 4)])
    batch = BatchWorld(s, 2)
    out = batch.step(np.array([[A['E'], HOVER], [HOVER, A['NE']]]))
    assert out.visited.tolist() == [[0, -1], [-1, 1]]
    assert batch.remaining.tolist() == [[0, 1], [1, 0]]


def test_shortest_steps_goes_around_walls():
    nfz = [(2, y) for y in range(0, 5)]
    grid = Grid.build(6, 6, nfz)
    dist = shortest_steps(grid, grid.index((0, 0)))
    # Up to (1,5) in 5, through the gap (2,5) and (3,5) orthogonally (no corner cutting past
    # the wall's end), then down five rows: 12 steps.
    assert dist[grid.index((4, 0))] == 12
    assert dist[grid.index((2, 0))] == -1


def test_path_distance_rule():
    assert path_distance([(0, 0), (1, 1), (1, 2), (1, 2)]) == pytest.approx(math.sqrt(2) + 1)
