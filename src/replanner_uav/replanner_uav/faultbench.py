"""``replanner bench faults``: the market on a bad network, measured in-process.

Every evaluation map (``config/evaluation``) is flown fault-free, then with message loss of
0, 5, 10 and 20% (plus 5% duplicated and 10% held-back deliveries), each with several fault
seeds, without and with a UAV killed for good at a random delivery of a step with a market
session (most of them land inside it). Every run is checked after every delivery (no contract
with two live holders, money conserved) and at every step by the world's audit.
"""
from __future__ import annotations

import statistics
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from replanner_msgs_py.faults import FaultModel, Kill
from replanner_world.scenario import load_scenario

from .config import Settings
from .evaluate import map_jobs
from .invariants import InvariantBroken, check_network
from .mission import fly
from .network import Stalled
from .store import DEFAULT_CACHE, cached_tables

LOSSES = (0.0, 0.05, 0.10, 0.20)
DUPLICATE, REORDER = 0.05, 0.10
KILL_DELIVERIES = 150
"""Kills land at a random delivery among the first of a session's step (step 0 or the
first periodic session), so that most of them hit a UAV in the middle of trading."""


@dataclass(frozen=True)
class Run:
    config: str
    loss: float
    seed: int
    kill: bool

    @property
    def faults(self) -> FaultModel:
        if self.loss == 0 and not self.seed and not self.kill:
            return FaultModel()
        return FaultModel(self.loss, DUPLICATE, REORDER)


def plan(configs, seeds: int) -> list[Run]:
    runs = [Run(c, 0.0, 0, False) for c in configs]
    runs += [Run(c, loss, seed, kill) for c in configs for loss in LOSSES
             for kill in (False, True) for seed in range(1, seeds + 1)]
    return runs


def fly_run(item) -> dict:
    run, settings, cache = item
    scenario = load_scenario(run.config)
    tables = [t.values for t in cached_tables(scenario, settings, 'economic', cache, False)]
    kills = ()
    if run.kill:
        rng = np.random.default_rng([run.seed, int(scenario.digest[:8], 16),
                                     int(run.loss * 100), 0x4B111])
        step = int(rng.choice([0, settings.market.period]))
        kills = (Kill(int(rng.integers(scenario.n_uavs)), step,
                      int(rng.integers(1, KILL_DELIVERIES))),)
    broken = ''
    try:
        result = fly(scenario, tables, 'economic', settings, faults=run.faults,
                     fault_seed=run.seed, kills=kills, observer=check_network)
    except (InvariantBroken, Stalled) as error:
        broken, result = f'{type(error).__name__}: {error}', None
    faults = (result or {}).get('faults', {})
    return {'run': run, 'gc': result['gc'] if result else None,
            'ttr': result['ttr'] if result else None,
            'breaches': len(result['market_breaches']) if result else None,
            'broken': broken, 'killed': faults.get('killed', []),
            'lost': faults.get('injected', {}).get('lost', 0)}


def bench(configs, settings: Settings, seeds: int = 2, jobs: int = 2,
          cache=DEFAULT_CACHE) -> list[dict]:
    for config in configs:      # train once, before the workers fork
        cached_tables(load_scenario(config), settings, 'economic', cache)
    runs = plan(configs, seeds)
    return list(map_jobs(fly_run, [(r, settings, cache) for r in runs], jobs))


def table(records: list[dict]) -> list[str]:
    """One row per fault setting: runs, completed, breaches, invariants, kills, TTR ratio."""
    reference = {r['run'].config: r['ttr'] for r in records
                 if r['run'].faults == FaultModel() and not r['run'].kill}
    rows = [f'{"faults":<44} {"runs":>4} {"GC 100":>6} {"0 breaches":>10} '
            f'{"invariants":>10} {"kills (mid-session)":>19} {"TTR / fault-free":>20}']
    groups: dict[tuple, list[dict]] = {}
    for record in records:
        run = record['run']
        if run.faults == FaultModel() and not run.kill:
            continue
        groups.setdefault((run.loss, run.kill), []).append(record)
    for (loss, kill), group in sorted(groups.items()):
        ratios = [r['ttr'] / reference[r['run'].config] for r in group
                  if r['ttr'] and reference.get(r['run'].config)]
        killed = [k for r in group for k in r['killed']]
        label = f'loss={loss:g},duplicate={DUPLICATE:g},reorder={REORDER:g}' + \
            (' + kill' if kill else '')
        ratio = f'{statistics.median(ratios):.2f} / {max(ratios):.2f}' if ratios else '-'
        rows.append(
            f'{label:<44} {len(group):>4} {sum(r["gc"] == 100.0 for r in group):>6} '
            f'{sum(r["breaches"] == 0 for r in group):>10} '
            f'{sum(not r["broken"] for r in group):>10} '
            f'{len(killed):>11} ({sum(k["mid_session"] for k in killed):>3}) '
            f'{ratio:>20}')
    return rows


def evaluation_configs(root: Path) -> list[str]:
    return sorted(str(p) for p in (root / 'config' / 'evaluation').glob('*.yaml'))
