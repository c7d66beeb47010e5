"""Scenarios: a config resolves, deterministically from its seed, to ``replanner.scenario/1``."""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from dataclasses import dataclass

import numpy as np

from replanner_msgs_py.schema import InputError, from_mapping, ignore_unknown, require

from .fields import read_json, read_yaml, ros_parameters
from .rules import Grid, shortest_steps

FORMAT = 'replanner.scenario/1'
Cell = tuple[int, int]


@dataclass(frozen=True)
class ScenarioConfig:
    """How to generate a scenario (the ``scenario`` block of a world parameter file)."""

    name: str = 'scenario'
    """Name written into the resolved scenario."""
    width: int = 40
    """Cells along x."""
    length: int = 40
    """Cells along y."""
    uav_count: int = 3
    """Number of UAVs."""
    poi_count: int = 20
    """Number of points of interest."""
    nfz_fraction: float = 0.1
    """Fraction of the grid covered by no-fly zones, laid as rectangular blocks."""
    nfz_block_min: int = 2
    """Smallest side of an NFZ block, in cells."""
    nfz_block_max: int = 6
    """Largest side of an NFZ block, in cells."""
    redundancy: tuple[int, ...] = (1,)
    """Distinct UAV visits each POI needs: one value for all POIs, or one per POI."""
    max_steps: int = 200
    """Step limit of a mission."""
    seed: int = 7
    """Seed of everything random in the scenario."""
    appear_count: int = 0
    """POIs (of ``poi_count``) unknown at the start, each appearing at a step of
    ``change_window``."""
    move_count: int = 0
    """POIs that move once, at a step of ``change_window``, to a free cell."""
    change_window: tuple[int, ...] = (10, 60)
    """First and last step at which POIs appear or move (used only with a count above)."""

    def __post_init__(self):
        require(1 <= self.width <= 1000, 'scenario.width', 'must be in 1..1000')
        require(1 <= self.length <= 1000, 'scenario.length', 'must be in 1..1000')
        require(self.uav_count >= 1, 'scenario.uav_count', 'must be at least 1')
        require(self.poi_count >= 1, 'scenario.poi_count', 'must be at least 1')
        require(0.0 <= self.nfz_fraction < 0.9, 'scenario.nfz_fraction', 'must be in [0, 0.9)')
        require(self.nfz_block_min >= 1, 'scenario.nfz_block_min', 'must be at least 1')
        require(self.nfz_block_max >= self.nfz_block_min, 'scenario.nfz_block_max',
                'must be at least nfz_block_min')
        require(len(self.redundancy) in (1, self.poi_count), 'scenario.redundancy',
                'give one value or one per POI')
        for i, k in enumerate(self.redundancy):
            require(1 <= k <= self.uav_count, f'scenario.redundancy[{i}]',
                    f'must be in 1..uav_count ({self.uav_count})')
        require(self.max_steps >= 1, 'scenario.max_steps', 'must be at least 1')
        require(self.seed >= 0, 'scenario.seed', 'must be non-negative')
        require(0 <= self.appear_count < self.poi_count, 'scenario.appear_count',
                'must be in 0..poi_count - 1 (a mission starts with a POI known)')
        require(0 <= self.move_count <= self.poi_count, 'scenario.move_count',
                'must be in 0..poi_count')
        window = self.change_window
        require(len(window) == 2, 'scenario.change_window', 'give [first, last]')
        if self.appear_count or self.move_count:
            require(1 <= window[0] <= window[1] < self.max_steps, 'scenario.change_window',
                    'must have 1 <= first <= last < max_steps')


@dataclass(frozen=True)
class Scenario:
    """A fully resolved scenario; list index is the id of a UAV or a POI."""

    name: str
    seed: int
    width: int
    length: int
    max_steps: int
    uav_starts: tuple[Cell, ...]
    pois: tuple[Cell, ...]
    redundancy: tuple[int, ...]
    no_fly_zones: tuple[Cell, ...]
    poi_appear: tuple[int, ...] = ()
    """Step from which each POI exists (empty: every POI from step 0)."""
    poi_moves: tuple[PoiMove, ...] = ()
    """Moves of POIs, in step order."""

    @functools.cached_property
    def grid(self) -> Grid:
        return Grid.build(self.width, self.length, self.no_fly_zones)

    @property
    def n_uavs(self) -> int:
        return len(self.uav_starts)

    @property
    def n_pois(self) -> int:
        return len(self.pois)

    @functools.cached_property
    def poi_cells(self) -> np.ndarray:
        return np.array([self.grid.index(p) for p in self.pois], dtype=np.int64)

    @functools.cached_property
    def start_cells(self) -> np.ndarray:
        return np.array([self.grid.index(s) for s in self.uav_starts], dtype=np.int64)

    @functools.cached_property
    def poi_at(self) -> dict[int, int]:
        """POI id by flat cell."""
        return {int(c): j for j, c in enumerate(self.poi_cells)}

    @functools.cached_property
    def contract_pois(self) -> tuple[int, ...]:
        """Contract id -> POI id: one contract per required visit of each POI."""
        return tuple(poi for poi, k in enumerate(self.redundancy) for _ in range(k))

    @property
    def total_visits(self) -> int:
        return int(sum(self.redundancy))

    @property
    def dynamic(self) -> bool:
        """POIs appear or move during the mission."""
        return any(self.poi_appear) or bool(self.poi_moves)

    @functools.cached_property
    def appear_steps(self) -> np.ndarray:
        return np.array(self.poi_appear or [0] * self.n_pois, dtype=np.int64)

    @functools.cached_property
    def change_steps(self) -> frozenset[int]:
        """Steps at which some POI appears or moves."""
        return frozenset(int(t) for t in self.appear_steps if t > 0) | \
            frozenset(m.step for m in self.poi_moves)

    def board(self, step: int) -> np.ndarray:
        """Each POI's flat cell at ``step``, -1 for a POI that has not appeared yet."""
        cells = self.poi_cells.copy()
        for move in self.poi_moves:
            if move.step <= step:
                cells[move.poi] = self.grid.index(move.to)
        cells[self.appear_steps > step] = -1
        return cells

    def board_cells(self, step: int) -> tuple[Cell | tuple, ...]:
        """:meth:`board` as cells ``(x, y)``, ``()`` for a POI not there yet (what a tick
        shows)."""
        return tuple(self.grid.cell(c) if c >= 0 else () for c in self.board(step))

    def last_change(self, step: int) -> int:
        """The step, up to ``step``, at which a POI last appeared or moved (0: none)."""
        return max((t for t in self.change_steps if t <= step), default=0)

    def start_view(self) -> tuple['Scenario', np.ndarray]:
        """The static scenario of what is known at step 0 (the POIs present then, where
        they are then), and the ids those POIs have here: what a UAV may train on."""
        known = np.flatnonzero(self.appear_steps == 0)
        if known.size == 0:
            raise InputError('scenario.poi_appear', 'no POI is known at step 0: a UAV has '
                                                    'nothing to train on')
        view = dataclasses.replace(
            self, pois=tuple(self.pois[j] for j in known),
            redundancy=tuple(self.redundancy[j] for j in known), poi_appear=(), poi_moves=())
        return view, known

    def to_json(self) -> dict:
        changes = {}
        if self.poi_appear:
            changes['poi_appear'] = list(self.poi_appear)
        if self.poi_moves:
            changes['poi_moves'] = [{'step': m.step, 'poi': m.poi, 'to': list(m.to)}
                                    for m in self.poi_moves]
        return {
            'format': FORMAT,
            'name': self.name,
            'seed': self.seed,
            'width': self.width,
            'length': self.length,
            'max_steps': self.max_steps,
            'uav_starts': [list(c) for c in self.uav_starts],
            'pois': [list(c) for c in self.pois],
            'redundancy': list(self.redundancy),
            'no_fly_zones': [list(c) for c in self.no_fly_zones],
            **changes,
        }

    @functools.cached_property
    def digest(self) -> str:
        """Identity of the map a Q-table is made for (everything but the name)."""
        body = {k: v for k, v in self.to_json().items() if k != 'name'}
        return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class PoiMove:
    """From ``step`` on, POI ``poi`` is at ``to``."""

    step: int
    poi: int
    to: Cell


MOVE_FIELDS = {'step', 'poi', 'to'}
KNOWN_FIELDS = {'format', 'name', 'seed', 'width', 'length', 'max_steps', 'uav_starts', 'pois',
                'redundancy', 'no_fly_zones', 'poi_appear', 'poi_moves'}


def scenario_from_json(data: dict, field: str = 'scenario') -> Scenario:
    """Validate a ``replanner.scenario/1`` document against the format and the world rules."""
    if not isinstance(data, dict):
        raise InputError(field, 'expected a JSON object')
    require(data.get('format') == FORMAT, f'{field}.format', f'must be "{FORMAT}"')
    body = ignore_unknown(data, KNOWN_FIELDS, field)
    body.pop('format')
    body.setdefault('redundancy', [1] * len(body.get('pois', [])))
    body.setdefault('poi_appear', [])
    body.setdefault('poi_moves', [])
    if isinstance(body['poi_moves'], list):
        body['poi_moves'] = [ignore_unknown(m, MOVE_FIELDS, f'{field}.poi_moves[{i}]')
                             if isinstance(m, dict) else m
                             for i, m in enumerate(body['poi_moves'])]
    scenario = from_mapping(_ScenarioFields, body, field, partial=False)
    scenario = Scenario(
        name=scenario.name, seed=scenario.seed, width=scenario.width, length=scenario.length,
        max_steps=scenario.max_steps,
        uav_starts=_cells(scenario.uav_starts, f'{field}.uav_starts'),
        pois=_cells(scenario.pois, f'{field}.pois'),
        redundancy=scenario.redundancy,
        no_fly_zones=_cells(scenario.no_fly_zones, f'{field}.no_fly_zones'),
        poi_appear=scenario.poi_appear,
        poi_moves=tuple(PoiMove(m.step, m.poi, _cell(m.to, f'{field}.poi_moves[{i}].to'))
                        for i, m in enumerate(scenario.poi_moves)),
    )
    validate(scenario, field)
    return scenario


@dataclass(frozen=True)
class _MoveFields:
    step: int
    poi: int
    to: tuple[int, ...]


@dataclass(frozen=True)
class _ScenarioFields:
    name: str
    seed: int
    width: int
    length: int
    max_steps: int
    uav_starts: tuple[tuple[int, ...], ...]
    pois: tuple[tuple[int, ...], ...]
    redundancy: tuple[int, ...]
    no_fly_zones: tuple[tuple[int, ...], ...]
    poi_appear: tuple[int, ...] = ()
    poi_moves: tuple[_MoveFields, ...] = ()


def _cells(items, field: str) -> tuple[Cell, ...]:
    return tuple(_cell(c, f'{field}[{i}]') for i, c in enumerate(items))


def _cell(c, field: str) -> Cell:
    require(len(c) == 2, field, 'a cell is [x, y]')
    return int(c[0]), int(c[1])


def validate(s: Scenario, field: str = 'scenario') -> None:
    """Raise :class:`InputError` unless ``s`` satisfies every rule of the format."""
    require(1 <= s.width <= 1000, f'{field}.width', 'must be in 1..1000')
    require(1 <= s.length <= 1000, f'{field}.length', 'must be in 1..1000')
    require(s.max_steps >= 1, f'{field}.max_steps', 'must be at least 1')
    require(s.n_uavs >= 1, f'{field}.uav_starts', 'needs at least one UAV')
    require(s.n_pois >= 1, f'{field}.pois', 'needs at least one POI')
    require(len(s.redundancy) == s.n_pois, f'{field}.redundancy', 'needs one value per POI')
    for i, k in enumerate(s.redundancy):
        require(1 <= k <= s.n_uavs, f'{field}.redundancy[{i}]', 'must be in 1..number of UAVs')
    seen: dict[Cell, str] = {}
    for key, cells in (('uav_starts', s.uav_starts), ('pois', s.pois),
                       ('no_fly_zones', s.no_fly_zones)):
        for i, (x, y) in enumerate(cells):
            name = f'{field}.{key}[{i}]'
            require(0 <= x < s.width and 0 <= y < s.length, name, 'outside the grid')
            require((x, y) not in seen, name, f'coincides with {seen.get((x, y))}')
            seen[(x, y)] = name
    reaches = [shortest_steps(s.grid, s.grid.index(start)) for start in s.uav_starts]
    for u, reach in enumerate(reaches):
        for j, poi in enumerate(s.pois):
            require(reach[s.grid.index(poi)] >= 0, f'{field}.pois[{j}]',
                    f'unreachable from uav_starts[{u}]')
    _validate_changes(s, field, reaches)


def _validate_changes(s: Scenario, field: str, reaches) -> None:
    """``poi_appear`` and ``poi_moves``: steps of the mission, in order, and every move to a
    free cell that every start reaches and no other POI occupies then."""
    if s.poi_appear:
        require(len(s.poi_appear) == s.n_pois, f'{field}.poi_appear', 'needs one step per POI')
        for j, step in enumerate(s.poi_appear):
            require(0 <= step < s.max_steps, f'{field}.poi_appear[{j}]',
                    'must be a step before the last (0..max_steps - 1)')
        require(0 in s.poi_appear, f'{field}.poi_appear',
                'no POI exists from step 0: a mission starts with one known')
    at = list(s.pois)
    starts = set(s.uav_starts)
    last, moved = 1, set()
    for i, m in enumerate(s.poi_moves):
        name = f'{field}.poi_moves[{i}]'
        require(last <= m.step < s.max_steps, f'{name}.step',
                f'must be in {last}..max_steps - 1 (moves come in step order, from step 1)')
        require(0 <= m.poi < s.n_pois, f'{name}.poi', 'no such POI')
        require(m.step > s.appear_steps[m.poi], f'{name}.step',
                f'POI {m.poi} appears at step {s.appear_steps[m.poi]}: it moves only after')
        require((m.step, m.poi) not in moved, f'{name}', f'POI {m.poi} moves twice at one step')
        moved.add((m.step, m.poi))
        require(m.to != at[m.poi], f'{name}.to', f'POI {m.poi} is there already')
        x, y = m.to
        require(0 <= x < s.width and 0 <= y < s.length, f'{name}.to', 'outside the grid')
        require(not s.grid.nfz[x, y], f'{name}.to', 'is a no-fly-zone cell')
        require(m.to not in starts, f'{name}.to', 'is a UAV start')
        require(all(r[s.grid.index(m.to)] >= 0 for r in reaches), f'{name}.to',
                'unreachable from some UAV start')
        require(m.to not in at[:m.poi] + at[m.poi + 1:], f'{name}.to',
                'another POI is there at that step')
        at[m.poi], last = m.to, m.step


def generate(config: ScenarioConfig) -> Scenario:
    """Lay NFZ blocks, then place starts and POIs in the largest connected free region."""
    rng = np.random.default_rng(config.seed)
    nfz = _lay_blocks(config, rng)
    grid = Grid.build(config.width, config.length, list(zip(*np.nonzero(nfz))))
    region = _largest_region(grid)
    needed = config.uav_count + config.poi_count
    if region.size < needed:
        raise InputError('scenario.nfz_fraction',
                         f'leaves a connected free region of {region.size} cells, '
                         f'fewer than the {needed} UAVs and POIs need')
    chosen = rng.choice(region, size=needed, replace=False)
    cells = [grid.cell(c) for c in chosen]
    redundancy = config.redundancy * config.poi_count if len(config.redundancy) == 1 \
        else config.redundancy
    scenario = Scenario(
        name=config.name, seed=config.seed, width=config.width, length=config.length,
        max_steps=config.max_steps,
        uav_starts=tuple(cells[:config.uav_count]),
        pois=tuple(cells[config.uav_count:]),
        redundancy=tuple(redundancy),
        no_fly_zones=tuple(grid.cell(c) for c in np.flatnonzero(grid.nfz.reshape(-1))),
    )
    if config.appear_count or config.move_count:
        scenario = _with_changes(scenario, config, [c for c in region if c not in chosen])
    validate(scenario)
    return scenario


def _with_changes(scenario: Scenario, config: ScenarioConfig, free) -> Scenario:
    """Draw which POIs appear late and which move, when and where to, within the change
    window (from a stream of its own: the static part stays what it was without them)."""
    rng = np.random.default_rng([config.seed, 0xD1CE])
    first, last = config.change_window
    appear = [0] * config.poi_count
    for j in rng.choice(config.poi_count, size=config.appear_count, replace=False):
        appear[int(j)] = int(rng.integers(first, last + 1))
    if len(free) < config.move_count:
        raise InputError('scenario.move_count', f'only {len(free)} free cells to move POIs to')
    targets = rng.choice(np.array(free, dtype=np.int64), size=config.move_count, replace=False)
    can_move = np.flatnonzero(np.array(appear) < last)    # a POI moves after it appears
    if can_move.size < config.move_count:
        raise InputError('scenario.move_count', f'only {can_move.size} POIs appear before '
                                                'the last step of change_window')
    movers = rng.choice(can_move, size=config.move_count, replace=False)
    moves = sorted((PoiMove(int(rng.integers(max(first, appear[int(j)] + 1), last + 1)),
                            int(j), scenario.grid.cell(int(c)))
                    for j, c in zip(movers, targets)), key=lambda m: (m.step, m.poi))
    return dataclasses.replace(scenario, poi_appear=tuple(appear) if any(appear) else (),
                               poi_moves=tuple(moves))


def _lay_blocks(config: ScenarioConfig, rng: np.random.Generator) -> np.ndarray:
    nfz = np.zeros((config.width, config.length), dtype=bool)
    target = int(round(config.nfz_fraction * config.width * config.length))
    for _ in range(100 * max(target, 1)):
        if nfz.sum() >= target:
            break
        w = int(rng.integers(config.nfz_block_min, config.nfz_block_max + 1))
        h = int(rng.integers(config.nfz_block_min, config.nfz_block_max + 1))
        w, h = min(w, config.width), min(h, config.length)
        x0 = int(rng.integers(0, config.width - w + 1))
        y0 = int(rng.integers(0, config.length - h + 1))
        nfz[x0:x0 + w, y0:y0 + h] = True
    return nfz


def _largest_region(grid: Grid) -> np.ndarray:
    label = np.full(grid.n_cells, -1, dtype=np.int64)
    free = grid.free_flat()
    best = np.empty(0, dtype=np.int64)
    for cell in np.flatnonzero(free):
        if label[cell] >= 0:
            continue
        members = np.flatnonzero(shortest_steps(grid, int(cell)) >= 0)
        label[members] = cell
        if members.size > best.size:
            best = members
    return best


def load_scenario(path) -> Scenario:
    """Load a config YAML (ROS parameter file with a ``scenario`` block) or a scenario JSON."""
    text_path = str(path)
    if text_path.endswith('.json'):
        return scenario_from_json(read_json(path))
    if text_path.endswith(('.yaml', '.yml')):
        return generate(load_scenario_config(path))
    raise InputError('--scenario', f'{text_path}: expected a .yaml config or a .json scenario')


def load_scenario_config(path) -> ScenarioConfig:
    params = ros_parameters(read_yaml(path), path)
    require('scenario' in params, f'{path}: scenario', 'missing')
    return from_mapping(ScenarioConfig, params['scenario'], 'scenario')
