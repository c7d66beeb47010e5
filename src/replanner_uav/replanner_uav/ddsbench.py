"""``replanner bench dds``: what Fast DDS and rclpy cost per message, before any of ours.

One publisher process and N subscriber processes on a DDS domain of the bench's own, kept
on this machine: rclpy's events executor (the nodes' own), the market's QoS, and a
std_msgs/String the size of a bid sheet. Every subscriber counts its process's CPU from
the first message to the last, the publisher the CPU of its publishes. That is the floor
under each message a UAV node hears and sends; the market's own work comes on top.

The same module is the program of the processes (``python -m replanner_uav.ddsbench``).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SUBSCRIBERS = (1, 5, 19)
"""Subscriber processes per run: one, a few, and as many as the peers of a 20-UAV swarm."""
MESSAGES = 1000
BYTES = 750
"""The size of a 20-UAV bid sheet, signed."""
GAP = 0.004
"""Seconds between two publishes: slower than any subscriber, so none falls behind."""
TOPIC = 'market/bid'
DISCOVERY = 60.0
"""Seconds the publisher waits for every subscriber to match."""


def ros_env(domain: int) -> dict:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain))
    env['AMENT_PREFIX_PATH'] = str(Path(sys.executable).parent.parent)
    return env


def run(subscribers: int, messages: int = MESSAGES, size: int = BYTES) -> dict:
    """One run; a record of the figures (CPU microseconds per message)."""
    domain = 150 + (os.getpid() + subscribers) % 80
    with tempfile.TemporaryDirectory() as tmp:
        me = [sys.executable, '-m', 'replanner_uav.ddsbench']
        subs = [subprocess.Popen(me + ['subscriber', str(messages), f'{tmp}/sub_{i}.json'],
                                 env=ros_env(domain)) for i in range(subscribers)]
        pub = subprocess.Popen(me + ['publisher', str(subscribers), str(messages), str(size),
                                     f'{tmp}/pub.json'], env=ros_env(domain))
        try:
            deadline = time.monotonic() + DISCOVERY + messages * GAP + 60
            for process in [pub, *subs]:
                process.wait(timeout=max(deadline - time.monotonic(), 1))
        except subprocess.TimeoutExpired:
            pass
        finally:
            for process in [pub, *subs]:
                if process.poll() is None:
                    process.kill()
                    process.wait()
        outputs = [Path(tmp) / f'sub_{i}.json' for i in range(subscribers)]
        if not (Path(tmp) / 'pub.json').exists() or not all(p.exists() for p in outputs):
            raise RuntimeError(f'the DDS bench with {subscribers} subscribers did not finish')
        sent = json.loads((Path(tmp) / 'pub.json').read_text())
        heard = [json.loads(p.read_text()) for p in outputs]
    per_message = [h['cpu_seconds'] / max(h['received'] - 1, 1) * 1e6 for h in heard]
    return {'subscribers': subscribers, 'bytes': size, 'messages': messages,
            'delivered': round(100 * sum(h['received'] for h in heard)
                               / (messages * subscribers), 1),
            'receive_us': round(statistics.median(per_message), 1),
            'publish_us': round(sent['cpu_seconds'] / messages * 1e6, 1)}


COLUMNS = ('subscriber processes', 'bytes', 'messages', 'delivered %',
           'CPU us per message received (median)', 'CPU us per publish')


def rows(records: list[dict]) -> list[str]:
    lines = ['| ' + ' | '.join(COLUMNS) + ' |', '|' + '---|' * len(COLUMNS)]
    for r in records:
        cells = (r['subscribers'], r['bytes'], r['messages'], r['delivered'], r['receive_us'],
                 r['publish_us'])
        lines.append('| ' + ' | '.join(str(c) for c in cells) + ' |')
    return lines


# -- the processes ---------------------------------------------------------------------------

def _node(name: str):
    import rclpy
    rclpy.init()
    return rclpy.create_node(f'{name}_{os.getpid()}')


def _write(path: str, record: dict) -> None:
    from replanner_world.fields import write_json
    write_json(path, record)


def subscriber(count: int, out: str) -> None:
    """Take ``count`` messages (or as many as come before the publisher is done)."""
    from std_msgs.msg import String

    from replanner_msgs_py.ros import QOS_OF_TOPIC, make_executor
    node = _node('dds_bench_subscriber')
    heard = {'received': 0, 'first': None, 'last': None}

    def receive(msg: String) -> None:
        now = time.process_time()
        heard['first'] = now if heard['first'] is None else heard['first']
        heard['last'] = now
        heard['received'] += 1
    node.create_subscription(String, TOPIC, receive, QOS_OF_TOPIC[TOPIC])
    executor = make_executor()
    executor.add_node(node)
    deadline = time.monotonic() + DISCOVERY + count * GAP + 30
    quiet_since = time.monotonic()
    while heard['received'] < count and time.monotonic() < deadline:
        before = heard['received']
        executor.spin_once(timeout_sec=0.1)
        if heard['received'] != before:
            quiet_since = time.monotonic()
        elif heard['received'] and time.monotonic() - quiet_since > 5.0:
            break               # the publisher is done: what was lost stays lost
    cpu = heard['last'] - heard['first'] if heard['received'] > 1 else 0.0
    _write(out, {'received': heard['received'], 'cpu_seconds': cpu})


def publisher(subscribers: int, count: int, size: int, out: str) -> None:
    """Once every subscriber matched, publish ``count`` strings of ``size`` bytes."""
    from std_msgs.msg import String

    from replanner_msgs_py.ros import QOS_OF_TOPIC
    node = _node('dds_bench_publisher')
    pub = node.create_publisher(String, TOPIC, QOS_OF_TOPIC[TOPIC])
    deadline = time.monotonic() + DISCOVERY
    while pub.get_subscription_count() < subscribers and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)             # every subscriber's reader matched this writer too
    text, cpu = 'x' * size, 0.0
    for _ in range(count):
        start = time.process_time()
        pub.publish(String(data=text))
        cpu += time.process_time() - start
        time.sleep(GAP)
    time.sleep(1.0)             # reliable delivery of the last ones
    _write(out, {'cpu_seconds': cpu})


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog='python -m replanner_uav.ddsbench')
    roles = parser.add_subparsers(dest='role', required=True)
    p = roles.add_parser('subscriber')
    p.add_argument('count', type=int)
    p.add_argument('out')
    p = roles.add_parser('publisher')
    p.add_argument('subscribers', type=int)
    p.add_argument('count', type=int)
    p.add_argument('size', type=int)
    p.add_argument('out')
    args = parser.parse_args(argv)
    if args.role == 'subscriber':
        subscriber(args.count, args.out)
    else:
        publisher(args.subscribers, args.count, args.size, args.out)


if __name__ == '__main__':
    main()
