"""The paper's evaluation, rerun over many seeds on the fast engine, against baselines.

An evaluation is a :class:`Plan`: which maps (swarm size x POI count x seed), how long each
planner trains, and which baselines fly the same maps. The plan expands into independent
:class:`Cell` s (one training run and the missions flown with it, or one baseline mission);
:func:`run_plan` runs the missing ones in parallel and keeps every finished cell in a cache
so that a rerun resumes, and :mod:`replanner_uav.report` turns the cells into the figures,
CSVs and the report.

Seeds: the map of seed ``s`` (scenario seed), its training (learning seed) and its mission
(contract deal) all use ``s``. The presets' seed 7 served to choose the market's defaults,
so the evaluation uses other seeds.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from replanner_world.fields import read_json, write_json
from replanner_world.scenario import Scenario, ScenarioConfig, generate

from .baselines import BASELINES, REFERENCE_SOLUTIONS, ExactPaths, exact_finish, fly_baseline
from .config import Settings
from .market import MARKET_RULES
from .uav import FLIGHT_RULES
from .mission import allocate, fly
from .paths import EVALUATION_CACHE
from .trainer import Trainer

CASE_STUDY = ScenarioConfig(name='paper-40x40-3uav-20poi')
"""The paper's case study map (the same as config/case_study.yaml)."""
LEARNED = ('qlearning', 'economic')
PAPER_VALUATION = 'paper-valuation'
"""Variant of a cell: the economic planner valuing contracts by the reward alone (no
market prices of time)."""
DEFAULT_CACHE = EVALUATION_CACHE


@dataclass(frozen=True)
class Plan:
    """Every sweep of the evaluation (the paper's settings unless ``quick``)."""

    name: str = 'full'
    seeds: tuple[int, ...] = tuple(range(100, 110))
    swarm_sizes: tuple[int, ...] = (3, 6, 9)
    poi_counts: tuple[int, ...] = (15, 20, 25)
    time_pois: int = 20
    time_episodes: tuple[int, ...] = (100, 200, 300)
    completion_episodes: int = 1000
    distance_episodes: int = 100
    reward_uavs: int = 3
    reward_pois: int = 20
    iteration_episodes: int = 24_000
    iterations: int = 3
    reward_bins: int = 24
    """Points per iteration of the EAR curve (each the mean over a bin of episodes)."""
    trained_episodes: int = 25_000
    """Training of the ratio-to-reference table (the paper's one iteration)."""
    case_episodes: tuple[tuple[str, int], ...] = (('economic', 25_000), ('qlearning', 25_000),
                                                  ('qlearning', 75_000))
    reference_solutions: int = REFERENCE_SOLUTIONS

    def to_json(self) -> dict:
        return asdict(self)


QUICK = Plan(name='quick', seeds=(100, 101), swarm_sizes=(3, 6), poi_counts=(15, 20),
             time_episodes=(100, 200), completion_episodes=300, distance_episodes=100,
             iteration_episodes=300, reward_bins=3, trained_episodes=600,
             case_episodes=(('economic', 600), ('qlearning', 600), ('qlearning', 1800)),
             reference_solutions=20)


@dataclass(frozen=True)
class Cell:
    """One unit of work: train ``planner`` for ``episodes`` on one map and fly it (or, for a
    baseline, just fly it); ``iterations`` > 1 continues the same tables that many times."""

    planner: str
    uavs: int
    pois: int
    seed: int
    episodes: int = 0
    iterations: int = 1
    variant: str = ''
    keep_paths: bool = False

    @property
    def key(self) -> str:
        parts = [self.planner, f'u{self.uavs}', f'p{self.pois}', f's{self.seed}']
        if self.planner not in BASELINES:
            parts.append(f'e{self.episodes}' + (f'x{self.iterations}' if self.iterations > 1
                                                else ''))
        if self.variant:
            parts.append(self.variant)
        return '-'.join(parts) + ('-paths' if self.keep_paths else '')

    def cost(self) -> float:
        """Rough relative run time, to start the longest cells first."""
        if self.planner in BASELINES:
            return 30.0 * self.uavs if self.planner.startswith('ortools') else 1.0
        return 1.0 + self.episodes * self.iterations * self.uavs / 1000.0


def scenario_for(cell: Cell) -> Scenario:
    if (cell.uavs, cell.pois, cell.seed) == (CASE_STUDY.uav_count, CASE_STUDY.poi_count,
                                             CASE_STUDY.seed):
        return generate(CASE_STUDY)
    return generate(replace(CASE_STUDY, name=f'eval-{cell.uavs}uav-{cell.pois}poi-s{cell.seed}',
                            uav_count=cell.uavs, poi_count=cell.pois, seed=cell.seed))


def cells(plan: Plan) -> list[Cell]:
    """Every cell of the plan, each once (sweeps that share a cell share its result)."""
    out: list[Cell] = []
    maps = [(u, p, s) for u in plan.swarm_sizes for p in plan.poi_counts for s in plan.seeds]
    for u, p, s in maps:
        for planner in LEARNED:
            out.append(Cell(planner, u, p, s, plan.completion_episodes))
            out.append(Cell(planner, u, p, s, plan.distance_episodes))
            if p == plan.time_pois:
                out += [Cell(planner, u, p, s, e) for e in plan.time_episodes]
                out.append(Cell(planner, u, p, s, plan.trained_episodes))
        out += [Cell(b, u, p, s) for b in BASELINES]
        if (u, p) == (plan.reward_uavs, plan.reward_pois):
            out.append(Cell('economic', u, p, s, plan.trained_episodes, variant=PAPER_VALUATION))
    for s in plan.seeds:
        out += [Cell(planner, plan.reward_uavs, plan.reward_pois, s, plan.iteration_episodes,
                     plan.iterations) for planner in LEARNED]
    case = (CASE_STUDY.uav_count, CASE_STUDY.poi_count, CASE_STUDY.seed)
    out += [Cell(planner, *case, episodes, keep_paths=True)
            for planner, episodes in plan.case_episodes]
    out += [Cell(b, *case, keep_paths=True) for b in BASELINES]
    return list(dict.fromkeys(out))


def cell_settings(cell: Cell, settings: Settings) -> Settings:
    learning = replace(settings.learning, seed=cell.seed, episodes=cell.episodes)
    market = replace(settings.market, latency_price=0.0, makespan_price=0.0,
                     rebalance_price=0.0) \
        if cell.variant == PAPER_VALUATION else settings.market
    return Settings(learning, settings.reward, market)


def summarize(result: dict, keep_paths: bool) -> dict:
    """What the report needs of a ``replanner.result/1`` document."""
    keys = ('ttr', 'gc', 'dt', 'ear', 'steps', 'collisions', 'nfz_violations')
    summary = {k: result[k] for k in keys}
    summary['visit_steps'] = [v['step'] for v in result['visits']]
    summary['total_visits'] = int(sum(result['scenario']['redundancy']))
    summary['max_steps'] = result['scenario']['max_steps']
    summary['trades'] = result['messages'].get('trades', 0)
    summary['breaches'] = len(result.get('market_breaches', ()))
    if keep_paths:
        summary['result'] = result
    return summary


def run_cell(cell: Cell, settings: Settings, plan: Plan) -> dict:
    """Train and fly one cell; returns its record (the cell, and one summary per flight)."""
    scenario = scenario_for(cell)
    if cell.planner in BASELINES:
        result = fly_baseline(scenario, cell.planner, settings, plan.reference_solutions)
        return {'cell': asdict(cell), 'flights': [summarize(result, cell.keep_paths)]}
    own = cell_settings(cell, settings)
    trainer = Trainer(scenario, own, cell.planner)
    paths = ExactPaths(scenario) if cell.planner == 'economic' else None
    flights, curve = [], []
    for _ in range(cell.iterations):
        stats = trainer.train(cell.episodes)
        curve += _binned_ear(stats, plan.reward_bins if cell.iterations > 1 else 1)
        tables = [t.values for t in trainer.tables]
        flight = summarize(fly(scenario, tables, cell.planner, own, cell.seed), cell.keep_paths)
        if cell.planner == 'economic':
            flight['allocation_makespan'] = allocation_makespan(scenario, paths, tables, own,
                                                                cell.seed)
        flights.append(flight)
    return {'cell': asdict(cell), 'flights': flights, 'curve': curve}


def allocation_makespan(scenario: Scenario, paths: ExactPaths, tables, settings: Settings,
                        seed: int) -> int:
    """The makespan of the tours the market settles on at step 0, flown by shortest paths:
    what the allocation alone would cost, without the tables' routes or later trades."""
    tours = allocate(scenario, tables, settings, seed)
    return max(exact_finish(paths, scenario, tours))


def _binned_ear(stats, bins: int) -> list[float | None]:
    """Mean EAR of the episodes that started where the mission does, per bin of episodes
    (exploring-start episodes begin elsewhere, so their reward is not the mission's)."""
    ear = np.asarray(stats.ear, dtype=float)
    mission_start = ~np.asarray(stats.exploring, dtype=bool)
    out = []
    for part, keep in zip(np.array_split(ear, bins), np.array_split(mission_start, bins)):
        out.append(round(float(part[keep].mean()), 4) if keep.any() else None)
    return out


def cell_digest(cell: Cell, settings: Settings, plan: Plan) -> str:
    """What the cell's outcome depends on: the reward always, the learning settings for a
    learned planner, the market's for the economic one, the search length for OR-Tools."""
    if cell.planner in BASELINES:
        body = {'reward': settings.reward, 'gamma': settings.learning.gamma,
                'solutions': plan.reference_solutions}
    else:
        body = {'reward': settings.reward, 'learning': settings.learning}
    if cell.planner == 'economic':
        body['market'] = cell_settings(cell, settings).market
        body['rules'] = MARKET_RULES
        body['records'] = ['allocation_makespan']
    body['flight'] = FLIGHT_RULES
    if cell.iterations > 1:
        body['bins'] = plan.reward_bins
    text = json.dumps(body, default=asdict, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


class CellCache:
    """Finished cells, one JSON each, named by the cell and what its outcome depends on."""

    def __init__(self, root, settings: Settings, plan: Plan):
        self.directory = Path(root) / plan.name
        self.settings, self.plan = settings, plan

    def path(self, cell: Cell) -> Path:
        return self.directory / f'{cell.key}-{cell_digest(cell, self.settings, self.plan)}.json'

    def get(self, cell: Cell) -> dict | None:
        path = self.path(cell)
        if not path.exists():
            return None
        try:
            record = read_json(path)
        except Exception:          # a damaged cache entry is simply run again
            return None
        return record if record.get('cell') == asdict(cell) else None

    def put(self, cell: Cell, record: dict) -> None:
        write_json(self.path(cell), record)


@dataclass
class Progress:
    run: int = 0
    cached: int = 0
    seconds: float = 0.0


def _work(job):
    cell, settings, plan = job
    started = time.perf_counter()
    record = run_cell(cell, settings, plan)
    record['seconds'] = round(time.perf_counter() - started, 2)
    return cell, record


def run_plan(plan: Plan, settings: Settings, cache_root=DEFAULT_CACHE, jobs: int | None = None,
             progress: bool = True) -> tuple[dict[Cell, dict], Progress]:
    """Every cell's record, running the ones the cache lacks on ``jobs`` processes."""
    cache = CellCache(cache_root, settings, plan)
    records, todo = {}, []
    for cell in cells(plan):
        record = cache.get(cell)
        if record is None:
            todo.append(cell)
        else:
            records[cell] = record
    report = Progress(cached=len(records))
    todo.sort(key=lambda c: -c.cost())
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo) or 1))
    from tqdm import tqdm
    results = map_jobs(_work, [(c, settings, plan) for c in todo], jobs)
    bar = tqdm(total=len(todo), desc=f'evaluate {plan.name}', unit='cell', disable=not progress,
               file=sys.stderr, mininterval=1.0)
    with bar:
        for cell, record in results:
            cache.put(cell, record)
            records[cell] = record
            report.run += 1
            report.seconds += record['seconds']
            bar.set_postfix_str(cell.key, refresh=False)
            bar.update()
    return records, report


def map_jobs(function, items, jobs: int):
    if jobs == 1 or len(items) <= 1:
        yield from map(function, items)
        return
    import multiprocessing
    # Fork, not spawn: the venv's interpreter re-executes itself to set LD_LIBRARY_PATH,
    # which a spawned worker's inherited pipe does not survive.
    with multiprocessing.get_context('fork').Pool(jobs) as pool:
        yield from pool.imap_unordered(function, items)
