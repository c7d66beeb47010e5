"""``replanner evaluate --quick``: its outputs exist, agree with each other and with the
cells they come from, and a rerun resumes from the cache."""
import csv
import json
from pathlib import Path

import numpy as np
import pytest

from replanner_uav.cli import main
from replanner_uav.config import Settings
from replanner_uav.evaluate import CASE_STUDY, QUICK, Cell, cells, run_cell
from replanner_uav.report import REFERENCE_TTR, bootstrap, gc_curve, ttr, verdict, Stat
from replanner_world.metrics import replay
from replanner_world.scenario import generate, load_scenario

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ['time', 'completion', 'distance', 'reward', 'case_study']


@pytest.fixture(scope='module')
def quick(tmp_path_factory):
    root = tmp_path_factory.mktemp('evaluate')
    out, cache = root / 'report', root / 'cache'
    assert main(['evaluate', '--quick', '--out', str(out), '--cache', str(cache),
                 '--jobs', '2']) == 0
    records = {}
    for path in (cache / QUICK.name).glob('*.json'):
        record = json.loads(path.read_text())
        records[Cell(**record['cell'])] = record
    return out, cache, records


def rows(path):
    with open(path, newline='') as handle:
        return list(csv.DictReader(handle))


def flights(records, planner, uavs, pois, episodes=0):
    episodes = 0 if planner.startswith(('greedy', 'ssi', 'ortools')) else episodes
    return [records[Cell(planner, uavs, pois, s, episodes)]['flights'][0] for s in QUICK.seeds]


def test_every_figure_and_table_is_written(quick):
    out, _, records = quick
    for name in FIGURES:
        assert (out / f'{name}.png').stat().st_size > 10_000
        assert rows(out / f'{name}.csv')
    assert rows(out / 'baselines.csv')
    report = (out / 'report.md').read_text()
    assert all(f'({name}.png)' in report for name in FIGURES)
    assert '`replanner evaluate --quick' in report
    assert set(records) == set(cells(QUICK))


def test_the_csvs_are_the_means_of_the_cells(quick):
    out, _, records = quick
    for row in rows(out / 'time.csv'):
        got = flights(records, row['planner'], int(row['uavs']), int(row['pois']),
                      int(row['episodes'] or 0))
        assert float(row['ttr_mean']) == pytest.approx(np.mean([ttr(f) for f in got]))
        assert int(row['completed']) == sum(f['ttr'] is not None for f in got)
        assert float(row['ttr_ci_low']) <= float(row['ttr_mean']) <= float(row['ttr_ci_high'])
    for row in rows(out / 'distance.csv'):
        got = flights(records, row['planner'], int(row['uavs']), int(row['pois']),
                      int(row['episodes'] or 0))
        assert float(row['dt_mean']) == pytest.approx(np.mean([f['dt'] for f in got]), abs=1e-3)
    final = {}
    for row in rows(out / 'completion.csv'):
        final[row['planner'], row['uavs'], row['pois']] = row
    for (planner, uavs, pois), row in final.items():
        got = flights(records, planner, int(uavs), int(pois), QUICK.completion_episodes)
        assert int(row['step']) == got[0]['max_steps']
        assert float(row['gc_mean']) == pytest.approx(np.mean([f['gc'] for f in got]), abs=0.01)


def test_baselines_and_ratios_agree_with_the_other_tables(quick):
    out, _, records = quick
    distance = {(r['uavs'], r['pois'], r['planner']): r for r in rows(out / 'distance.csv')}
    for row in rows(out / 'baselines.csv'):
        if row['planner'] == REFERENCE_TTR:
            assert float(row['ttr_ratio_median']) == 1.0
        if row['planner'] in ('greedy', 'ortools-distance'):  # the same cells in both
            assert row['dt_mean'] == distance[row['uavs'], row['pois'], row['planner']]['dt_mean']
        assert int(row['collisions']) == 0 and int(row['market_breaches']) == 0
    economic = next(r for r in rows(out / 'baselines.csv')
                    if r['planner'] == 'economic' and r['uavs'] == '3')
    got = np.array([ttr(f) for f in flights(records, 'economic', 3, 20, QUICK.trained_episodes)])
    ref = np.array([ttr(f) for f in flights(records, REFERENCE_TTR, 3, 20)])
    assert float(economic['ttr_ratio_median']) == pytest.approx(np.median(got / ref), abs=1e-3)
    allocation = np.array([f['allocation_makespan'] for f in
                           flights(records, 'economic', 3, 20, QUICK.trained_episodes)])
    assert float(economic['allocation_ratio_median']) == \
        pytest.approx(np.median(allocation / ref), abs=1e-3)
    assert all(r['allocation_ratio_median'] == '' for r in rows(out / 'baselines.csv')
               if not r['planner'].startswith('economic'))
    assert f"median ratio {float(economic['ttr_ratio_median']):.2f}" in \
        (out / 'report.md').read_text()


def test_the_case_study_results_replay(quick):
    out, _, records = quick
    for row in rows(out / 'case_study.csv'):
        episodes = int(row['episodes'] or 0)
        record = records[Cell(row['planner'], 3, 20, CASE_STUDY.seed, episodes, keep_paths=True)]
        result = record['flights'][0]['result']
        again = replay(result)
        assert again['dt'] == result['dt'] and again['ttr'] == result['ttr']
        assert float(row['dt']) == result['dt']


def test_reward_curve_spans_the_iterations(quick):
    out, _, records = quick
    curve = [r for r in rows(out / 'reward.csv') if r['planner'] == 'economic']
    assert int(curve[-1]['episode']) == QUICK.iteration_episodes * QUICK.iterations
    record = records[Cell('economic', 3, 20, QUICK.seeds[0], QUICK.iteration_episodes,
                          QUICK.iterations)]
    assert len(record['flights']) == QUICK.iterations


def test_a_rerun_resumes_from_the_cache_and_redoes_a_damaged_cell(quick, capsys):
    out, cache, records = quick
    before = {name: (out / f'{name}.csv').read_text() for name in FIGURES}
    victim = next((cache / QUICK.name).glob('greedy-*.json'))
    victim.write_text('{"truncated')
    capsys.readouterr()
    assert main(['evaluate', '--quick', '--out', str(out), '--cache', str(cache)]) == 0
    assert '(1 run,' in capsys.readouterr().out
    assert {name: (out / f'{name}.csv').read_text() for name in FIGURES} == before


def test_a_worker_process_gives_what_this_process_gives(quick):
    _, _, records = quick
    for cell in (Cell('economic', 3, 15, QUICK.seeds[1], QUICK.distance_episodes),
                 Cell('ssi-minimax', 6, 20, QUICK.seeds[0])):
        again = run_cell(cell, Settings(), QUICK)
        assert again['flights'] == records[cell]['flights']


def test_bad_flags_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as done:
        main(['evaluate', '--jobs', '0'])
    assert done.value.code == 2
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    market:\n      latency_price: -1\n')
    assert main(['evaluate', '--quick', '--config', str(bad), '--out', str(tmp_path)]) == 2
    assert 'market.latency_price' in capsys.readouterr().err


def test_the_case_study_map_is_the_preset():
    assert generate(CASE_STUDY).digest == load_scenario(ROOT / 'config/case_study.yaml').digest


def test_bootstrap_interval_and_verdicts():
    values = np.array([1.0, 2.0, 3.0, 4.0])
    mean, lo, hi = bootstrap(values)
    assert mean == 2.5 and 1.0 <= lo < mean < hi <= 4.0
    assert bootstrap([5.0]) == (5.0, 5.0, 5.0)
    assert verdict(Stat(40, 30, 50, 10), 33) == 'holds'
    assert verdict(Stat(10, 5, 15, 10), 33).startswith('same direction')
    assert verdict(Stat(-10, -15, -5, 10), 33).startswith('does not hold')
    assert verdict(Stat(1, -5, 5, 10), 33).startswith('not supported')


def test_gc_curve_counts_visits_by_step():
    flight = {'visit_steps': [2, 2, 5], 'total_visits': 4, 'max_steps': 6}
    assert gc_curve(flight).tolist() == [0, 0, 50, 50, 50, 75, 75]
