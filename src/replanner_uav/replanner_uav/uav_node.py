"""One UAV as a ROS 2 node: its own table, wallet and market agent, on shared topics.

On each ``world/tick`` the UAV observes the world; when a market session is due it trades
with the live UAVs over ``market/*`` until the session ends; then it reports its move on
``world/action``. It sends a heartbeat with its holdings once a second, and always
right before it reports (then marked settled, for the world's audit).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from rclpy.node import Node

from replanner_msgs_py.messages import Heartbeat, Tick
from replanner_msgs_py.ros import MessageLink, declare_dataclass, run_node
from replanner_msgs_py.schema import InputError, require
from replanner_world.scenario import ScenarioConfig, generate, load_scenario

from replanner_world.reward import RewardConfig

from .config import LearningConfig, MarketConfig, Settings
from .market import initial_deal
from .learning import OnlineLearner
from .qtable import QTable
from .uav import PLANNERS, UavBrain

MARKET_TOPICS = {'market/auction', 'market/offer', 'market/award', 'market/ack'}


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
    """Seconds between liveness heartbeats (every UAV hears every other: keep it slow)."""
    discovery_timeout: float = 10.0
    """Seconds to wait for every UAV of the scenario to be discovered before announcing
    this one anyway (the others may start later and join)."""
    exit_on_done: bool = False

    def __post_init__(self):
        require(self.uav_id >= 0, 'uav_id', 'must be non-negative')
        require(self.planner in PLANNERS, 'planner', f'must be one of {PLANNERS}')
        require(bool(self.table), 'table', 'give the path of the UAV\'s Q-table')
        require(self.heartbeat_period > 0, 'heartbeat_period', 'must be positive')


class UavNode(Node):
    def __init__(self, name: str = 'uav', **kwargs):
        super().__init__(name, **kwargs)
        self.params = p = declare_dataclass(self, '', UavParams)
        self.scenario = load_scenario(p.scenario_file) if p.scenario_file \
            else generate(declare_dataclass(self, 'scenario', ScenarioConfig))
        require(p.uav_id < self.scenario.n_uavs, 'uav_id', 'no such UAV in the scenario')
        self.settings = Settings(declare_dataclass(self, 'learning', LearningConfig),
                                 declare_dataclass(self, 'reward', RewardConfig),
                                 declare_dataclass(self, 'market', MarketConfig))
        self.table = QTable.load(p.table, self.scenario, p.uav_id)
        self.learner = OnlineLearner(p.uav_id, self.table.values, self.scenario,
                                     self.settings) if p.learning else None
        self.link = MessageLink(self, MARKET_TOPICS | {'world/action', 'market/heartbeat'},
                                MARKET_TOPICS | {'world/tick', 'market/heartbeat'},
                                self._on_message)
        self._ready = False
        self._created = time.monotonic()
        self._new_episode()
        self.create_timer(0.05, self._poll)   # deadlines; messages drive the rest
        self.create_timer(p.heartbeat_period, self._heartbeat)

    def _new_episode(self) -> None:
        """A fresh brain on the (possibly further learned) table, before the first tick."""
        self.brain = UavBrain(self.params.uav_id, self.scenario, self.table.values,
                              self.params.planner, self.settings, self.link)
        self.tick: Tick | None = None
        self.alive_seen: tuple[bool, ...] | None = None
        self.peer_holdings: dict[int, tuple[int, ...]] = {}
        """The contracts each UAV held by its last settled heartbeat."""
        self.answered = -1
        self.last_action: int | None = None
        self.finished = False

    def _join(self, tick: Tick) -> None:
        """The first tick this UAV flies in. From step 0 it takes its share of the initial
        deal (every UAV computes the same); joining later (or after a restart) it starts
        with an empty wallet, since its share went to the others, and buys in."""
        if self.brain.market is None or tick.step > 0:
            return
        p = self.params
        seed = self.scenario.seed if p.deal_seed < 0 else p.deal_seed
        deal = initial_deal(self.scenario.redundancy, range(self.scenario.n_uavs), seed)
        self.brain.deal(deal[p.uav_id])
        # Until their heartbeats say otherwise, the others hold their deal; a UAV absent at
        # step 0 is lost from the start, and its share is auctioned like any lost UAV's.
        for uav, held in deal.items():
            if uav != p.uav_id:
                self.peer_holdings.setdefault(uav, tuple(sorted(held)))
        self.alive_seen = tuple([True] * self.scenario.n_uavs)

    def _left_out(self) -> None:
        """The world counts this UAV as lost (it was slow, or restarted): its contracts are
        being re-auctioned by the others, so it lets them go and rejoins empty-handed."""
        if self.alive_seen is not None:
            self.get_logger().warning('the world counts this UAV as lost; rejoining empty')
        self.brain.wallet.contracts.clear()
        self.brain.tour.order.clear()
        if self.brain.market is not None:
            self.brain.market.orphans.clear()
        self.alive_seen = None

    def _end_episode(self) -> None:
        self.finished = True
        if self.learner is not None and self.learner.transitions:
            self.table.meta['online_episodes'] = self.table.meta.get('online_episodes', 0) + 1
            self.table.save(self.params.table)
            self.get_logger().info(f'learned from {self.learner.transitions} moves; '
                                   f'table saved to {self.params.table}')
            self.learner.transitions = 0

    def _on_message(self, message) -> None:
        if isinstance(message, Tick):
            self._on_tick(message)
        elif isinstance(message, Heartbeat):
            self._on_heartbeat(message)
        elif self.brain.market is not None:
            self.brain.market.on_message(message, time.monotonic())
        self._poll()

    def _check_tick(self, tick: Tick) -> None:
        s = self.scenario
        for name in ('cells', 'alive', 'visited', 'idle'):
            require(len(getattr(tick, name)) == s.n_uavs, f'tick.{name}', 'not one per UAV')
        require(len(tick.remaining) == s.n_pois, 'tick.remaining', 'not one per POI')
        require(tick.step >= 0, 'tick.step', 'negative')
        for x, y in tick.cells:
            require(0 <= x < s.width and 0 <= y < s.length, 'tick.cells', 'off the grid')
        for pois in tick.visited:
            require(all(0 <= p < s.n_pois for p in pois), 'tick.visited', 'no such POI')

    def _on_tick(self, tick: Tick) -> None:
        self._check_tick(tick)
        if tick.done:
            if not self.finished:
                self._learn(tick)
                self._end_episode()
            return
        if self.finished or (self.tick is not None and tick.step < self.tick.step):
            self._new_episode()          # the world was reset: the next mission begins
        if tick.step <= self.answered or (self.tick is not None and tick.step == self.tick.step):
            if self.tick is not None and tick.step == self.tick.step:
                self.tick = tick   # the same step again: a UAV was lost meanwhile
                if not tick.alive[self.brain.uav]:
                    self._left_out()
            return
        self._learn(tick)
        self.tick = tick
        if not tick.alive[self.brain.uav]:
            self._left_out()
            return
        joining = self.alive_seen is None
        if joining:
            self._join(tick)
        self.brain.observe_tick(tick)
        changed = self._track_peers(tick) or joining
        if self.brain.market_due(tick.step) or (changed and self.brain.market is not None):
            self.brain.prepare_market()
            peers = [u for u, alive in enumerate(tick.alive) if alive]
            self.brain.market.begin(tick.step, peers, time.monotonic())

    def _on_heartbeat(self, beat: Heartbeat) -> None:
        if not 0 <= beat.uav < self.scenario.n_uavs:
            raise InputError('heartbeat.uav', f'no UAV {beat.uav}')
        for contract in beat.contracts:
            if not 0 <= contract < len(self.scenario.contract_pois):
                raise InputError('heartbeat.contracts', f'no contract {contract}')
        if not beat.trading and beat.step >= 0 and beat.uav != self.brain.uav:
            self.peer_holdings[beat.uav] = beat.contracts

    def _learn(self, tick: Tick) -> None:
        before = self.tick
        if self.learner is None or before is None or self.last_action is None \
                or tick.step != before.step + 1 or not before.alive[self.brain.uav]:
            return
        self.learner.learn(before, self.last_action, tick)
        self.brain.forget_legs()

    def _track_peers(self, tick: Tick) -> bool:
        """Did the set of live UAVs change since the last tick (a session is then due)?
        UAVs lost meanwhile: the lowest-id live UAV auctions their contracts (as their last
        settled heartbeats list them) in that session."""
        seen, self.alive_seen = self.alive_seen, tick.alive
        lost = [u for u, was in enumerate(seen or ()) if was and not tick.alive[u]]
        live = [u for u, alive in enumerate(tick.alive) if alive]
        changed = seen != tick.alive
        if not lost or self.brain.market is None or live[0] != self.brain.uav:
            return changed
        me = self.brain.uav
        held = set(self.brain.wallet.contracts) | {
            c for u in live if u != me for c in self.peer_holdings.get(u, ())}
        pois = self.scenario.contract_pois
        orphans = {c: pois[c] for u in lost for c in self.peer_holdings.get(u, ())
                   if c not in held}
        self.brain.market.take_orphans(orphans)
        self.get_logger().info(f'auctioning contracts {sorted(orphans)} of lost UAVs {lost}')
        return changed

    def _poll(self) -> None:
        """Answer the pending tick once no market session holds the UAV back."""
        market = self.brain.market
        if market is not None:
            before = market.timeouts
            market.tick(time.monotonic())
            if market.timeouts > before:
                self.get_logger().warning(f'market deadline passed in {market.session.auction}'
                                          ' (a peer is slow or gone)')
        tick = self.tick
        if tick is None or tick.step <= self.answered or not tick.alive[self.brain.uav]:
            return
        if market is not None and market.active:
            return
        self._heartbeat(settled=True)
        report = self.brain.report(tick)
        self.link.publish(report)
        self.last_action = report.action
        self.answered = tick.step

    def _discovered(self) -> bool:
        """Every UAV and the world hear this UAV's market topics (DDS discovery takes a
        moment; a message published before it completes would reach only some peers)."""
        if self._ready:
            return True
        if time.monotonic() - self._created > self.params.discovery_timeout:
            self._ready = self.link.matched('world/action') >= 1
            return self._ready
        everyone = self.scenario.n_uavs + 1
        topics = MARKET_TOPICS | {'market/heartbeat'}
        self._ready = all(self.link.matched(t) >= everyone for t in topics) \
            and all(self.count_publishers(t) >= self.scenario.n_uavs for t in topics) \
            and self.link.matched('world/action') >= 1
        return self._ready

    def _heartbeat(self, settled: bool = False) -> None:
        if not self._discovered():
            return   # the world starts the mission once it has heard every UAV
        market = self.brain.market
        trading = not settled and market is not None and market.active
        # Step -1: not flying (yet, or again): the world may let this UAV join.
        flying = self.tick is not None and self.alive_seen is not None
        self.link.publish(self.brain.heartbeat(self.tick.step if flying else -1, trading))


def main(args=None) -> None:
    run_node(UavNode, 'uav_node', args)
