"""The world node: wiring between the shared topics and a :class:`WorldController`, and
the views (map, markers, paths, state, result) for the ROS tools.

Every message received goes to the controller with the time, every message it returns is
published; a timer polls it (ticks sent again, UAVs lost, the next step). The world only
listens to the market (counts, sessions, and the holdings audit); nothing in the market
depends on it. At the end it writes ``result.json``, ``timing.json`` and ``result.png``.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import OccupancyGrid, Path as PathMsg
from rclpy.node import Node
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from replanner_msgs_py import qos
from replanner_msgs_py.faults import parse_faults
from replanner_msgs_py.messages import MARKET_TOPICS
from replanner_msgs_py.schema import require
from replanner_msgs_py.ros import (QOS_OF_TOPIC, SIGNED_PARAMETERS, MessageLink,
                                   declare_dataclass, descriptor, load_keys, log_events,
                                   message_definition, offered_qos, overrides,
                                   refuse_parameter_changes, refuse_undeclared, run_node,
                                   type_name, watch_dataclass)

from .controller import WorldController, WorldParams
from .fields import Staged, write_json
from .recording import Recorder
from .reward import RewardConfig
from .scenario import ScenarioConfig, generate, load_scenario

LOOP_PERIOD = 0.02
STATUS_PERIOD = 1.0
"""Seconds between two world/state messages while no step is made (the operator reads the
epoch from them)."""


class Recording:
    """``world.record``: every message the world node sends and hears, on its topic with
    its ROS 2 type, stamped with the node's clock, into a staged MCAP file that the end of
    the mission renames into place."""

    def __init__(self, path: str, clock):
        self._staged = Staged(path)
        self._handle = open(self._staged.tmp, 'wb')
        self._recorder = Recorder(self._handle)
        self._clock = clock
        self._qos: dict[str, str] = {}
        """Each topic's offered QoS as recorded (written once, with its channel)."""
        self.path = self._staged.path

    def add(self, topic: str, message, qos=None) -> None:
        """A message sent or heard on ``topic``, offered with ``qos`` (default: the
        swarm's profile of the topic)."""
        name = type_name(type(message))
        if topic not in self._qos:
            profile = QOS_OF_TOPIC.get(topic.lstrip('/')) if qos is None else qos
            self._qos[topic] = offered_qos(profile) if profile is not None else ''
        self._recorder.record_message(topic, name, message_definition(name), message,
                                      self._clock.now().nanoseconds, self._qos[topic])

    def close(self) -> None:
        self._recorder.finish()
        self._handle.close()
        self._staged.commit()

    def abandon(self) -> None:
        """The node ends before its mission: no recording, rather than half of one."""
        self._handle.close()
        self._staged.abandon()


class WorldNode(Node):
    def __init__(self, **kwargs):
        super().__init__('world', **kwargs)
        # A signed world takes no parameter change (see refuse_parameter_changes below), and
        # its parameters say so.
        signed = bool(overrides(self).get('world.key_file'))
        live = () if signed else WorldParams.LIVE
        self.params = declare_dataclass(self, 'world', WorldParams, live)
        watch_dataclass(self, 'world', lambda: self.params, self._set_params)
        self.scenario = load_scenario(self.params.scenario_file) if self.params.scenario_file \
            else generate(declare_dataclass(self, 'scenario', ScenarioConfig))
        reward = declare_dataclass(self, 'reward', RewardConfig)
        gamma = float(self.declare_parameter('learning.gamma', 0.95, descriptor()).value)
        comm_range = float(self.declare_parameter('market.comm_range', 0.0, descriptor()).value)
        require(comm_range >= 0, 'market.comm_range', 'must be non-negative (0: unlimited)')
        refuse_undeclared(self, ('world', 'reward') if self.params.scenario_file
                          else ('world', 'reward', 'scenario'))
        # Epochs from the clock: a restarted world never reuses one.
        self.controller = WorldController(self.scenario, reward, gamma, self.params,
                                          time.monotonic(), epoch=time.time_ns() // 10**9,
                                          comm_range=comm_range)
        self.link = MessageLink(self, {'world/tick'}, {'world/action', 'world/control'}
                                | MARKET_TOPICS | {'market/heartbeat'},
                                self._on_envelope, parse_faults(self.params.faults),
                                self.params.fault_seed,
                                load_keys(self.params.key_file, self.params.roster_file,
                                          'world.key_file'), depth=qos.AUDIT_DEPTH)
        if self.link.roster is None:
            self.get_logger().warning('messages are not signed: anyone on this ROS domain '
                                      'can forge them (give world.key_file and '
                                      'world.roster_file)')
        self.recording = Recording(self.params.record, self.get_clock()) \
            if self.params.record else None
        if self.recording is not None:
            self.link.tap = self.recording.add
        refuse_parameter_changes(self, SIGNED_PARAMETERS if signed else '',
                                 [f'world.{name}' for name in live])
        self.map_pub = self.create_publisher(OccupancyGrid, 'map', qos.STATIC)
        self.result_pub = self.create_publisher(String, 'world/result', qos.STATIC)
        self.state_pub = self.create_publisher(String, 'world/state', qos.STATE)
        self.marker_pub = self.create_publisher(MarkerArray, 'world/markers', qos.STATE)
        self.path_pubs = [self.create_publisher(PathMsg, f'uav_{u}/path', qos.STATE)
                          for u in range(self.scenario.n_uavs)]
        self.create_service(Trigger, 'world/start', self._start_service)
        self.create_service(Trigger, 'world/reset', self._reset_service)
        self._shown = 0
        self._written = 0
        self._cpu_epoch, self._cpu_start = None, time.process_time()
        """The CPU clock when this epoch's mission started (timing.json)."""
        self._stamped_epoch, self._step_stamps = None, []
        self._publish(self.map_pub, self._occupancy())
        self.create_timer(LOOP_PERIOD, self._loop)
        self.create_timer(STATUS_PERIOD, self._publish_status)

    @property
    def referee(self):
        return self.controller.referee

    @property
    def finished(self) -> bool:
        return self.controller.finished

    @property
    def result(self) -> dict | None:
        return self.controller.result

    # -- wiring ------------------------------------------------------------------------------

    def _on_envelope(self, envelope) -> None:
        self._send(self.controller.receive(envelope, time.monotonic()))

    def _loop(self) -> None:
        now = time.monotonic()
        self.link.release(now)
        if self.controller.running or not self.controller.finished:
            self._send(self.controller.poll(now))

    def _send(self, messages) -> None:
        c = self.controller
        self.link.epoch = c.epoch
        if c.running and self._cpu_epoch != c.epoch:
            self._cpu_epoch, self._cpu_start = c.epoch, time.process_time()
        if c.steps_done > self._shown:
            self._shown = c.steps_done
            self._publish_views()
        for message in messages:
            self.link.publish(message)
        log_events(self.get_logger(), c.events)
        if c.finished and c.epoch != self._written:
            self._written = c.epoch
            self._finish()

    def _publish(self, publisher, message) -> None:
        publisher.publish(message)
        if self.recording is not None:
            self.recording.add(publisher.topic_name, message, publisher.qos_profile)

    def _close_recording(self) -> None:
        """The first mission is over: its recording goes into place."""
        if self.recording is not None:
            self.link.tap, recording, self.recording = None, self.recording, None
            recording.close()
            self.get_logger().info(f'mission recorded in {recording.path}')

    def destroy_node(self):
        if self.recording is not None:
            self.recording.abandon()
            self.recording = None
        return super().destroy_node()

    def _set_params(self, params: WorldParams) -> None:
        self.params = self.controller.params = params
        self.get_logger().info(f'parameters now: rate {params.rate}, tick_resend '
                               f'{params.tick_resend}, lost_after {params.lost_after}')

    def _start_service(self, request, response):
        if self._refuse_unsigned(response):
            return response
        response.success = self.controller.start(time.monotonic())
        response.message = 'started' if response.success else 'already running or done'
        return response

    def _reset_service(self, request, response):
        if self._refuse_unsigned(response):
            return response
        self.controller.reset(time.monotonic())
        response.success, response.message = True, 'reset'
        return response

    def _refuse_unsigned(self, response) -> bool:
        """A service call carries no signature: a signed world takes its commands only from
        the operator's signed control messages."""
        if self.link.roster is None:
            return False
        response.success = False
        response.message = ('this mission is signed: start or reset it with a control '
                            'message signed by the operator (scripts/control.sh)')
        return True

    def _publish_status(self) -> None:
        c = self.controller
        tick = c.referee.tick()
        self._publish(self.state_pub, String(data=json.dumps({
            'epoch': c.epoch, 'running': c.running, 'finished': c.finished,
            'heard': sorted(c.last_heard), 'step': tick.step, 'cells': tick.cells, 'alive': tick.alive,
            'remaining': tick.remaining, 'rewards': c.referee.rewards.round(3).tolist(),
            'dropped': dict(sorted((self.link.rejected + c.dropped).items()))})))

    def _finish(self) -> None:
        result, timing = self.controller.result, self.controller.timing()
        timing['world_cpu_seconds'] = round(time.process_time() - self._cpu_start, 3)
        timing['world_received'] = sum(self.link.received.values())
        self.timing = timing
        if self.params.out_dir:
            from .plot import plot_result
            out = Path(self.params.out_dir)
            write_json(out / 'result.json', result)
            write_json(out / 'timing.json', timing)
            plot_result(result, out / 'result.png')
        self._publish(self.result_pub, String(data=json.dumps(result)))
        self._close_recording()
        self.get_logger().info(f"mission over at step {result['steps']}: GC {result['gc']}% "
                               f"TTR {result['ttr']} DT {result['dt']}")

    # -- views ---------------------------------------------------------------------------------

    def _occupancy(self) -> OccupancyGrid:
        s = self.scenario
        grid = OccupancyGrid()
        grid.header = self._header()
        grid.info.map_load_time = grid.header.stamp
        grid.info.resolution = 1.0
        grid.info.width, grid.info.height = s.width, s.length
        grid.info.origin.position.x = grid.info.origin.position.y = -0.5
        cells = [0] * (s.width * s.length)
        for x, y in s.no_fly_zones:
            cells[y * s.width + x] = 100
        grid.data = cells
        return grid

    def _header(self, stamp=None) -> Header:
        """A ``map`` frame header stamped with ``stamp``, or now on the node's clock."""
        return Header(frame_id='map', stamp=self.get_clock().now().to_msg() if stamp is None
                      else stamp)

    def _publish_views(self) -> None:
        self._publish_status()
        if self._stamped_epoch != self.controller.epoch:
            self._stamped_epoch, self._step_stamps = self.controller.epoch, []
        header = self._header()
        steps = max(len(path) for path in self.referee.world.paths)
        self._step_stamps += [header.stamp] * (steps - len(self._step_stamps))
        self._publish(self.marker_pub, self._markers(self.referee.tick(), header))
        for uav, pub in enumerate(self.path_pubs):
            self._publish(pub, self._path(uav, header))

    def _markers(self, tick, header: Header) -> MarkerArray:
        markers = MarkerArray()
        nfz = _marker(header, 'nfz', 0, Marker.CUBE_LIST, 0, 0, (0.5, 0.5, 0.5))
        nfz.points = [Point(x=float(x), y=float(y)) for x, y in self.scenario.no_fly_zones]
        markers.markers.append(nfz)
        for j, cell in enumerate(self.scenario.board_cells(tick.step)):
            if not cell:
                continue    # not there yet
            (x, y), done = cell, tick.remaining[j] == 0
            markers.markers.append(_marker(header, 'pois', j, Marker.SPHERE, x, y,
                                           (0.2, 0.8, 0.2) if done else (1.0, 0.8, 0.0)))
        for u, (x, y) in enumerate(tick.cells):
            markers.markers.append(_marker(header, 'uavs', u, Marker.CUBE, x, y,
                                           (0.1, 0.3, 1.0) if tick.alive[u] else (0.4, 0.4, 0.4)))
        return markers

    def _path(self, uav: int, header: Header) -> PathMsg:
        """UAV ``uav``'s path, each pose stamped with the time the world made its step."""
        path = PathMsg(header=header)
        grid = self.scenario.grid
        for step, cell in enumerate(self.referee.world.paths[uav]):
            pose = PoseStamped(header=self._header(self._step_stamps[step]))
            pose.pose.position.x, pose.pose.position.y = map(float, grid.cell(cell))
            path.poses.append(pose)
        return path


def _marker(header: Header, ns: str, ident: int, kind: int, x: int, y: int, rgb) -> Marker:
    marker = Marker(header=header)
    marker.ns, marker.id, marker.type, marker.action = ns, ident, kind, Marker.ADD
    marker.pose.position.x, marker.pose.position.y = float(x), float(y)
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = 0.8
    marker.color.r, marker.color.g, marker.color.b = rgb
    marker.color.a = 1.0
    return marker


def main(args=None) -> None:
    run_node(WorldNode, 'world_node', args)
