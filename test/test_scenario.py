"""Scenario generation (deterministic, reachable) and validation of scenario files."""
import json
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from replanner_msgs_py.schema import InputError
from replanner_world.rules import shortest_steps
from replanner_world.scenario import (ScenarioConfig, generate, load_scenario,
                                      scenario_from_json)

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def test_same_seed_same_scenario_other_seed_other_scenario():
    a = generate(ScenarioConfig(seed=11))
    b = generate(ScenarioConfig(seed=11))
    c = generate(ScenarioConfig(seed=12))
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())
    assert a.to_json() != c.to_json()


def test_json_round_trip_is_exact():
    s = generate(ScenarioConfig(seed=5, redundancy=(2,)))
    again = scenario_from_json(json.loads(json.dumps(s.to_json())))
    assert again == s and again.digest == s.digest


@settings(max_examples=25, deadline=None)
@given(width=st.integers(4, 24), length=st.integers(4, 24), uavs=st.integers(1, 4),
       pois=st.integers(1, 8), fraction=st.floats(0.0, 0.35), seed=st.integers(0, 10_000))
def test_generated_scenarios_obey_the_format(width, length, uavs, pois, fraction, seed):
    config = ScenarioConfig(width=width, length=length, uav_count=uavs, poi_count=pois,
                            nfz_fraction=fraction, nfz_block_min=1, nfz_block_max=3, seed=seed)
    try:
        s = generate(config)
    except InputError as error:   # a map too blocked for the UAVs and POIs is refused
        assert error.field == 'scenario.nfz_fraction'
        return
    cells = list(s.uav_starts) + list(s.pois) + list(s.no_fly_zones)
    assert len(cells) == len(set(cells))
    for start in s.start_cells:
        reach = shortest_steps(s.grid, int(start))
        assert (reach[s.poi_cells] >= 0).all()
    assert abs(len(s.no_fly_zones) - fraction * width * length) <= 9 + 0.2 * width * length


def test_presets_are_the_papers_settings():
    case = load_scenario(CONFIG / 'case_study.yaml')
    assert (case.width, case.length, case.n_uavs, case.n_pois, case.max_steps) == \
        (40, 40, 3, 20, 200)
    grid = sorted(p.name for p in (CONFIG / 'evaluation').glob('*.yaml'))
    assert len(grid) == 9
    seen = set()
    for path in (CONFIG / 'evaluation').glob('*.yaml'):
        s = load_scenario(path)
        seen.add((s.n_uavs, s.n_pois))
        assert (s.width, s.length) == (40, 40)
    assert seen == {(u, p) for u in (3, 6, 9) for p in (15, 20, 25)}


@pytest.mark.parametrize('change, field', [
    ({'width': 0}, 'scenario.width'),
    ({'uav_count': 'three'}, 'scenario.uav_count'),
    ({'nfz_fraction': 0.95}, 'scenario.nfz_fraction'),
    ({'redundancy': [4]}, 'scenario.redundancy[0]'),
    ({'redundancy': [1, 1]}, 'scenario.redundancy'),
    ({'colour': 'red'}, 'scenario.colour'),
    ({'seed': 1.5}, 'scenario.seed'),
    ({'appear_count': 5}, 'scenario.appear_count'),
    ({'move_count': 6}, 'scenario.move_count'),
    ({'appear_count': 2, 'change_window': [10, 200]}, 'scenario.change_window'),
    ({'move_count': 1, 'change_window': [0, 9]}, 'scenario.change_window'),
    ({'move_count': 1, 'change_window': [9]}, 'scenario.change_window'),
])
def test_bad_configs_name_the_field(tmp_path, change, field):
    body = {'width': 10, 'length': 10, 'uav_count': 3, 'poi_count': 5, **change}
    path = tmp_path / 'bad.yaml'
    path.write_text(json.dumps({'world': {'ros__parameters': {'scenario': body}}}))
    with pytest.raises(InputError) as caught:
        load_scenario(path)
    assert caught.value.field == field


def test_impossible_scenario_is_refused():
    with pytest.raises(InputError) as caught:
        generate(ScenarioConfig(width=5, length=5, uav_count=3, poi_count=30, nfz_fraction=0.0))
    assert caught.value.field == 'scenario.nfz_fraction'


def _free(data, nth=0):
    """A free cell of the scenario document ``data`` (no start, POI or NFZ)."""
    taken = {tuple(c) for key in ('uav_starts', 'pois', 'no_fly_zones') for c in data[key]}
    free = [[x, y] for x in range(data['width']) for y in range(data['length'])
            if (x, y) not in taken]
    return free[nth]


def _valid():
    return generate(ScenarioConfig(width=8, length=8, uav_count=2, poi_count=3,
                                   nfz_fraction=0.1, nfz_block_min=1, nfz_block_max=2)).to_json()


@pytest.mark.parametrize('mutate, field', [
    (lambda d: d.update(format='other/1'), 'scenario.format'),
    (lambda d: d['pois'].__setitem__(2, d['uav_starts'][0]), 'scenario.pois[2]'),
    (lambda d: d['pois'].__setitem__(0, [99, 0]), 'scenario.pois[0]'),
    (lambda d: d['uav_starts'].__setitem__(0, [1]), 'scenario.uav_starts[0]'),
    (lambda d: d.update(max_steps='many'), 'scenario.max_steps'),
    (lambda d: d.update(poi_appear=[0, 35]), 'scenario.poi_appear'),
    (lambda d: d.update(poi_appear=[0, 0, 999]), 'scenario.poi_appear[2]'),
    (lambda d: d.update(poi_appear=[0, 0, d['max_steps']]), 'scenario.poi_appear[2]'),
    (lambda d: d.update(poi_appear=[3, 4, 5]), 'scenario.poi_appear'),
    (lambda d: d.update(poi_appear=[0, 9, 0], poi_moves=[{'step': 5, 'poi': 1,
                                                          'to': _free(d)}]),
     'scenario.poi_moves[0].step'),
    (lambda d: d.update(poi_moves=[{'step': 5, 'poi': 1, 'to': _free(d)},
                                   {'step': 5, 'poi': 1, 'to': _free(d, 1)}]),
     'scenario.poi_moves[1]'),
    (lambda d: d.update(poi_moves=[{'step': 5, 'poi': 1, 'to': d['pois'][1]}]),
     'scenario.poi_moves[0].to'),
    (lambda d: d.update(poi_moves=[{'step': 0, 'poi': 1, 'to': _free(d)}]),
     'scenario.poi_moves[0].step'),
    (lambda d: d.update(poi_moves=[{'step': 9, 'poi': 1, 'to': _free(d)},
                                   {'step': 5, 'poi': 0, 'to': _free(d, 1)}]),
     'scenario.poi_moves[1].step'),
    (lambda d: d.update(poi_moves=[{'step': 4, 'poi': 3, 'to': _free(d)}]),
     'scenario.poi_moves[0].poi'),
    (lambda d: d.update(poi_moves=[{'step': 4, 'poi': 0, 'to': d['uav_starts'][1]}]),
     'scenario.poi_moves[0].to'),
    (lambda d: d.update(poi_moves=[{'step': 4, 'poi': 0, 'to': d['no_fly_zones'][0]}]),
     'scenario.poi_moves[0].to'),
    (lambda d: d.update(poi_moves=[{'step': 4, 'poi': 0, 'to': d['pois'][1]}]),
     'scenario.poi_moves[0].to'),
    (lambda d: d.update(poi_moves=[{'step': 4, 'poi': 0, 'to': [2, 2, 1]}]),
     'scenario.poi_moves[0].to'),
    (lambda d: d.pop('width'), 'scenario.width'),
])
def test_bad_scenario_json_names_the_field(mutate, field):
    data = _valid()
    mutate(data)
    with pytest.raises(InputError) as caught:
        scenario_from_json(data)
    assert caught.value.field == field


def test_a_reader_ignores_fields_it_does_not_know_with_a_warning(caplog):
    data = _valid()
    data['generator'] = {'tool': 'outside', 'version': 3}
    with caplog.at_level('WARNING', logger='replanner'):
        scenario = scenario_from_json(data)
    assert scenario.to_json() == _valid()
    assert 'generator' in caplog.text and 'ignoring' in caplog.text


def test_a_reader_ignores_fields_it_does_not_know_in_a_move_too(caplog):
    data = _valid()
    data['poi_moves'] = [{'step': 4, 'poi': 0, 'to': _free(data), 'speed': 1}]
    with caplog.at_level('WARNING', logger='replanner'):
        scenario = scenario_from_json(data)
    assert scenario.poi_moves[0].to == tuple(_free(data))
    assert 'poi_moves[0]' in caplog.text and 'speed' in caplog.text


def test_a_config_file_still_refuses_an_unknown_key(tmp_path):
    path = tmp_path / 'scenario.yaml'
    path.write_text('/**:\n  ros__parameters:\n    scenario:\n      widht: 9\n')
    with pytest.raises(InputError) as caught:
        load_scenario(path)
    assert caught.value.field == 'scenario.widht'


def test_unreachable_poi_in_json_is_refused():
    data = {'format': 'replanner.scenario/1', 'name': 'walled', 'seed': 0, 'width': 5,
            'length': 5, 'max_steps': 10, 'uav_starts': [[0, 0]], 'pois': [[4, 4]],
            'no_fly_zones': [[2, y] for y in range(5)]}
    with pytest.raises(InputError) as caught:
        scenario_from_json(data)
    assert caught.value.field == 'scenario.pois[0]'


def test_redundancy_defaults_to_one_each():
    data = _valid()
    del data['redundancy']
    assert scenario_from_json(data).redundancy == (1, 1, 1)
