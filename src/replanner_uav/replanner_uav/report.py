"""From an evaluation's cells to its figures, CSVs and markdown report.

Statistics are over seeds (one map, one training and one mission per seed): the mean and
a 95% percentile-bootstrap interval of the mean (10,000 resamples, fixed seed). Paired
comparisons (economic against qlearning, a planner against the reference) resample the
seeds together. The TTR of a mission that did not complete counts as the step limit.
"""
from __future__ import annotations

import csv
import os
import platform
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from replanner_world.fields import atomic_write
from replanner_world.plot import draw_result, figure, save_figure

from .baselines import BASELINES
from .evaluate import CASE_STUDY, LEARNED, PAPER_VALUATION, Cell, Plan

RESAMPLES = 10_000
REFERENCE_TTR, REFERENCE_DT = 'ortools-makespan', 'ortools-distance'
TARGET_RATIO = 1.15
"""The target: economic's median TTR within 15% of the reference makespan."""
COLOURS = {'qlearning': 'tab:blue', 'economic': 'tab:red', 'greedy': 'tab:gray',
           'ssi-minisum': 'tab:olive', 'ssi-minimax': 'tab:green',
           'ortools-makespan': 'black', 'ortools-distance': 'tab:purple',
           PAPER_VALUATION: 'tab:orange'}


def bootstrap(values, seed: int = 0) -> tuple[float, float, float]:
    """Mean and 95% bootstrap interval of the mean of ``values`` (rows: seeds)."""
    values = np.asarray(values, dtype=float)
    mean = values.mean(axis=0)
    if len(values) < 2:
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(values), size=(RESAMPLES, len(values)))
    means = values[picks].mean(axis=1)
    return mean, np.percentile(means, 2.5, axis=0), np.percentile(means, 97.5, axis=0)


def ttr(flight: dict) -> int:
    return flight['ttr'] if flight['ttr'] is not None else flight['max_steps']


def gc_curve(flight: dict) -> np.ndarray:
    """GC % at every step 0..max_steps."""
    steps = np.arange(flight['max_steps'] + 1)
    visits = np.sort(flight['visit_steps'])
    return 100.0 * np.searchsorted(visits, steps, side='right') / flight['total_visits']


class Records:
    """The cells' records, looked up by what a sweep asks for."""

    def __init__(self, plan: Plan, records: dict[Cell, dict]):
        self.plan = plan
        self.by_key = {cell.key: record for cell, record in records.items()}

    def record(self, planner, uavs, pois, seed, episodes=0, iterations=1, variant='',
               keep_paths=False) -> dict:
        cell = Cell(planner, uavs, pois, seed, 0 if planner in BASELINES else episodes,
                    iterations, variant, keep_paths)
        return self.by_key[cell.key]

    def flights(self, planner, uavs, pois, episodes=0, variant='') -> list[dict]:
        """One flight per seed."""
        return [self.record(planner, uavs, pois, s, episodes, variant=variant)['flights'][0]
                for s in self.plan.seeds]


@dataclass
class Stat:
    mean: float
    lo: float
    hi: float
    n: int

    @classmethod
    def of(cls, values) -> 'Stat':
        mean, lo, hi = bootstrap(values)
        return cls(float(mean), float(lo), float(hi), len(values))

    def text(self, digits: int = 1) -> str:
        return f'{self.mean:.{digits}f} [{self.lo:.{digits}f}, {self.hi:.{digits}f}]'


def write_csv(path, header, rows) -> None:
    def dump(tmp):
        with open(tmp, 'w', newline='') as handle:
            writer = csv.writer(handle)
            writer.writerow(header)
            writer.writerows(rows)
    atomic_write(path, dump)


def _r(value, digits=3):
    return None if value is None else round(float(value), digits)


# -- 1. time to completion against swarm size --------------------------------------------

def sweep(recs: Records, maps, metric, extra) -> tuple[list, dict]:
    """For every (episodes, uavs, pois) of ``maps`` and every planner: the statistic of
    ``metric`` over the seeds, and its CSV row (with ``extra`` of the flights)."""
    rows, stats = [], {}
    for episodes, uavs, pois in maps:
        for planner in LEARNED + BASELINES:
            flights = recs.flights(planner, uavs, pois, episodes)
            st = Stat.of([metric(f) for f in flights])
            stats[episodes, uavs, pois, planner] = st
            rows.append([episodes if planner in LEARNED else '', uavs, pois, planner, st.n,
                         extra(flights), _r(st.mean), _r(st.lo), _r(st.hi)])
    return rows, stats


def time_figure(recs: Records, out: Path) -> dict:
    plan = recs.plan
    rows, found = sweep(recs, [(e, u, plan.time_pois) for e in plan.time_episodes
                               for u in plan.swarm_sizes],
                        ttr, lambda flights: sum(f['ttr'] is not None for f in flights))
    stats = {(e, u, planner): st for (e, u, _, planner), st in found.items()}
    write_csv(out / 'time.csv', ['episodes', 'uavs', 'pois', 'planner', 'seeds', 'completed',
                                 'ttr_mean', 'ttr_ci_low', 'ttr_ci_high'], rows)
    line_panels(out / 'time.png', plan.time_episodes, plan.swarm_sizes,
                LEARNED + ('greedy', REFERENCE_TTR), lambda e, u, planner: stats[e, u, planner],
                lambda e: f'after {e} episodes', 'UAVs', 'TTR (steps, step limit if incomplete)')
    return stats


def line_panels(path, panels, xs, planners, stat, title, xlabel, ylabel) -> None:
    """One panel per value of ``panels``: a line with CI bars per planner over ``xs``
    (``stat(panel, x, planner)``); baselines dashed."""
    fig, axes = figure(1, len(panels), (4.2, 3.6))
    x = np.array(xs)
    for ax, panel in zip(axes[0], panels):
        for planner in planners:
            _line(ax, x, [stat(panel, v, planner) for v in xs], planner,
                  dashed=planner not in LEARNED)
        ax.set(title=title(panel), xlabel=xlabel, xticks=x, ylabel=ylabel)
    axes[0][0].legend(fontsize=7)
    save_figure(fig, path)


def _line(ax, x, stats, planner, dashed=False):
    mean = np.array([s.mean for s in stats])
    err = np.array([[s.mean - s.lo for s in stats], [s.hi - s.mean for s in stats]])
    ax.errorbar(x, mean, yerr=err, capsize=3, marker='o', ms=4, lw=1.4,
                ls='--' if dashed else '-', color=COLOURS[planner], label=planner)


# -- 2. completion against steps ---------------------------------------------------------

def completion_figure(recs: Records, out: Path) -> dict:
    plan = recs.plan
    rows, finals = [], {}
    fig, axes = figure(len(plan.swarm_sizes), len(plan.poi_counts), (3.6, 2.9))
    for i, uavs in enumerate(plan.swarm_sizes):
        for j, pois in enumerate(plan.poi_counts):
            ax = axes[i][j]
            for planner in LEARNED + (REFERENCE_TTR,):
                flights = recs.flights(planner, uavs, pois, plan.completion_episodes)
                curves = np.array([gc_curve(f) for f in flights])
                mean, lo, hi = bootstrap(curves)
                steps = np.arange(curves.shape[1])
                finals[uavs, pois, planner] = Stat(float(mean[-1]), float(lo[-1]),
                                                   float(hi[-1]), len(flights))
                rows += [[plan.completion_episodes if planner in LEARNED else '', uavs, pois,
                          planner, int(t), _r(m, 2), _r(a, 2), _r(b, 2)]
                         for t, m, a, b in zip(steps, mean, lo, hi)]
                ax.plot(steps, mean, color=COLOURS[planner], lw=1.4, label=planner,
                        ls='--' if planner not in LEARNED else '-')
                ax.fill_between(steps, lo, hi, color=COLOURS[planner], alpha=0.2, lw=0)
            ax.set(title=f'{uavs} UAVs, {pois} POIs', ylim=(0, 102), xlabel='step',
                   ylabel='GC %')
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f'Goal completion after {plan.completion_episodes} training episodes')
    save_figure(fig, out / 'completion.png')
    write_csv(out / 'completion.csv', ['episodes', 'uavs', 'pois', 'planner', 'step',
                                       'gc_mean', 'gc_ci_low', 'gc_ci_high'], rows)
    return finals


# -- 3. distance against POIs ------------------------------------------------------------

def distance_figure(recs: Records, out: Path) -> dict:
    plan = recs.plan
    rows, found = sweep(recs, [(plan.distance_episodes, u, p) for u in plan.swarm_sizes
                               for p in plan.poi_counts],
                        lambda f: f['dt'],
                        lambda flights: _r(np.mean([f['gc'] for f in flights]), 2))
    stats = {(u, p, planner): st for (_, u, p, planner), st in found.items()}
    write_csv(out / 'distance.csv', ['episodes', 'uavs', 'pois', 'planner', 'seeds', 'gc_mean',
                                     'dt_mean', 'dt_ci_low', 'dt_ci_high'], rows)
    line_panels(out / 'distance.png', plan.swarm_sizes, plan.poi_counts,
                LEARNED + ('greedy', REFERENCE_DT), lambda u, p, planner: stats[u, p, planner],
                lambda u: f'{u} UAVs, after {plan.distance_episodes} episodes', 'POIs',
                'DT (total distance flown)')
    return stats


# -- 4. EAR over training iterations -----------------------------------------------------

def reward_figure(recs: Records, out: Path) -> dict:
    plan = recs.plan
    per_bin = plan.iteration_episodes / plan.reward_bins
    rows, curves, missions = [], {}, {}
    fig, axes = figure(1, 1, (7.5, 3.8))
    ax = axes[0][0]
    for planner in LEARNED:
        records = [recs.record(planner, plan.reward_uavs, plan.reward_pois, s,
                               plan.iteration_episodes, plan.iterations) for s in plan.seeds]
        curve = np.array([[np.nan if v is None else v for v in r['curve']] for r in records])
        curve = curve[:, ~np.isnan(curve).any(axis=0)] if np.isnan(curve).any() else curve
        mean, lo, hi = bootstrap(curve)
        episodes = per_bin * (np.arange(curve.shape[1]) + 1)
        curves[planner] = (episodes, mean, lo, hi)
        rows += [[planner, int(e), _r(m), _r(a), _r(b), len(records)]
                 for e, m, a, b in zip(episodes, mean, lo, hi)]
        missions[planner] = [Stat.of([r['flights'][i]['ear'] for r in records])
                             for i in range(plan.iterations)]
        ax.plot(episodes, mean, color=COLOURS[planner], lw=1.4, label=planner)
        ax.fill_between(episodes, lo, hi, color=COLOURS[planner], alpha=0.2, lw=0)
    for k in range(1, plan.iterations):
        ax.axvline(k * plan.iteration_episodes, color='grey', lw=0.8, ls=':')
    ax.set(xlabel='training episode', ylabel='EAR (mean reward per UAV-step)',
           title=f'{plan.reward_uavs} UAVs, {plan.reward_pois} POIs, {plan.iterations} '
                 f'iterations of {plan.iteration_episodes:,} episodes (same tables)')
    ax.legend(fontsize=8)
    save_figure(fig, out / 'reward.png')
    write_csv(out / 'reward.csv', ['planner', 'episode', 'ear_mean', 'ear_ci_low',
                                   'ear_ci_high', 'seeds'], rows)
    return {'curves': curves, 'missions': missions}


# -- 5. the case study -------------------------------------------------------------------

def case_study_figure(recs: Records, out: Path) -> list[dict]:
    plan = recs.plan
    case = (CASE_STUDY.uav_count, CASE_STUDY.poi_count, CASE_STUDY.seed)
    results = [(planner, episodes, recs.record(planner, *case, episodes, keep_paths=True)
                ['flights'][0]['result']) for planner, episodes in plan.case_episodes]
    fig, axes = figure(1, len(results), (5.0, 5.6))
    for ax, (planner, episodes, result) in zip(axes[0], results):
        draw_result(ax, result, f'{planner}, {episodes:,} episodes')
    save_figure(fig, out / 'case_study.png')
    rows = []
    for planner, episodes, result in results + [
            (b, '', recs.record(b, *case, keep_paths=True)['flights'][0]['result'])
            for b in BASELINES]:
        rows.append([planner, episodes, result['gc'], result['ttr'], result['dt'],
                     result['ear'], result['collisions'], result['nfz_violations']])
    write_csv(out / 'case_study.csv', ['planner', 'episodes', 'gc', 'ttr', 'dt', 'ear',
                                       'collisions', 'nfz_violations'], rows)
    return [dict(zip(['planner', 'episodes', 'gc', 'ttr', 'dt', 'ear'], r)) for r in rows]


# -- baselines and the ratios to the reference -------------------------------------------

def ratio_rows(recs: Records) -> list[dict]:
    """Per swarm size (time_pois POIs, trained tables): every planner's TTR and DT, and
    their per-seed ratios to the reference's makespan and total distance."""
    plan = recs.plan
    out = []
    for uavs in plan.swarm_sizes:
        ref_ttr = np.array([ttr(f) for f in recs.flights(REFERENCE_TTR, uavs, plan.time_pois)])
        ref_dt = np.array([f['dt'] for f in recs.flights(REFERENCE_DT, uavs, plan.time_pois)])
        entries = [(p, plan.trained_episodes, '') for p in LEARNED]
        if (uavs, plan.time_pois) == (plan.reward_uavs, plan.reward_pois):
            entries.append(('economic', plan.trained_episodes, PAPER_VALUATION))
        entries += [(b, 0, '') for b in BASELINES]
        for planner, episodes, variant in entries:
            flights = recs.flights(planner, uavs, plan.time_pois, episodes, variant)
            t = np.array([ttr(f) for f in flights], dtype=float)
            d = np.array([f['dt'] for f in flights])
            allocation = [f['allocation_makespan'] for f in flights
                          if 'allocation_makespan' in f]
            out.append({'uavs': uavs, 'pois': plan.time_pois,
                        'planner': planner + (f' ({variant})' if variant else ''),
                        'episodes': episodes or '', 'seeds': len(flights),
                        'completed': sum(f['ttr'] is not None for f in flights),
                        'ttr': Stat.of(t), 'dt': Stat.of(d),
                        'ttr_ratio_median': float(np.median(t / ref_ttr)),
                        'ttr_ratio': Stat.of(t / ref_ttr),
                        'dt_ratio_median': float(np.median(d / ref_dt)),
                        'dt_ratio': Stat.of(d / ref_dt),
                        'allocation_ratio_median': float(np.median(np.array(allocation)
                                                                   / ref_ttr))
                        if len(allocation) == len(flights) else None,
                        'collisions': int(sum(f['collisions'] for f in flights)),
                        'breaches': int(sum(f['breaches'] for f in flights))})
    return out


def write_ratio_csv(rows: list[dict], out: Path) -> None:
    write_csv(out / 'baselines.csv',
              ['uavs', 'pois', 'planner', 'episodes', 'seeds', 'completed', 'ttr_mean',
               'ttr_ci_low', 'ttr_ci_high', 'dt_mean', 'dt_ci_low', 'dt_ci_high',
               'ttr_ratio_median', 'ttr_ratio_mean', 'dt_ratio_median', 'dt_ratio_mean',
               'allocation_ratio_median', 'collisions', 'market_breaches'],
              [[r['uavs'], r['pois'], r['planner'], r['episodes'], r['seeds'], r['completed'],
                _r(r['ttr'].mean), _r(r['ttr'].lo), _r(r['ttr'].hi), _r(r['dt'].mean),
                _r(r['dt'].lo), _r(r['dt'].hi), _r(r['ttr_ratio_median']),
                _r(r['ttr_ratio'].mean), _r(r['dt_ratio_median']), _r(r['dt_ratio'].mean),
                _r(r['allocation_ratio_median']), r['collisions'], r['breaches']]
               for r in rows])


# -- the claims --------------------------------------------------------------------------

def paired_reduction(recs: Records, metric, uavs, pois, episodes) -> Stat:
    """Per-seed percentage by which economic is below qlearning on ``metric``."""
    q = np.array([metric(f) for f in recs.flights('qlearning', uavs, pois, episodes)], float)
    e = np.array([metric(f) for f in recs.flights('economic', uavs, pois, episodes)], float)
    return Stat.of(100.0 * (1.0 - e / q))


def verdict(stat: Stat, claim: float) -> str:
    if stat.lo > 0:
        return 'holds' if stat.mean >= claim else 'same direction, smaller than claimed'
    if stat.hi < 0:
        return 'does not hold (the opposite)'
    return 'not supported (no significant difference)'


def headline(recs: Records, reward: dict, case: list[dict], ratios: list[dict]) -> list[list]:
    plan = recs.plan
    rows = []
    distance = {(u, p): paired_reduction(recs, lambda f: f['dt'], u, p, plan.distance_episodes)
                for u in plan.swarm_sizes for p in plan.poi_counts}
    best = max(distance, key=lambda k: distance[k].mean)
    three = [distance[k] for k in distance if k[0] == min(plan.swarm_sizes)]
    rows.append(['Distance: up to 33% less DT than Q-learning (3 UAVs)',
                 f'up to {distance[best].text()}% less ({best[0]} UAVs, {best[1]} POIs); '
                 f'with {min(plan.swarm_sizes)} UAVs '
                 + ', '.join(f'{s.mean:.0f}%' for s in three)
                 + f' (after {plan.distance_episodes} episodes)',
                 verdict(distance[best], 33.0)])
    times = {(e, u): paired_reduction(recs, ttr, u, plan.time_pois, e)
             for e in plan.time_episodes for u in plan.swarm_sizes}
    summary = '; '.join(f'{u} UAVs @{e}: {s.mean:.0f}%' for (e, u), s in times.items())
    worst = min(times.values(), key=lambda s: s.lo)
    rows.append(['Time: 18% less TTR than Q-learning, at every stage of training and swarm '
                 'size', summary, verdict(worst, 18.0) + ' (weakest cell)'])
    first = {p: reward['missions'][p][0] for p in LEARNED}
    curve_end = {p: reward['curves'][p][1][plan.reward_bins - 1] for p in LEARNED}
    if curve_end['qlearning'] > 0:
        more = 100.0 * (curve_end['economic'] / curve_end['qlearning'] - 1.0)
        text = f'{more:.0f}% more EAR at the end of iteration 1 (training curve)'
        claim = 'holds' if more >= 200 else ('same direction, smaller than claimed'
                                             if more > 0 else 'does not hold')
    else:
        text, claim = 'Q-learning EAR not positive', 'undefined'
    text += (f"; mission EAR after iteration 1: economic {first['economic'].text()}, "
             f"qlearning {first['qlearning'].text()}")
    rows.append([f'Reward: 200% more EAR after 1 iteration ({plan.reward_uavs} UAVs)', text,
                 claim])
    by = {(c['planner'], c['episodes']): c for c in case}
    eco, q1, q3 = (by[k] for k in plan.case_episodes)
    rows.append(['Case study: economic completes at 25k episodes; Q-learning does not at 25k, '
                 'does at 75k',
                 f"GC economic {eco['gc']:.0f}%, qlearning {q1['gc']:.0f}% / {q3['gc']:.0f}%; "
                 f"TTR {eco['ttr']} / {q1['ttr']} / {q3['ttr']}",
                 'holds' if eco['gc'] == 100 and q1['gc'] < 100 and q3['gc'] == 100 else
                 'does not hold as stated'])
    target = next(r for r in ratios if r['planner'] == 'economic'
                  and r['uavs'] == plan.reward_uavs)
    rows.append([f'Target (ours): economic median TTR within 15% of the OR-Tools makespan '
                 f'({plan.reward_uavs} UAVs, {plan.time_pois} POIs, '
                 f'{plan.trained_episodes:,} episodes)',
                 f"median ratio {target['ttr_ratio_median']:.2f} "
                 f"(mean {target['ttr_ratio'].text(2)})",
                 'met' if target['ttr_ratio_median'] <= TARGET_RATIO else 'not met'])
    return rows


# -- the report --------------------------------------------------------------------------

def _table(header, rows) -> str:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(str(c) for c in row) + ' |' for row in rows]
    return '\n'.join(lines)


def write_report(plan: Plan, records: dict[Cell, dict], out, command: str,
                 seconds: float | None = None) -> list[list]:
    """Every figure and CSV, and report.md, into ``out``; returns the headline rows."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    recs = Records(plan, records)
    times = time_figure(recs, out)
    finals = completion_figure(recs, out)
    distances = distance_figure(recs, out)
    reward = reward_figure(recs, out)
    case = case_study_figure(recs, out)
    ratios = ratio_rows(recs)
    write_ratio_csv(ratios, out)
    rows = headline(recs, reward, case, ratios)
    text = _markdown(plan, command, seconds, rows, times, finals, distances, reward, case,
                     ratios)
    atomic_write(out / 'report.md', lambda tmp: Path(tmp).write_text(text))
    return rows


def _markdown(plan, command, seconds, rows, times, finals, distances, reward, case,
              ratios) -> str:
    seeds = f'{len(plan.seeds)} seeds ({plan.seeds[0]}-{plan.seeds[-1]})'
    parts = [
        f'# REPlanner evaluation ({plan.name})',
        '',
        f'Generated by `{command}`' + (f' ({seconds / 60:.0f} min of CPU over all cells)'
                                       if seconds else '')
        + f' on {platform.machine()} with {_cpus()} cores. Every figure has its CSV beside '
        f'it. Statistics: mean and 95% bootstrap interval over {seeds}; each seed is its own '
        'map, training and mission. A mission that does not complete counts its TTR as the '
        'step limit.',
        '',
        '## The paper\'s claims and what we measure',
        '',
        _table(['claim', 'measured', 'verdict'], rows),
        '',
        '## Planners against the OR-Tools reference',
        '',
        f'{plan.time_pois} POIs, learned planners after {plan.trained_episodes:,} episodes; '
        'ratios per seed to OR-Tools minimizing the makespan (TTR) and the total distance '
        f'(DT), median and mean [95% CI]. `{PAPER_VALUATION}`: the economic planner valuing '
        'contracts by the reward alone (no market prices of time). *Allocation*: the '
        'makespan of the tours the market settles on at step 0 if flown by shortest paths, '
        'over the reference: how much of the gap is the allocation rather than the routes '
        'the tables fly or what later trades change.',
        '',
        _table(['UAVs', 'planner', 'done', 'TTR', 'TTR / ref (median)', 'TTR / ref',
                'allocation / ref (median)', 'DT', 'DT / ref (median)', 'collisions'],
               [[r['uavs'], r['planner'], f"{r['completed']}/{r['seeds']}", r['ttr'].text(),
                 f"{r['ttr_ratio_median']:.2f}", r['ttr_ratio'].text(2),
                 '' if r['allocation_ratio_median'] is None
                 else f"{r['allocation_ratio_median']:.2f}",
                 r['dt'].text(), f"{r['dt_ratio_median']:.2f}", r['collisions']]
                for r in ratios]),
        '',
        '## 1. Time to completion against swarm size',
        '',
        '![time](time.png)',
        '',
        _table(['episodes', 'UAVs', 'qlearning TTR', 'economic TTR'],
               [[e, u, times[e, u, 'qlearning'].text(), times[e, u, 'economic'].text()]
                for e in plan.time_episodes for u in plan.swarm_sizes]),
        '',
        f'## 2. Goal completion against steps ({plan.completion_episodes} episodes)',
        '',
        '![completion](completion.png)',
        '',
        _table(['UAVs', 'POIs', 'qlearning final GC %', 'economic final GC %',
                'reference GC %'],
               [[u, p, finals[u, p, 'qlearning'].text(), finals[u, p, 'economic'].text(),
                 finals[u, p, REFERENCE_TTR].text()]
                for u in plan.swarm_sizes for p in plan.poi_counts]),
        '',
        f'## 3. Distance against POIs ({plan.distance_episodes} episodes)',
        '',
        '![distance](distance.png)',
        '',
        _table(['UAVs', 'POIs', 'qlearning DT', 'economic DT', 'OR-Tools distance DT'],
               [[u, p, distances[u, p, 'qlearning'].text(), distances[u, p, 'economic'].text(),
                 distances[u, p, REFERENCE_DT].text()]
                for u in plan.swarm_sizes for p in plan.poi_counts]),
        '',
        '## 4. Reward over training iterations',
        '',
        '![reward](reward.png)',
        '',
        'The curve averages the episodes that start where the mission does (exploring-start '
        'episodes begin elsewhere). Mission EAR after each iteration:',
        '',
        _table(['iteration'] + list(LEARNED),
               [[i + 1] + [reward['missions'][p][i].text(2) for p in LEARNED]
                for i in range(plan.iterations)]),
        '',
        '## 5. The case study',
        '',
        '![case study](case_study.png)',
        '',
        _table(['planner', 'episodes', 'GC %', 'TTR', 'DT', 'EAR'],
               [[c['planner'], c['episodes'], c['gc'], c['ttr'], c['dt'], c['ear']]
                for c in case]),
        '',
        '## How these were made',
        '',
        '- Maps: 40x40, 10% NFZ in blocks, the given UAVs and POIs, 200 steps; seed s makes '
        'the map, seeds the training and deals the contracts. The case study is the '
        'preset `config/case_study.yaml` (seed 7).',
        '- Learned planners train fresh tables for the stated episodes (batches of parallel '
        'episodes, exploring starts in half of them) and fly one mission with them; the '
        'reward curve continues the same tables over the iterations. Baselines fly '
        'the same maps with exact shortest paths and no learning; OR-Tools stops after '
        f'{plan.reference_solutions} improving solutions, so it is reproducible.',
        '- All planners fly under the same rules and safety filter: the collision column '
        'counts what the world measured.',
        '- `economic` values contracts with the market prices of `config/replanner.yaml` '
        '(`market.latency_price`, `market.makespan_price` and `market.rebalance_price`, '
        'chosen on other seeds, never on these); `economic (paper-valuation)` sets all '
        'three to 0 (no pricing of time, no rebalancing stage).',
        '',
    ]
    return '\n'.join(parts)


def _cpus() -> int:
    return os.cpu_count() or 1
