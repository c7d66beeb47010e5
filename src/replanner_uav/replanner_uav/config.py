"""Hyperparameters of the learner and the market, and the shared parameter file.

config/replanner.yaml is a real ROS 2 parameter file (``/**: ros__parameters:``) whose
``learning``, ``reward`` and ``market`` blocks are exactly the fields of the dataclasses
below; the defaults here are the paper's values where it gives one.
"""
from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field

import yaml

from replanner_msgs_py.schema import InputError, from_mapping, require
from replanner_world.controller import WorldParams
from replanner_world.fields import read_yaml, ros_parameters
from replanner_msgs_py.faults import parse_faults
from replanner_world.reward import RewardConfig

PLANNERS = ('economic', 'qlearning')


@dataclass(frozen=True)
class LearningConfig:
    """Tabular Q-learning, one table per UAV, Q[cell, goal POI, action]."""

    epsilon: float = 0.5
    """Initial exploration rate (paper: 0.5)."""
    epsilon_decay: float = 0.9999
    """Factor applied to epsilon after every episode (paper: 0.9999)."""
    gamma: float = 0.95
    """Discount factor (paper: 0.95)."""
    learning_rate: float = 0.1
    """Step size of the Q update (paper: 0.1)."""
    episode_steps: int = 200
    """Steps of a training episode (paper: 200)."""
    episodes: int = 25000
    """Episodes of one training iteration (paper: 25,000)."""
    parallel_episodes: int = 1024
    """Episodes simulated side by side in one numpy batch; they share the tables."""
    exploring_starts: float = 0.5
    """Share of training episodes whose UAVs start from random free cells instead of the
    scenario's starts, so that each table learns routes from everywhere it may fly to, not
    only along the routes it happened to fly (exploring starts, Sutton and Barto 5.3)."""
    q_init: float = 0.01
    """Tables start uniform in [-q_init, q_init] (paper: random)."""
    seed: int = 0
    """Seed of the learner's randomness (table init, exploration, the initial deal)."""

    def __post_init__(self):
        require(0.0 <= self.epsilon <= 1.0, 'learning.epsilon', 'must be in [0, 1]')
        require(0.0 < self.epsilon_decay <= 1.0, 'learning.epsilon_decay', 'must be in (0, 1]')
        require(0.0 <= self.gamma < 1.0, 'learning.gamma', 'must be in [0, 1)')
        require(0.0 < self.learning_rate <= 1.0, 'learning.learning_rate', 'must be in (0, 1]')
        require(self.episode_steps >= 1, 'learning.episode_steps', 'must be at least 1')
        require(self.episodes >= 0, 'learning.episodes', 'must be non-negative')
        require(self.parallel_episodes >= 1, 'learning.parallel_episodes', 'must be at least 1')
        require(0.0 <= self.exploring_starts <= 1.0, 'learning.exploring_starts',
                'must be in [0, 1]')
        require(self.q_init >= 0.0, 'learning.q_init', 'must be non-negative')
        require(self.seed >= 0, 'learning.seed', 'must be non-negative')


@dataclass(frozen=True)
class MarketConfig:
    """The contract market: capital, when sessions run, and what makes a trade worth it."""

    capital: float = 1000.0
    """Capital every UAV starts a mission with."""
    min_gain: float = 2.0
    """A trade must raise the pair's estimated utility by more than this (ensures convergence)."""
    period: int = 20
    """A market session runs at step 0 and then every ``period`` steps (0: only at step 0)."""
    max_rounds: int = 500
    """Safety cap on the rounds of one session in one membership view (a roll call takes
    the first; rounds of view v are numbered from v * max_rounds)."""
    offer_timeout: float = 30.0
    """Seconds of silence (nothing at all about the session) from a member a UAV still
    waits for after which the UAV logs it as silent (once per session). It keeps waiting
    and asking: no timeout ends a round or moves a contract (docs/market.md, section 12);
    the world's notice of a loss is what takes a member out."""
    retry_interval: float = 1.0
    """Seconds after which an unanswered market message is sent again (the interval then
    doubles, up to 4 times this)."""
    latency_price: float = 1.0
    """What one step of a POI's wait costs in a UAV's valuations, if more than the reward's
    own time decay (0.25 by default). At 1.0 a step a POI waits weighs as much as a step
    flown, so a UAV with a long tour values more POIs less than an idle UAV does and trades
    spread the work; 0 gives the paper's valuation, the reward alone."""
    makespan_price: float = 5.0
    """What one step of the mission's time is worth to a bidder: a bid adds this much for
    every step by which the move brings the pair's later finish (seller's or bidder's,
    from the seller's announced finish steps) forward, and subtracts it for every step the
    move delays it. 0: bids value the tour alone."""
    rebalance_price: float = 50.0
    """The same, in a session's second stage: once its trades have converged, every member
    offers its contracts again with a step of the pair's later finish worth this much, so
    that work moves off the UAVs that would finish last (0: no second stage)."""
    comm_range: float = 0.0
    """Radio range in cells (straight-line distance between cells, at the tick): a UAV
    trades only with UAVs it hears, in the group the tick's positions put it in, every
    member within range of every other (no relay); 0: unlimited."""

    def __post_init__(self):
        require(self.capital >= 0, 'market.capital', 'must be non-negative')
        require(self.comm_range >= 0, 'market.comm_range', 'must be non-negative (0: unlimited)')
        require(self.min_gain > 0, 'market.min_gain', 'must be positive')
        require(self.period >= 0, 'market.period', 'must be non-negative')
        require(2 <= self.max_rounds <= 100_000, 'market.max_rounds',
                'must be 2 to 100000 (a roll call and a round of trading; auction ids '
                'number the rounds of every view)')
        require(self.offer_timeout > 0, 'market.offer_timeout', 'must be positive')
        require(self.latency_price >= 0, 'market.latency_price', 'must be non-negative')
        require(self.makespan_price >= 0, 'market.makespan_price', 'must be non-negative')
        require(self.rebalance_price >= 0, 'market.rebalance_price', 'must be non-negative')
        require(self.retry_interval > 0, 'market.retry_interval', 'must be positive')


@dataclass(frozen=True)
class UavParams:
    """The UAV node's own parameters."""

    uav_id: int = 0
    planner: str = 'economic'
    table: str = ''
    """The UAV's Q-table (.npz, as `replanner train` writes them)."""
    scenario_file: str = ''
    """A resolved scenario JSON or a config YAML; empty: generate from ``scenario.*``."""
    deal_seed: int = -1
    """Seed of the initial contract deal, the same for every UAV (-1: the scenario seed)."""
    learning: bool = False
    """Keep learning online from the UAV's own moves; the table file is updated after each
    mission (episode), so the next one starts from what this one taught."""
    heartbeat_period: float = 1.0
    """Seconds between liveness heartbeats."""
    discovery_timeout: float = 10.0
    """Seconds to wait for every UAV of the scenario to be discovered before announcing
    this one anyway (the others may start later and join)."""
    faults: str = ''
    """Faults applied to every message this node receives (``loss=P,duplicate=P,
    reorder=P``), for tests of the protocol over ROS."""
    fault_seed: int = 0
    key_file: str = ''
    """This UAV's private key (``replanner keys``); with ``roster_file``, every message is
    signed and every message received must be signed by its sender."""
    roster_file: str = ''
    """The public keys of the world, the operator and every UAV."""
    exit_on_done: bool = False
    stats_file: str = ''
    """Where the node writes, when its mission is over, what it received and sent (by
    topic) and its process's CPU seconds since the mission started (benchmarks)."""

    def __post_init__(self):
        require(self.uav_id >= 0, 'uav_id', 'must be non-negative')
        require(self.planner in PLANNERS, 'planner', f'must be one of {PLANNERS}')
        require(self.heartbeat_period > 0, 'heartbeat_period', 'must be positive')
        require(self.fault_seed >= 0, 'fault_seed', 'must be non-negative')
        parse_faults(self.faults)


@dataclass(frozen=True)
class Settings:
    learning: LearningConfig = field(default_factory=LearningConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    market: MarketConfig = field(default_factory=MarketConfig)

    def to_json(self) -> dict:
        return asdict(self)

    def with_learning(self, **changes) -> 'Settings':
        values = {**asdict(self.learning), **changes}
        return Settings(from_mapping(LearningConfig, values, 'learning'), self.reward,
                        self.market)


SECTIONS = {'learning': LearningConfig, 'reward': RewardConfig, 'market': MarketConfig}
NODE_SECTIONS = {'world': WorldParams, 'uav': UavParams}
"""Sections a shared parameter file may hold for the nodes alone (checked, not used here):
the world's ``world.*``, and the UAV node's own parameters, whose names have no dot."""


def sections(params: dict) -> dict:
    """A ``ros__parameters`` block as {section: {field: value}}: sections nested
    (``world: {rate: 5}``) or dotted (``world.rate: 5``), and the UAV node's dotless names
    (``learning: true``) under ``uav``."""
    out: dict = {}
    for key, value in params.items():
        section, dot, name = str(key).partition('.')
        if not dot and not isinstance(value, dict):
            section, name, value = 'uav', section, value
        body = out.setdefault(section, {})
        if not dot and isinstance(value, dict):
            body.update(value)
        else:
            body[name] = value
    return out


def settings_from_mapping(params: dict, prefix: str = '') -> Settings:
    return _checked(params, prefix)[0]


def _checked(params: dict, prefix: str = '') -> tuple[Settings, dict]:
    """The settings of a parameter block, and its node sections, each checked once."""
    known = {**SECTIONS, **NODE_SECTIONS}
    params = sections(params)
    for key in params:
        if key not in known:
            raise InputError(f'{prefix}{key}', f'unknown section (known: {", ".join(known)})')
    nodes = {name: from_mapping(cls, params.get(name, {}),   # the UAV node's have no section
                                prefix if name == 'uav' else f'{prefix}{name}')
             for name, cls in NODE_SECTIONS.items()}
    parts = {name: from_mapping(cls, params.get(name, {}), f'{prefix}{name}')
             for name, cls in SECTIONS.items()}
    return Settings(**parts), nodes


def load_settings(path=None) -> Settings:
    """Settings from a parameter file, or the defaults when ``path`` is None."""
    if path is None:
        return Settings()
    return settings_from_mapping(ros_parameters(read_yaml(path), path))


def effective_parameters(path=None, overrides=()) -> dict:
    """The parameter file every node of a mission gets: the ``learning``, ``reward`` and
    ``market`` sections in full (the file at ``path`` over the defaults), the ``world`` and
    UAV-node keys given, then each ``NAME:=VALUE`` of ``overrides`` (``world.rate:=5``, or
    a UAV node's ``learning:=true``; values in YAML, as ``ros2 run ... -p`` reads them);
    every key and value is checked. Names are written dotted, one per line."""
    params = sections(ros_parameters(read_yaml(path), path)) if path else {}
    for text in overrides:
        name, assign, value = text.partition(':=')
        require(bool(assign and name), f'param {text}', 'expected NAME:=VALUE')
        section, dot, key = name.partition('.')
        params.setdefault(section if dot else 'uav', {})[key if dot else name] = \
            _ros_value(value, name)
    settings, nodes = _checked(params)
    flat = {f'{section}.{key}': value for section, body in settings.to_json().items()
            for key, value in body.items()}
    for name, checked in nodes.items():   # the keys given, typed as the node declares them
        flat.update({key if name == 'uav' else f'{name}.{key}': getattr(checked, key)
                     for key in params.get(name, {})})
    return {'/**': {'ros__parameters': flat}}


def _ros_value(text: str, name: str):
    """A ``-p`` value as ROS reads it: YAML, where ``1e3`` is a number too."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise InputError(f'param {name}', f'not a YAML value: {text!r}') from None
    if isinstance(value, str) and re.fullmatch(r'[+-]?(\d+\.?\d*|\.\d+)[eE][+-]?\d+', value):
        return float(value)   # YAML 1.1 wants a dot in the mantissa; ROS does not
    return value
