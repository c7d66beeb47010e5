"""``replanner bench allocation``: how good the market's allocations are, per map.

The economic planner (trained tables, the market) flies evaluation-style maps (40x40, 3/6/9
UAVs x 15/20/25 POIs) against ``ssi-minimax`` and ``ortools-makespan`` (both with exact
shortest paths) on the same maps. Each map's completion time is compared with the best
any planner reached there and with a lower bound no allocation can beat (every POI needs
its k-th nearest UAV to fly to it at least), and the tables' routes are compared with
exact shortest paths. Maps come in splits: *tuning* seeds, which the market's defaults
may be chosen on, and *held-out* and *unseen* seeds, which are never looked at while
tuning; the report gives each, and the claims are read on the held-out ones.
"""
from __future__ import annotations

import statistics
from dataclasses import dataclass

import numpy as np

from replanner_world.scenario import Scenario

from .baselines import REFERENCE_SOLUTIONS, ExactPaths, fly_baseline
from .config import Settings
from .evaluate import Cell, map_jobs, scenario_for
from .mission import fly
from .qtable import greedy_legs
from .store import DEFAULT_CACHE, cached_tables

TUNING_SEEDS = (200, 201, 202, 203)
HELD_OUT_SEEDS = (300, 301, 302, 303, 304)
UNSEEN_SEEDS = (400, 401, 402, 403, 404)
"""A second held-out set, first flown with market rules 12 after every choice was made
(the held-out seeds had been reported on for earlier rules)."""
SEEDS = {'tuning': TUNING_SEEDS, 'held-out': HELD_OUT_SEEDS, 'unseen': UNSEEN_SEEDS}
SWARM_SIZES = (3, 6, 9)
POI_COUNTS = (15, 20, 25)
PAPER_SETTING = (3, 20)
COMPARED = ('economic', 'ssi-minimax', 'ortools-makespan')


@dataclass(frozen=True)
class Map:
    split: str
    uavs: int
    pois: int
    seed: int

    def scenario(self) -> Scenario:
        return scenario_for(Cell('economic', self.uavs, self.pois, self.seed))


def maps(splits=('tuning', 'held-out')) -> list[Map]:
    return [Map(split, u, p, s) for split in splits for u in SWARM_SIZES for p in POI_COUNTS
            for s in SEEDS[split]]


def lower_bound(scenario: Scenario, paths: ExactPaths | None = None) -> int:
    """No allocation finishes sooner: POI j needs ``redundancy[j]`` distinct UAVs, so the
    one of them that starts farthest flies at least the k-th smallest start distance."""
    paths = paths or ExactPaths(scenario)
    steps = np.sort(paths.to_poi[:, scenario.start_cells], axis=1)    # (pois, uavs)
    return int(max(steps[j, k - 1] for j, k in enumerate(scenario.redundancy)))


def route_quality(scenario: Scenario, tables, paths: ExactPaths) -> dict:
    """How the tables' greedy routes compare with exact shortest paths, over every leg a
    tour may fly (each UAV's start to each POI, POI to POI): the median of table steps over
    exact steps among the legs a table flies, and the share of legs it cannot fly."""
    exact_lead, exact_legs = paths.legs(scenario.start_cells), paths.legs(scenario.poi_cells)
    ratios, unflown, legs = [], 0, 0
    for u, values in enumerate(tables):
        flown_lead = greedy_legs(values, scenario, scenario.start_cells[u:u + 1],
                                 scenario.max_steps).steps[0]
        flown_legs = greedy_legs(values, scenario, scenario.poi_cells, scenario.max_steps).steps
        pairs = [(flown_lead, exact_lead[u])] + [(flown_legs[j], exact_legs[j])
                                                 for j in range(scenario.n_pois)]
        for flown, exact in pairs:
            mask = exact > 0
            legs += int(mask.sum())
            unflown += int((~np.isfinite(flown[mask])).sum())
            done = mask & np.isfinite(flown)
            ratios += (flown[done] / exact[done]).tolist()
    return {'route_steps_ratio': float(np.median(ratios)) if ratios else float('inf'),
            'legs_unflown': unflown / max(legs, 1)}


def fly_map(item) -> dict:
    m, settings, cache, solutions = item
    scenario = m.scenario()
    tables = [t.values for t in cached_tables(scenario, settings, 'economic', cache, False)]
    paths = ExactPaths(scenario)
    results = {'economic': fly(scenario, tables, 'economic', settings),
               'ssi-minimax': fly_baseline(scenario, 'ssi-minimax', settings, paths=paths),
               'ortools-makespan': fly_baseline(scenario, 'ortools-makespan', settings,
                                                solutions, paths)}
    return {'map': m, 'lower_bound': lower_bound(scenario, paths),
            **route_quality(scenario, tables, paths),
            'ttr': {p: r['ttr'] for p, r in results.items()},
            'gc': {p: r['gc'] for p, r in results.items()},
            'dt': {p: r['dt'] for p, r in results.items()},
            'unserved': len(results['economic']['unserved'])}


def bench(selected: list[Map], settings: Settings, jobs: int,
          solutions: int = REFERENCE_SOLUTIONS, cache=DEFAULT_CACHE) -> list[dict]:
    return list(map_jobs(fly_map, [(m, settings, cache, solutions) for m in selected], jobs))


def best_known(record: dict) -> int | None:
    done = [t for t in record['ttr'].values() if t is not None]
    return min(done) if done else None


def ratio(record: dict, planner: str) -> float:
    """Completion time over the best any planner reached on the map (inf if incomplete)."""
    ttr, best = record['ttr'][planner], best_known(record)
    return ttr / best if ttr is not None and best else float('inf')


def rows(records: list[dict]) -> list[str]:
    """The per-map table (markdown)."""
    out = ['| split | UAVs | POIs | seed | lower bound | best | economic | ssi-minimax | '
           'ortools-makespan | economic / best | economic GC | route steps / exact | '
           'legs unflown |',
           '|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in sorted(records, key=lambda r: (r['map'].split, r['map'].uavs, r['map'].pois,
                                            r['map'].seed)):
        m = r['map']
        out.append(f"| {m.split} | {m.uavs} | {m.pois} | {m.seed} | {r['lower_bound']} | "
                   f"{best_known(r)} | " + ' | '.join(str(r['ttr'][p]) for p in COMPARED)
                   + f" | {ratio(r, 'economic'):.2f} | {r['gc']['economic']:g} | "
                   f"{r['route_steps_ratio']:.2f} | {r['legs_unflown']:.0%} |")
    return out


def summary(records: list[dict]) -> list[str]:
    """Per split: median ratios (paper setting, whole grid), economic at least as fast as
    ssi-minimax, complete missions."""
    out = []
    for split in SEEDS:
        group = [r for r in records if r['map'].split == split]
        if group:
            out.append(f'{split}: {len(group)} maps; ' + '; '.join(_split_summary(group)))
    return out


def _split_summary(group: list[dict]) -> list[str]:
    n = len(group)
    med = {p: statistics.median(ratio(r, p) for r in group) for p in COMPARED}
    parts = ['TTR / best known, median: ' + ', '.join(f'{p} {v:.2f}' for p, v in med.items())]
    paper = [ratio(r, 'economic') for r in group
             if (r['map'].uavs, r['map'].pois) == PAPER_SETTING]
    if paper:
        parts.append(f'paper setting 3x20 economic {statistics.median(paper):.2f}')
    lb = statistics.median(r['ttr']['economic'] / r['lower_bound'] for r in group
                           if r['ttr']['economic'] is not None and r['lower_bound'])
    faster = sum(ratio(r, 'economic') <= ratio(r, 'ssi-minimax') for r in group)
    complete = sum(r['gc']['economic'] == 100.0 for r in group)
    return parts + [
        f'economic / lower bound {lb:.2f}',
        "tables' route steps / exact, median "
        f"{statistics.median(r['route_steps_ratio'] for r in group):.2f}, legs unflown "
        f"{statistics.mean(r['legs_unflown'] for r in group):.1%}",
        f'economic at least as fast as ssi-minimax on {faster}/{n}',
        f'economic GC 100 on {complete}/{n}']
