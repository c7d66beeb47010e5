"""Where trained tables live, and training them when a mission finds none."""
from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

from replanner_world.fields import atomic_write
from replanner_world.scenario import Scenario

from .config import Settings
from .market import MARKET_RULES
from .paths import TABLE_CACHE
from .qtable import QTable
from .trainer import Trainer, TrainStats

DEFAULT_CACHE = TABLE_CACHE


def table_dir(root, scenario: Scenario, settings: Settings, planner: str) -> Path:
    """A directory per scenario map, training settings and planner (economic training runs
    the market, so for it the market settings count too)."""
    sections = ('learning', 'reward', 'market') if planner == 'economic' else \
        ('learning', 'reward')
    body = {k: settings.to_json()[k] for k in sections}
    if planner == 'economic':
        body['rules'] = MARKET_RULES
    body = json.dumps(body, sort_keys=True)
    key = hashlib.sha256(body.encode()).hexdigest()[:12]
    return Path(root) / f'{scenario.name}-{scenario.digest}' / f'{planner}-{key}'


def table_paths(directory, scenario: Scenario) -> list[Path]:
    return [Path(directory) / f'uav_{u}.npz' for u in range(scenario.n_uavs)]


def load_tables(directory, scenario: Scenario) -> list[QTable]:
    return [QTable.load(p, scenario, u) for u, p in enumerate(table_paths(directory, scenario))]


def save_tables(directory, scenario: Scenario, tables: list[QTable]) -> None:
    for table, path in zip(tables, table_paths(directory, scenario)):
        table.save(path)


def write_curve(path, stats: TrainStats, first_episode: int = 0) -> None:
    """The learning curve: EAR and GC per training episode, as CSV (exploring-start
    episodes flagged: they do not start where the mission does)."""
    def dump(tmp):
        with open(tmp, 'w', newline='') as handle:
            writer = csv.writer(handle)
            writer.writerow(['episode', 'ear', 'gc', 'exploring_start'])
            for i, (ear, gc, exploring) in enumerate(zip(stats.ear, stats.gc, stats.exploring)):
                writer.writerow([first_episode + i + 1, f'{ear:.4f}', f'{gc:.2f}', int(exploring)])
    atomic_write(path, dump)


def train_tables(scenario: Scenario, settings: Settings, planner: str, directory,
                 episodes: int | None = None, progress: bool = True,
                 resume: bool = False) -> tuple[list[QTable], TrainStats]:
    """Train (or, with ``resume``, continue) the tables, save them and the curve.

    A mission whose POIs change trains on what is known at its start (no UAV may know a
    POI before it appears): the POIs present at step 0, where they are then."""
    episodes = settings.learning.episodes if episodes is None else episodes
    tables = load_tables(directory, scenario) if resume else None
    view, known = scenario.start_view() if scenario.dynamic else (scenario, None)
    if tables is not None and known is not None:
        tables = [t.narrowed(known) for t in tables]
    trainer = Trainer(view, settings, planner, tables)
    first = trainer.episodes_done
    stats = _train_with_bar(trainer, episodes, progress, f'train {planner}')
    tables = trainer.tables if known is None else \
        [t.widened(scenario, known) for t in trainer.tables]
    save_tables(directory, scenario, tables)
    write_curve(Path(directory) / 'curve.csv', stats, first)
    return tables, stats


def _train_with_bar(trainer: Trainer, episodes: int, progress: bool, label: str) -> TrainStats:
    if not progress:
        return trainer.train(episodes)
    from tqdm import tqdm
    with tqdm(total=episodes, desc=label, unit='ep', disable=None, leave=False) as bar:
        return trainer.train(episodes, progress=bar.update)


def cached_tables(scenario: Scenario, settings: Settings, planner: str, root=DEFAULT_CACHE,
                  progress: bool = True) -> list[QTable]:
    """The tables for this scenario, settings and planner, trained first if none are cached."""
    directory = table_dir(root, scenario, settings, planner)
    paths = table_paths(directory, scenario)
    if all(p.exists() for p in paths):
        tables = load_tables(directory, scenario)
        if all(t.meta.get('episodes') == settings.learning.episodes for t in tables):
            return tables
    tables, _ = train_tables(scenario, settings, planner, directory, progress=progress)
    return tables


def atomic_text(path, text: str) -> None:
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))
