"""The world node: ticks the mission in lock-step, simulates it, measures it, shows it.

Each tick it publishes the world's state on ``world/tick``, waits for every live UAV's
report on ``world/action`` and steps the :class:`~replanner_world.referee.Referee`. A UAV
whose heartbeats stop is lost: it stops, and the others are told through the tick. The
world only listens to the market (counts, sessions, and the holdings audit); nothing in the
market depends on it. At the end it writes ``result.json`` and ``result.png``.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import OccupancyGrid, Path as PathMsg
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from replanner_msgs_py import qos
from replanner_msgs_py.messages import Ack, ActionReport, Announce, Award, Heartbeat
from replanner_msgs_py.ros import MessageLink, declare_dataclass, run_node
from replanner_msgs_py.schema import InputError, require

from .fields import write_json
from .referee import Referee
from .reward import RewardConfig
from .rules import N_ACTIONS
from .scenario import ScenarioConfig, generate, load_scenario

TICK_RESEND = 1.0
"""Seconds after which the world publishes the current tick again to UAVs yet to answer."""

MARKET_TOPICS = {'market/auction', 'market/offer', 'market/award', 'market/ack',
                 'market/heartbeat'}


@dataclass(frozen=True)
class WorldParams:
    """The world node's own parameters (the ``world`` block of a parameter file)."""

    scenario_file: str = ''
    """A resolved scenario JSON or a config YAML; empty: generate from ``scenario.*``."""
    planner: str = 'economic'
    """Name written into the result (the UAVs fly their own planner)."""
    out_dir: str = ''
    """Where result.json and result.png go at the end (empty: nowhere)."""
    rate: float = 0.0
    """Ticks per second at most; 0 runs lock-step as fast as the UAVs answer."""
    lost_after: float = 5.0
    """Seconds without a heartbeat after which a UAV is lost (generous: 20 UAV processes on
    two cores can be slow to answer, and a lost UAV never comes back)."""
    autostart: bool = True
    """Start once every UAV has sent a heartbeat (else wait for the start service)."""
    start_timeout: float = 300.0
    """With autostart, start anyway after this many seconds; UAVs not heard by then are
    lost from step 0."""
    exit_on_done: bool = False
    """Shut the node down when the mission is over (scripts use this)."""

    def __post_init__(self):
        require(self.rate >= 0, 'world.rate', 'must be non-negative')
        require(self.lost_after > 0, 'world.lost_after', 'must be positive')
        require(self.start_timeout > 0, 'world.start_timeout', 'must be positive')


class WorldNode(Node):
    def __init__(self, **kwargs):
        super().__init__('world', **kwargs)
        self.params = declare_dataclass(self, 'world', WorldParams)
        self.scenario = load_scenario(self.params.scenario_file) if self.params.scenario_file \
            else generate(declare_dataclass(self, 'scenario', ScenarioConfig))
        self.reward = declare_dataclass(self, 'reward', RewardConfig)
        self.gamma = float(self.declare_parameter('learning.gamma', 0.95).value)
        self.link = MessageLink(self, {'world/tick'}, {'world/action'} | MARKET_TOPICS,
                                self._on_message)
        self.map_pub = self.create_publisher(OccupancyGrid, 'map', qos.STATIC)
        self.result_pub = self.create_publisher(String, 'world/result', qos.STATIC)
        self.state_pub = self.create_publisher(String, 'world/state', qos.STATE)
        self.marker_pub = self.create_publisher(MarkerArray, 'world/markers', qos.STATE)
        self.path_pubs = [self.create_publisher(PathMsg, f'uav_{u}/path', qos.STATE)
                          for u in range(self.scenario.n_uavs)]
        self.create_service(Trigger, 'world/start', self._start_service)
        self.create_service(Trigger, 'world/reset', self._reset_service)
        self._reset()
        self.map_pub.publish(self._occupancy())
        self.create_timer(0.02, self._loop)   # reports also drive the loop directly

    # -- mission control ---------------------------------------------------------------------

    def _reset(self) -> None:
        self.referee = Referee(self.scenario, self.reward, self.gamma, self.params.planner)
        self.reports: dict[int, ActionReport] = {}
        self.last_heard: dict[int, float] = {}
        self.running = False
        self.finished = False
        self.created = time.monotonic()
        self.next_tick_at = 0.0
        self.started_at = 0.0
        self.tick_sent_at = 0.0
        self.joining: set[int] = set()
        self.auction_opened: dict[str, float] = {}
        self.auction_latency: list[float] = []

    def _start_service(self, request, response):
        response.success = not self.running and not self.finished
        response.message = 'started' if response.success else 'already running or done'
        if response.success:
            self._begin()
        return response

    def _reset_service(self, request, response):
        self._reset()
        response.success, response.message = True, 'reset'
        return response

    def _begin(self) -> None:
        self.running = True
        self.started_at = time.monotonic()
        for uav in range(self.scenario.n_uavs):
            if uav not in self.last_heard:
                self.get_logger().warning(f'UAV {uav} never appeared: lost from the start')
                self.referee.lose(uav)
        self._publish_tick()

    def _loop(self) -> None:
        now = time.monotonic()
        if not self.running:
            present = len(self.last_heard) == self.scenario.n_uavs \
                and self.link.matched('world/tick') >= self.scenario.n_uavs
            waited = now - self.created > self.params.start_timeout and self.last_heard
            if self.params.autostart and not self.finished and (present or waited):
                self._begin()
            return
        self._lose_silent(now)
        live = {u for u in range(self.scenario.n_uavs) if self.referee.world.alive[u]}
        if live - set(self.reports):
            if now - self.tick_sent_at > TICK_RESEND:   # a UAV may have missed it
                self._publish_tick()
            return
        if now < self.next_tick_at:
            return
        breaches = len(self.referee.breaches)
        self.referee.apply({u: r for u, r in self.reports.items() if u in live})
        self.reports = {}
        for breach in self.referee.breaches[breaches:]:
            self.get_logger().error(f'market audit: {breach}')
        self._publish_views()
        if self.referee.done:
            self._finish()
            return
        for uav in sorted(self.joining):
            self.get_logger().info(f'UAV {uav} joins at step {self.referee.step}')
            self.referee.revive(uav)
        self.joining.clear()
        if self.params.rate > 0:
            self.next_tick_at = now + 1.0 / self.params.rate
        self._publish_tick()

    def _lose_silent(self, now: float) -> None:
        for uav, heard in self.last_heard.items():
            if self.referee.world.alive[uav] and now - heard > self.params.lost_after:
                self.get_logger().warning(f'UAV {uav} is silent: lost at step '
                                          f'{self.referee.step}')
                self.referee.lose(uav)
                self.reports.pop(uav, None)
                self.link.publish(self.referee.tick())  # the others learn it at once

    def _publish_tick(self) -> None:
        self.tick_sent_at = time.monotonic()
        tick = self.referee.tick()
        self.referee.audit.session_peers(tick.step, sum(tick.alive))
        self.link.publish(tick)

    # -- what the world hears ----------------------------------------------------------------

    def _on_message(self, message) -> None:
        if isinstance(message, Heartbeat):
            self._check_uav(message.uav)
            self.last_heard[message.uav] = time.monotonic()
            if self.running and message.step < 0 and not self.referee.world.alive[message.uav]:
                self.joining.add(message.uav)   # it joins with the next tick
        elif isinstance(message, ActionReport):
            self._on_report(message)
        if not isinstance(message, ActionReport):
            self.referee.hear(message)
        if isinstance(message, Announce):
            self._check_uav(message.seller)
            if message.contract is not None:
                self.auction_opened[message.auction] = time.monotonic()
        self._time_auction(message)

    def _time_auction(self, message) -> None:
        """An auction round lasts from its announcement to the award without a sale, or to
        the winner's acknowledgement."""
        closes = (isinstance(message, Award) and message.winner is None) or \
            isinstance(message, Ack)
        opened = self.auction_opened.pop(message.auction, None) if closes else None
        if opened is not None:
            self.auction_latency.append(time.monotonic() - opened)

    def _check_uav(self, uav: int) -> None:
        if not 0 <= uav < self.scenario.n_uavs:
            raise InputError('uav', f'no UAV {uav} in this scenario')

    def _on_report(self, report: ActionReport) -> None:
        self._check_uav(report.uav)
        require(0 <= report.action < N_ACTIONS, 'action', f'no action {report.action}')
        require(-1 <= report.target < self.scenario.n_pois, 'target', 'no such POI')
        for poi in report.goals:
            require(0 <= poi < self.scenario.n_pois, 'goals', f'no POI {poi}')
        self.last_heard[report.uav] = time.monotonic()
        if self.running and report.step == self.referee.step:
            self.reports[report.uav] = report
            self._loop()

    # -- the end ------------------------------------------------------------------------------

    def _finish(self) -> None:
        self.running = False
        self.finished = True
        result = self.result = self.referee.result()
        self.timing = self._timing()
        if self.params.out_dir:
            from .plot import plot_result
            out = Path(self.params.out_dir)
            write_json(out / 'result.json', result)
            write_json(out / 'timing.json', self.timing)
            plot_result(result, out / 'result.png')
        self.result_pub.publish(String(data=json.dumps(result)))
        self.get_logger().info(f"mission over at step {result['steps']}: GC {result['gc']}% "
                               f"TTR {result['ttr']} DT {result['dt']}")
        self.link.publish(self.referee.tick())   # done=True: the UAVs may stop

    def _timing(self) -> dict:
        """Wall-clock figures of the mission, kept out of the (reproducible) result."""
        seconds = time.monotonic() - self.started_at
        latency = sorted(self.auction_latency)
        return {'uavs': self.scenario.n_uavs, 'steps': self.referee.step,
                'wall_seconds': round(seconds, 3),
                'ticks_per_second': round(self.referee.step / seconds, 2) if seconds else None,
                'auction_rounds': len(latency),
                'auction_round_ms_median': _quantile_ms(latency, 0.5),
                'auction_round_ms_p95': _quantile_ms(latency, 0.95)}

    # -- views ---------------------------------------------------------------------------------

    def _occupancy(self) -> OccupancyGrid:
        s = self.scenario
        grid = OccupancyGrid()
        grid.header.frame_id = 'map'
        grid.info.resolution = 1.0
        grid.info.width, grid.info.height = s.width, s.length
        grid.info.origin.position.x = grid.info.origin.position.y = -0.5
        cells = [0] * (s.width * s.length)
        for x, y in s.no_fly_zones:
            cells[y * s.width + x] = 100
        grid.data = cells
        return grid

    def _publish_views(self) -> None:
        tick = self.referee.tick()
        self.state_pub.publish(String(data=json.dumps({
            'step': tick.step, 'cells': tick.cells, 'alive': tick.alive,
            'remaining': tick.remaining, 'rewards': self.referee.rewards.round(3).tolist()})))
        self.marker_pub.publish(self._markers(tick))
        for uav, pub in enumerate(self.path_pubs):
            pub.publish(self._path(uav))

    def _markers(self, tick) -> MarkerArray:
        markers = MarkerArray()
        nfz = _marker('nfz', 0, Marker.CUBE_LIST, 0, 0, (0.5, 0.5, 0.5))
        nfz.points = [Point(x=float(x), y=float(y)) for x, y in self.scenario.no_fly_zones]
        markers.markers.append(nfz)
        for j, (x, y) in enumerate(self.scenario.pois):
            done = tick.remaining[j] == 0
            markers.markers.append(_marker('pois', j, Marker.SPHERE, x, y,
                                           (0.2, 0.8, 0.2) if done else (1.0, 0.8, 0.0)))
        for u, (x, y) in enumerate(tick.cells):
            markers.markers.append(_marker('uavs', u, Marker.CUBE, x, y,
                                           (0.1, 0.3, 1.0) if tick.alive[u] else (0.4, 0.4, 0.4)))
        return markers

    def _path(self, uav: int) -> PathMsg:
        path = PathMsg()
        path.header.frame_id = 'map'
        grid = self.scenario.grid
        for cell in self.referee.world.paths[uav]:
            pose = PoseStamped()
            pose.header.frame_id = 'map'
            pose.pose.position.x, pose.pose.position.y = map(float, grid.cell(cell))
            path.poses.append(pose)
        return path


def _quantile_ms(ordered: list[float], q: float) -> float | None:
    if not ordered:
        return None
    return round(ordered[min(int(q * len(ordered)), len(ordered) - 1)] * 1e3, 3)


def _marker(ns: str, ident: int, kind: int, x: int, y: int, rgb) -> Marker:
    marker = Marker()
    marker.header.frame_id = 'map'
    marker.ns, marker.id, marker.type, marker.action = ns, ident, kind, Marker.ADD
    marker.pose.position.x, marker.pose.position.y = float(x), float(y)
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = 0.8
    marker.color.r, marker.color.g, marker.color.b = rgb
    marker.color.a = 1.0
    return marker


def main(args=None) -> None:
    run_node(WorldNode, 'world_node', args)
