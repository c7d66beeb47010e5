"""What a radio range costs: live missions flown in-process at several ``market.comm_range``
values against unlimited range, TTR and DT per map and their median ratio; and whether a
swarm split by its range recovers from losing a UAV (``replanner bench range``).

The maps are the live case study (config/case_study_dynamic.yaml: 40x40, 3 UAVs, 20 POIs of
which 4 appear and 3 move between steps 10 and 60) at its own seed and at other seeds, and
the same with 6 UAVs; nothing is tuned on them.
"""
from __future__ import annotations

import dataclasses
import statistics

from replanner_world.plot import figure, save_figure
from replanner_world.scenario import generate, load_scenario_config

from replanner_msgs_py.faults import parse_kill

from .config import Settings
from .mission import fly
from .paths import ROOT
from .store import DEFAULT_CACHE, cached_tables

LIVE_CASE_STUDY = ROOT / 'config' / 'case_study_dynamic.yaml'
RANGES = (5.0, 10.0, 15.0, 20.0, 30.0, 0.0)
"""Radio ranges in cells; 0 is unlimited (the reference)."""
SEEDS = (7, 1, 2, 3, 4)
UAVS = (3, 6)


def maps() -> list:
    base = load_scenario_config(LIVE_CASE_STUDY)
    return [generate(dataclasses.replace(base, seed=seed, uav_count=uavs,
                                         name=f'live-{uavs}uav-s{seed}'))
            for uavs in UAVS for seed in SEEDS]


def fly_ranges(scenario, settings: Settings, cache=DEFAULT_CACHE) -> list[dict]:
    """One record per range: the mission's TTR, DT, GC and trades."""
    values = [t.values for t in cached_tables(scenario, settings, 'economic', cache,
                                              progress=False)]
    out = []
    for comm_range in RANGES:
        market = dataclasses.replace(settings.market, comm_range=comm_range)
        result = fly(scenario, values, 'economic', dataclasses.replace(settings, market=market))
        out.append({'map': scenario.name, 'uavs': scenario.n_uavs, 'range': comm_range,
                    'ttr': result['ttr'], 'dt': result['dt'], 'gc': result['gc'],
                    'trades': result['messages']['trades'] + result['messages']['swaps'],
                    'breaches': len(result['market_breaches'])})
    return out


CASE_STUDY_LOSSES = ((5.0, ('0@5', '0@40', '0@70', '1@5', '1@40', '1@70', '2@5', '2@40',
                            '2@70')),)
OTHER_LOSSES = ((10.0, ('1@30', '2@10+20')), (20.0, ('1@30', '2@10+20')))
"""Radio ranges and the UAVs lost at a step (``U@S[+M]``, as ``replanner fly --kill``): of
the live case study (its own seed), and of the other maps."""


def fly_losses(scenarios, settings: Settings, cache=DEFAULT_CACHE) -> list[dict]:
    """Missions that lose a UAV within a radio range: GC, breaches, unheld steps."""
    out = []
    for scenario in scenarios:
        values = [t.values for t in cached_tables(scenario, settings, 'economic', cache,
                                                  progress=False)]
        losses = CASE_STUDY_LOSSES if scenario.seed == SEEDS[0] else OTHER_LOSSES
        for comm_range, kills in losses:
            market = dataclasses.replace(settings.market, comm_range=comm_range)
            for kill in kills:
                result = fly(scenario, values, 'economic',
                             dataclasses.replace(settings, market=market),
                             kills=[parse_kill(kill)])
                out.append({'map': scenario.name, 'range': comm_range, 'kill': kill,
                            'gc': result['gc'], 'ttr': result['ttr'],
                            'breaches': len(result['market_breaches']),
                            'unheld': len(result['unheld_while_split'])})
    return out


def loss_rows(records: list[dict]) -> list[str]:
    out = ['| map | range (cells) | UAV lost | GC | TTR | breaches | POI-steps unheld while split |',
           '|---|---|---|---|---|---|---|']
    out += [f"| {r['map']} | {r['range']:g} | {r['kill']} | {r['gc']:g} | {r['ttr']} | "
            f"{r['breaches']} | {r['unheld']} |" for r in records]
    complete = sum(r['gc'] == 100.0 and not r['breaches'] for r in records)
    return out + ['', f'{complete} of {len(records)} complete with no breach']


def _time(record: dict, max_steps: int = 200) -> int:
    """TTR, or for a mission left incomplete the whole step limit and one."""
    return record['ttr'] if record['ttr'] is not None else max_steps + 1


def _ratios(records: list[dict], uavs: int, comm_range: float) -> tuple[list, list, list]:
    """The records of one swarm size and range, with each one's TTR and DT over the same
    map's at unlimited range."""
    reference = {r['map']: r for r in records if r['range'] == 0}
    chosen = [r for r in records if r['uavs'] == uavs and r['range'] == comm_range]
    ttr = [_time(r) / _time(reference[r['map']]) for r in chosen]
    dt = [r['dt'] / reference[r['map']]['dt'] for r in chosen]
    return chosen, ttr, dt


def rows(records: list[dict]) -> list[str]:
    """Per range and swarm size: missions complete, median TTR and DT over unlimited."""
    out = ['| UAVs | range (cells) | complete | TTR / unlimited (median, max) | '
           'DT / unlimited (median, max) | trades (median) | breaches |',
           '|---|---|---|---|---|---|---|']
    for uavs in sorted({r['uavs'] for r in records}):
        for comm_range in RANGES:
            chosen, ttr, dt = _ratios(records, uavs, comm_range)
            if not chosen:
                continue
            label = f'{comm_range:g}' if comm_range else 'unlimited'
            out.append(f"| {uavs} | {label} | "
                       f"{sum(r['gc'] == 100.0 for r in chosen)}/{len(chosen)} | "
                       f"{statistics.median(ttr):.2f}, {max(ttr):.2f} | "
                       f"{statistics.median(dt):.2f}, {max(dt):.2f} | "
                       f"{statistics.median(r['trades'] for r in chosen):g} | "
                       f"{sum(r['breaches'] for r in chosen)} |")
    return out


def plot(records: list[dict], path) -> None:
    """Median TTR and DT ratio against range, one line per swarm size."""
    fig, axes = figure(1, 2, (4.5, 3.5))
    limited = [c for c in RANGES if c > 0]
    for uavs in sorted({r['uavs'] for r in records}):
        medians = [[statistics.median(x) for x in _ratios(records, uavs, c)[1:]]
                   for c in limited]
        for ax, which in zip(axes[0], (0, 1)):
            ax.plot(limited, [m[which] for m in medians], 'o-', label=f'{uavs} UAVs')
    for ax, name in zip(axes[0], ('TTR', 'DT')):
        ax.axhline(1.0, color='grey', lw=0.8, ls=':')
        ax.set_xlabel('market.comm_range (cells)')
        ax.set_ylabel(f'{name} / {name} at unlimited range (median)')
        ax.legend(fontsize=8)
    save_figure(fig, path)
