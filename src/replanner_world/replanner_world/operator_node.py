"""``world_control start|reset``: the operator's signed command to the world.

A signed world takes no orders from its ``world/start`` and ``world/reset`` services (a
service call carries no signature); the operator, who holds ``operator.key``, publishes a
:class:`~replanner_msgs_py.messages.Control` on ``world/control`` for the epoch the world
announces on ``world/state``, and waits until the world acts on it. A replayed command is
refused (its sequence number was seen, or its epoch is over).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from std_msgs.msg import String

from replanner_msgs_py import qos
from replanner_msgs_py.messages import Control
from replanner_msgs_py.ros import MessageLink, load_keys
from replanner_msgs_py.schema import InputError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='world_control', description='Start or reset the mission of a world node '
                                          'with a control message signed by the operator.')
    parser.add_argument('command', choices=('start', 'reset'))
    parser.add_argument('--keys', metavar='DIR', default='',
                        help='the mission keys (replanner keys): operator.key and '
                             'roster.json; without: an unsigned command')
    parser.add_argument('--timeout', type=float, default=30.0,
                        help='seconds to wait for the world (default: 30)')
    return parser


def send(node, command: str, keys, timeout: float) -> bool:
    """Publish the command for the world's current epoch; True once the world acted."""
    import rclpy
    states: list[dict] = []
    node.create_subscription(String, 'world/state',
                             lambda msg: states.append(json.loads(msg.data)), qos.STATE)
    link = MessageLink(node, {'world/control'}, set(), lambda envelope: None, keys=keys)
    deadline = time.monotonic() + timeout
    while not states and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    if not states:
        return False
    epoch = states[-1]['epoch']
    link.epoch = epoch
    while time.monotonic() < deadline:
        if link.matched('world/control') > 0:
            link.publish(Control(command))
        rclpy.spin_once(node, timeout_sec=0.5)
        state = states[-1]
        if (command == 'reset' and state['epoch'] > epoch) or \
                (command == 'start' and (state['running'] or state['finished'])):
            return True
    return False


def main(argv=None) -> None:
    import rclpy
    args = build_parser().parse_args(argv)
    try:
        keys = load_keys(str(Path(args.keys) / 'operator.key') if args.keys else '',
                         str(Path(args.keys) / 'roster.json') if args.keys else '', 'keys')
    except InputError as error:
        print(f'world_control: error: {error}', file=sys.stderr)
        raise SystemExit(2)
    rclpy.init()
    node = rclpy.create_node('operator')
    try:
        done = send(node, args.command, keys, args.timeout)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'world_control: {args.command} ' + ('done' if done else 'not confirmed in time'))
    raise SystemExit(0 if done else 1)
