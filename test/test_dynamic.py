"""Missions whose POIs appear and move: the world's rules, the UAVs' knowledge (the ticks
alone, never the scenario's future), goals learned when a POI appears, and the market
placing and re-trading the contracts."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from replanner_msgs_py.faults import FaultModel
from replanner_uav.config import Settings
from replanner_uav.learning import learn_goal
from replanner_uav.market import initial_deal
from replanner_uav.mission import fly, make_agents
from replanner_uav.network import SimNetwork
from replanner_uav.qtable import greedy_legs
from replanner_uav.store import load_tables, train_tables
from replanner_world.controller import WorldController, WorldParams
from replanner_world.metrics import build_result, replay
from replanner_world.referee import Referee
from replanner_world.rules import radio_groups, shortest_steps
from replanner_world.scenario import (PoiMove, ScenarioConfig, generate, load_scenario,
                                      scenario_from_json)
from replanner_world.world import World

from conftest import SMALL, small_settings

CONFIG = Path(__file__).resolve().parents[1] / 'config'
E, HOVER = 3, 0
DYNAMIC = dataclasses.replace(SMALL, name='small-dynamic', appear_count=2, move_count=2,
                              change_window=(5, 25))


def corridor(**changes):
    """A 6x1 corridor: a UAV at x=0, POI 0 at x=2, POI 1 at x=5."""
    return scenario_from_json({
        'format': 'replanner.scenario/1', 'name': 'corridor', 'seed': 0, 'width': 6,
        'length': 1, 'max_steps': 20, 'uav_starts': [[0, 0]], 'pois': [[2, 0], [5, 0]],
        'no_fly_zones': [], **changes})


def test_the_case_study_config_draws_its_changes_in_the_window():
    static = load_scenario(CONFIG / 'case_study.yaml')
    live = load_scenario(CONFIG / 'case_study_dynamic.yaml')
    late = [t for t in live.poi_appear if t > 0]
    assert len(late) == 4 and all(10 <= t <= 60 for t in late)
    assert len(live.poi_moves) == 3 and all(10 <= m.step <= 60 for m in live.poi_moves)
    assert len({m.poi for m in live.poi_moves}) == 3
    # The changes come from a stream of their own: the map is the static case study's.
    assert (live.uav_starts, live.pois, live.no_fly_zones) == \
        (static.uav_starts, static.pois, static.no_fly_zones)
    again = scenario_from_json(json.loads(json.dumps(live.to_json())))
    assert again == live and again.digest == live.digest
    assert 'poi_appear' not in static.to_json() and 'poi_moves' not in static.to_json()


def test_a_poi_counts_only_from_its_step_and_only_where_it_is():
    s = corridor(poi_appear=[3, 0], poi_moves=[{'step': 4, 'poi': 1, 'to': [3, 0]}])
    world = World(s)
    for action in (E, E, HOVER, E):     # x = 1, 2 (POI 0 not there yet), 2 (it is), 3
        world.step([action])
    assert [(v.poi, v.step) for v in world.visits] == [(0, 3), (1, 4)]
    result = build_result(s, 'qlearning', world, np.zeros(1), {})
    again = replay(result)
    assert again['visits'] == result['visits'] and again['ttr'] == 4


def test_a_poi_visited_before_it_moves_stays_visited_and_its_old_cell_is_nothing():
    s = corridor(poi_moves=[{'step': 3, 'poi': 0, 'to': [4, 0]}])
    world = World(s)
    world.step([E])
    world.step([E])                     # POI 0 at x=2 visited at step 2
    world.step([E])
    world.step([E])                     # x = 4, where POI 0 went: already visited
    assert [(v.poi, v.step) for v in world.visits] == [(0, 2)]
    s = corridor(poi_moves=[{'step': 2, 'poi': 0, 'to': [4, 0]}])
    world = World(s)
    for _ in range(4):
        world.step([E])
    assert [(v.poi, v.step) for v in world.visits] == [(0, 4)]


def test_the_tick_tells_nothing_of_a_poi_before_it_appears():
    s = corridor(poi_appear=[0, 2])
    referee = Referee(s, small_settings().reward, 0.9, 'economic')
    tick = referee.tick()
    assert tick.pois == ((2, 0), ()) and tick.remaining == (1, 0) and tick.board == 0
    referee.apply({})
    referee.apply({})
    tick = referee.tick()
    assert tick.pois == ((2, 0), (5, 0)) and tick.remaining == (1, 1) and tick.board == 2


def test_a_goal_learned_in_flight_routes_along_shortest_paths(small_scenario, small_tables):
    values = small_tables['economic'][0].copy()
    s = small_scenario
    taken = set(s.start_cells) | set(s.poi_cells)
    reach = shortest_steps(s.grid, int(s.start_cells[0]))
    cell = next(int(c) for c in np.flatnonzero(reach > 6) if int(c) not in taken)
    values[:, 0, :] = np.random.default_rng(1).uniform(-1, 1, size=values[:, 0, :].shape)
    sweeps = learn_goal(values, s, small_settings(), 0, cell)
    board = s.poi_cells.copy()
    board[0] = cell
    legs = greedy_legs(values, s, s.start_cells, s.max_steps, board).steps[:, 0]
    assert sweeps < 20
    assert legs.tolist() == [float(shortest_steps(s.grid, int(c))[cell]) for c in s.start_cells]


@pytest.fixture(scope='module')
def dynamic(tmp_path_factory):
    scenario = generate(DYNAMIC)
    root = tmp_path_factory.mktemp('dynamic')
    settings = small_settings()
    train_tables(scenario, settings, 'economic', root, progress=False)
    return scenario, [t.values for t in load_tables(root, scenario)], settings


def test_tables_of_a_live_mission_know_only_the_pois_present_at_the_start(dynamic):
    scenario, tables, _ = dynamic
    late = np.flatnonzero(scenario.appear_steps > 0)
    assert late.size == 2
    assert all((values[:, late, :] == 0).all() for values in tables)
    assert all((values[:, scenario.appear_steps == 0, :] != 0).any() for values in tables)


def scrambled(scenario):
    """The same start, another future: POIs that appear later sit elsewhere and come at
    other steps, and the moves go elsewhere at other steps."""
    late = set(np.flatnonzero(scenario.appear_steps > 0).tolist())
    taken = set(scenario.uav_starts) | set(scenario.pois) | {m.to for m in scenario.poi_moves}
    reach = shortest_steps(scenario.grid, int(scenario.start_cells[0]))
    free = iter(scenario.grid.cell(int(c)) for c in np.flatnonzero(reach >= 0)[::-1]
                if scenario.grid.cell(int(c)) not in taken)
    pois = [next(free) if j in late else p for j, p in enumerate(scenario.pois)]
    appear = [t + 3 if t else 0 for t in scenario.poi_appear]
    moves = [PoiMove(m.step + 1, m.poi, next(free)) for m in scenario.poi_moves]
    return dataclasses.replace(scenario, pois=tuple(pois), poi_appear=tuple(appear),
                               poi_moves=tuple(moves))


def fly_informed(world_scenario, uav_scenario, tables, settings):
    """A mission of ``world_scenario`` whose UAVs were given ``uav_scenario``."""
    world = WorldController(world_scenario, settings.reward, settings.learning.gamma,
                            WorldParams(planner='economic'))
    agents = make_agents(uav_scenario, tables, 'economic', settings, world_scenario.seed)
    SimNetwork(world, agents, FaultModel(), 0, (), None, None).run()
    return world.result


def test_a_live_mission_completes_and_no_uav_reads_ahead_in_the_scenario(dynamic):
    scenario, tables, settings = dynamic
    result = fly(scenario, tables, 'economic', settings)
    assert result['gc'] == 100.0 and result['market_breaches'] == []
    assert result['collisions'] == 0 and result['nfz_violations'] == 0
    again = replay(result)
    assert (again['visits'], again['ttr'], again['dt']) == \
        (result['visits'], result['ttr'], result['dt'])
    # Every change of the POIs opened a market session with a roll call: the contracts of
    # a new POI were nobody's, and went to whoever valued them most.
    assert result['messages']['roll_calls'] == len(scenario.change_steps)
    appear = scenario.appear_steps
    assert all(v['step'] >= appear[v['poi']] for v in result['visits'])
    # The UAVs fly the same mission whatever the scenario file says of the future.
    other = scrambled(scenario)
    assert other.start_view()[0] == scenario.start_view()[0] and other != scenario
    assert fly_informed(scenario, other, tables, settings) == result
    assert fly(scenario, tables, 'economic', settings) == result   # tables untouched


def test_a_moved_poi_is_revalued_and_traded_to_the_uav_now_nearer():
    """Two UAVs at the ends of a corridor; POI 0 starts by UAV 0 and jumps beside UAV 1."""
    s = scenario_from_json({
        'format': 'replanner.scenario/1', 'name': 'jump', 'seed': 0, 'width': 16,
        'length': 1, 'max_steps': 40, 'uav_starts': [[0, 0], [15, 0]],
        'pois': [[3, 0], [12, 0]], 'no_fly_zones': [],
        'poi_moves': [{'step': 1, 'poi': 0, 'to': [14, 0]}]})
    settings = small_settings(400)
    tables = [np.zeros((s.grid.n_cells, s.n_pois, 9), np.float32) for _ in range(2)]
    for values in tables:
        for j, cell in enumerate(s.board(0)):
            learn_goal(values, s, settings, j, int(cell))
    result = fly(s, tables, 'economic', settings)
    visits = {v['poi']: v['uav'] for v in result['visits']}
    assert result['gc'] == 100.0 and result['market_breaches'] == []
    assert result['paths'][0][1] == [1, 0]           # UAV 0 set off for POI 0 ...
    assert visits[0] == 1                            # ... and sold it once it moved


def test_radio_groups_hold_only_uavs_that_all_hear_each_other():
    cells = [(0, 0), (10, 0), (20, 0), (5, 0), (5, 5)]
    assert radio_groups(cells, [True] * 5, 10.0) == [[0, 1, 3, 4], [2]]
    assert radio_groups(cells, [True, False, True, True, True], 10.0) == [[0, 3, 4], [2]]
    assert radio_groups(cells, [True] * 5, 0.5) == [[0], [1], [2], [3], [4]]
    assert radio_groups(cells, [True] * 5, 100.0) == [[0, 1, 2, 3, 4]]


def with_range(settings, comm_range):
    return dataclasses.replace(settings, market=dataclasses.replace(settings.market,
                                                                    comm_range=comm_range))


def test_out_of_everyones_range_a_uav_keeps_what_it_holds_and_new_pois_go_to_the_nearest(
        dynamic):
    scenario, tables, settings = dynamic
    held = [set() for _ in range(scenario.n_uavs)]     # every POI a UAV ever held

    def watch(network):
        for u, agent in network.agents.items():
            held[u].update(agent.brain.wallet.contracts.values())
    alone = fly(scenario, tables, 'economic', with_range(settings, 0.5), observer=watch)
    assert alone['gc'] == 100.0 and alone['market_breaches'] == []
    assert alone['messages']['trades'] == alone['messages']['swaps'] == 0
    deal = initial_deal(scenario.redundancy, range(scenario.n_uavs), scenario.seed,
                        present=scenario.appear_steps == 0)
    expected = [set(deal[u].values()) for u in range(scenario.n_uavs)]
    for poi in np.flatnonzero(scenario.appear_steps > 0):
        step = scenario.appear_steps[poi]
        cells = np.array([alone['paths'][u][step] for u in range(scenario.n_uavs)], float)
        where = np.array(scenario.grid.cell(int(scenario.board(step)[poi])), float)
        expected[int(np.argmin(np.hypot(*(cells - where).T)))].add(int(poi))
    assert held == expected
    unlimited = fly(scenario, tables, 'economic', settings)
    assert unlimited['messages']['trades'] > 0 and unlimited != alone


@pytest.fixture(scope='module')
def live_case_study(tmp_path_factory):
    scenario = load_scenario(CONFIG / 'case_study_dynamic.yaml')
    tables, _ = train_tables(scenario, Settings(), 'economic', tmp_path_factory.mktemp('live'),
                             progress=False)
    return scenario, [t.values for t in tables]


def test_the_live_case_study_completes_within_a_radio_range_of_15(live_case_study):
    scenario, values = live_case_study
    settings = Settings()
    result = fly(scenario, values, 'economic', with_range(settings, 15.0))
    assert result['gc'] == 100.0 and result['market_breaches'] == []
    assert result['collisions'] == 0 and result['nfz_violations'] == 0
    assert result != fly(scenario, values, 'economic', settings)


def test_a_uav_lost_while_the_swarm_is_split_is_replaced_once_it_is_one_group(
        live_case_study):
    """UAV 1 dies at step 20, when the swarm is split at 15 cells: no UAV can know which
    contracts went with it until every live UAV is in one group again; then a roll call
    re-places them, and the mission completes."""
    from replanner_msgs_py.faults import parse_kill
    scenario, values = live_case_study
    settings = with_range(Settings(), 15.0)
    result = fly(scenario, values, 'economic', settings, kills=[parse_kill('1@20')])
    assert len(result['paths'][1]) == 21
    assert result['gc'] == 100.0 and result['market_breaches'] == []
    waiting = sorted({int(entry.split(':')[0].split()[1]) for entry in
                      result['unheld_while_split']})
    assert waiting and waiting[0] == 21
    # Once one group, never again unheld: the steps waited are one run.
    assert waiting == list(range(21, waiting[-1] + 1))


def test_a_swarm_split_for_good_regroups_to_replace_a_lost_uavs_contracts(live_case_study):
    """At 5 cells the survivors of a loss at step 40 would finish their tours apart, and
    the lost UAV's six POIs would wait for ever: with nothing left to fly to, they head
    for the lowest live UAV until the swarm is one group, whose roll call re-places them."""
    from replanner_msgs_py.faults import parse_kill
    scenario, values = live_case_study
    result = fly(scenario, values, 'economic', with_range(Settings(), 5.0),
                 kills=[parse_kill('1@40')])
    assert result['gc'] == 100.0 and result['market_breaches'] == []
    assert result['unheld_while_split'] and result['unserved'] == []


@pytest.mark.parametrize('change, field', [
    ({'pois': ((2, 0),)}, 'tick.pois'),                    # not one per POI
    ({'pois': ((2, 0), (9, 0))}, 'tick.pois'),             # off the grid
    ({'pois': ((2, 0), (5,))}, 'tick.pois'),               # not a cell
    ({'board': 4}, 'tick.board'),                          # a change not yet made
])
def test_a_tick_whose_pois_make_no_sense_is_dropped_and_changes_nothing(change, field):
    """Payloads the schema accepts (the right types) that the agent's own checks refuse:
    nothing of them reaches what the UAV knows."""
    from replanner_msgs_py.messages import Envelope
    from replanner_uav.agent import UavAgent
    s = corridor(poi_appear=[0, 2])
    settings = small_settings()
    values = np.zeros((s.grid.n_cells, s.n_pois, 9), np.float32)
    agent = UavAgent(0, s, values, 'economic', settings, 0)
    tick = Referee(s, settings.reward, settings.learning.gamma, 'economic').tick()
    agent.receive(Envelope(1, 1, tick), 0.0)
    known = agent.brain.poi_cells.copy()
    agent.receive(Envelope(1, 2, dataclasses.replace(tick, step=1, **change)), 0.0)
    assert agent.dropped[f'bad {field}'] == 1
    assert agent.tick.step == 0 and (agent.brain.poi_cells == known).all()


@pytest.mark.parametrize('comm_range', [0.0, 6.0])
def test_a_live_mission_under_loss_duplication_reordering_and_a_kill_keeps_the_market(
        dynamic, comm_range):
    """The invariants of the market checked after every delivery (one holder per
    contract, money conserved, one trade per UAV and round), POIs appearing and moving
    while messages are lost, duplicated and reordered and a UAV dies mid-mission; with and
    without a radio range."""
    from replanner_msgs_py.faults import FaultModel, parse_kill
    from replanner_uav.invariants import check_network
    scenario, tables, settings = dynamic
    settings = with_range(settings, comm_range)
    faults = FaultModel(loss=0.2, duplicate=0.1, reorder=0.2)
    late = min(scenario.change_steps)
    for seed in (1, 2):
        result = fly(scenario, tables, 'economic', settings, faults=faults, fault_seed=seed,
                     kills=[parse_kill(f'2@{late}+{seed * 7}')], observer=check_network)
        assert result['gc'] == 100.0 and result['market_breaches'] == [], seed
        assert len(result['paths'][2]) <= late + 1
        assert result['faults']['injected']['lost'] > 0


def test_no_uav_holds_a_contract_of_a_poi_before_it_appears(dynamic):
    scenario, tables, settings = dynamic
    early = []                          # (step, POI) of every contract held, as it is held

    def watch(network):
        for agent in network.agents.values():
            early.extend((network.step, poi) for poi in agent.brain.wallet.contracts.values()
                         if network.step < scenario.appear_steps[poi])
            if agent.market is not None:
                early.extend((network.step, poi) for poi in agent.market.trust.values()
                             if network.step < scenario.appear_steps[poi])
    result = fly(scenario, tables, 'economic', settings, observer=watch)
    assert result['gc'] == 100.0 and early == []
