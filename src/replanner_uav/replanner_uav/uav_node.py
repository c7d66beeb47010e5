"""One UAV as a ROS 2 node: wiring between the shared topics and a :class:`UavAgent`.

Every message received goes to the agent with the time, every message the agent returns is
published; a timer polls the agent for its deadlines, re-sends and heartbeats. The node
itself only waits for DDS discovery before it speaks, logs what the agent reports, and
saves the table after a mission flown with online learning.
"""
from __future__ import annotations

import os
import re
import sys
import time

from rclpy.node import Node

from replanner_msgs_py.faults import parse_faults
from replanner_msgs_py.messages import MARKET_TOPICS
from replanner_msgs_py.ros import (SIGNED_PARAMETERS, MessageLink, declare_dataclass,
                                   load_keys, log_events, refuse_parameter_changes,
                                   refuse_undeclared, run_nodes)
from replanner_msgs_py.schema import InputError, require
from replanner_world.fields import write_json
from replanner_world.reward import RewardConfig
from replanner_world.scenario import ScenarioConfig, generate, load_scenario

from .agent import UavAgent
from .config import LearningConfig, MarketConfig, Settings, UavParams
from .learning import OnlineLearner
from .qtable import QTable

POLL_PERIOD = 0.05
"""Seconds between two polls of the agent (market re-sends and deadlines, heartbeats)."""


class UavNode(Node):
    def __init__(self, name: str = 'uav', **kwargs):
        super().__init__(name, **kwargs)
        self.params = p = declare_dataclass(self, '', UavParams)
        require(bool(p.table), 'table', 'give the path of the UAV\'s Q-table')
        self.scenario = load_scenario(p.scenario_file) if p.scenario_file \
            else generate(declare_dataclass(self, 'scenario', ScenarioConfig))
        require(p.uav_id < self.scenario.n_uavs, 'uav_id', 'no such UAV in the scenario')
        self.settings = Settings(declare_dataclass(self, 'learning', LearningConfig),
                                 declare_dataclass(self, 'reward', RewardConfig),
                                 declare_dataclass(self, 'market', MarketConfig))
        refuse_undeclared(self, ('', 'learning', 'reward', 'market') if p.scenario_file
                          else ('', 'learning', 'reward', 'market', 'scenario'))
        self.table = QTable.load(p.table, self.scenario, p.uav_id)
        learner = OnlineLearner(p.uav_id, self.table.values, self.scenario,
                                self.settings) if p.learning else None
        seed = self.scenario.seed if p.deal_seed < 0 else p.deal_seed
        keys = load_keys(p.key_file, p.roster_file, 'key_file')
        self.agent = UavAgent(p.uav_id, self.scenario, self.table.values, p.planner,
                              self.settings, seed, p.heartbeat_period, learner,
                              keys[1].verify if keys is not None else None)
        self.link = MessageLink(self, MARKET_TOPICS | {'world/action', 'market/heartbeat'},
                                MARKET_TOPICS | {'world/tick'}, self._on_envelope,
                                parse_faults(p.faults), p.fault_seed, keys, address=p.uav_id)
        if not self.link.filtered:
            self.get_logger().warning('the middleware cannot filter market/claim and '
                                      'market/ack: this UAV hears (and ignores) what is '
                                      'addressed to every other')
        if self.link.roster is None:
            self.get_logger().warning('messages are not signed: anyone on this ROS domain '
                                      'can forge them (give key_file and roster_file)')
        refuse_parameter_changes(self, SIGNED_PARAMETERS if self.link.roster else '')
        self._ready = False
        self._created = time.monotonic()
        self._saved = 0
        self._cpu_start: float | None = None
        self._stats_written = False
        self.create_timer(POLL_PERIOD, self._poll)

    @property
    def finished(self) -> bool:
        return self.agent.finished

    def _on_envelope(self, envelope) -> None:
        self._send(self.agent.receive(envelope, time.monotonic()))

    def _poll(self) -> None:
        now = time.monotonic()
        self.link.release(now)
        if self._discovered():
            self._send(self.agent.poll(now))

    def _send(self, messages) -> None:
        self.link.epoch = self.agent.epoch
        for message in messages:
            self.link.publish(message)
        log_events(self.get_logger(), self.agent.events)
        if self.agent.learner is not None and self.agent.missions_ended > self._saved:
            self._save_table()
        self._account()

    def _account(self) -> None:
        """Note the process's CPU clock at the first tick; write the stats at the end."""
        if self._cpu_start is None and self.agent.tick is not None:
            self._cpu_start = time.process_time()
        if self.agent.finished and self.params.stats_file and not self._stats_written:
            self._stats_written = True
            write_json(self.params.stats_file, {
                'uav': self.params.uav_id, 'pid': os.getpid(),
                'steps': self.agent.tick.step if self.agent.tick else 0,
                'received': dict(sorted(self.link.received.items())),
                'sent': dict(sorted(self.link.published.items())),
                'process_cpu_seconds': round(time.process_time() - (self._cpu_start or 0.0), 3)})

    def _save_table(self) -> None:
        self._saved = self.agent.missions_ended
        learner = self.agent.learner
        if not learner.transitions:
            return
        self.table.meta['online_episodes'] = self.table.meta.get('online_episodes', 0) + 1
        self.table.save(self.params.table)
        self.get_logger().info(f'learned from {learner.transitions} moves; table saved to '
                               f'{self.params.table}')
        learner.transitions = 0

    def _discovered(self) -> bool:
        """Every UAV and the world hear this UAV's market topics (DDS discovery takes a
        moment; a message published before it completes would reach only some peers)."""
        if self._ready:
            return True
        if time.monotonic() - self._created > self.params.discovery_timeout:
            self._ready = self.link.matched('world/action') >= 1
            return self._ready
        everyone = self.scenario.n_uavs + 1   # every UAV (this one too) and the world
        self._ready = all(self.link.matched(t) >= everyone for t in MARKET_TOPICS) \
            and all(self.count_publishers(t) >= self.scenario.n_uavs for t in MARKET_TOPICS) \
            and self.link.matched('world/action') >= 1
        return self._ready


NODE_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_]{0,254}')


USAGE = """usage: uav_node [--nodes NAME[,NAME...]] --ros-args [ROS arguments]

One UAV node (named uav, or as -r __node:=NAME renames it), or the nodes named, each
configured by its own block of the parameter files (NAME: {ros__parameters: {uav_id: ...,
table: ...}}), all on one executor in this process. The parameters are the UAV's
(uav_id, table, planner, scenario_file or scenario.*, key_file, roster_file, faults, ...)
and the learning.*, reward.* and market.* settings; see docs/ros2.md."""


def node_names(argv: list[str]) -> list[str]:
    """The nodes a ``uav_node`` process hosts, from its arguments other than the ROS
    ones: none, one node named ``uav`` (``-r __node:=uav_3`` renames it); ``--nodes
    uav_3,uav_4``, those nodes, each configured by its own block of the parameter files
    (``uav_3: {ros__parameters: {uav_id: 3, ...}}``), as in ROS 2 composition."""
    if not argv:
        return ['uav']
    if len(argv) != 2 or argv[0] != '--nodes':
        raise InputError('arguments', f'expected --nodes NAME[,NAME...], got {" ".join(argv)}')
    names = argv[1].split(',')
    for name in names:
        require(NODE_NAME.fullmatch(name) is not None, '--nodes',
                f'{name!r} is not a ROS node name')
    require(len(set(names)) == len(names), '--nodes', 'a node named twice')
    return names


def main(args=None) -> None:
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if args is None else args
    if remove_ros_args(argv)[1:] in (['-h'], ['--help']):
        print(USAGE)
        return
    try:
        names = node_names(remove_ros_args(argv)[1:])
    except InputError as error:
        print(f'uav_node: error: {error}', file=sys.stderr)
        raise SystemExit(2)
    run_nodes(lambda: [UavNode(name) for name in names], 'uav_node', argv)
