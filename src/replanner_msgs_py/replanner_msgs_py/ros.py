"""Carrying the JSON messages over ROS 2 as std_msgs/String, robust to bad input."""
from __future__ import annotations

from collections import Counter

from std_msgs.msg import String

from . import qos
from .messages import TOPICS, Heartbeat, Message, decode, encode
from .schema import InputError

QOS_OF_TOPIC = {topic: (qos.HEARTBEAT if cls is Heartbeat else
                        qos.CONTROL if topic.startswith('world/') else qos.MARKET)
                for cls, topic in TOPICS.items()}


def to_string(message: Message) -> String:
    return String(data=encode(message))


class MessageLink:
    """Publishers and subscriptions of a node for some message topics.

    A payload that does not decode, or decodes to a type that does not belong on its topic,
    is logged (throttled), counted in ``bad`` per topic, and dropped.
    """

    def __init__(self, node, publish: set[str], subscribe: set[str], on_message):
        self.node = node
        self.bad: Counter = Counter()
        self._on_message = on_message
        self._publishers = {t: node.create_publisher(String, t, QOS_OF_TOPIC[t]) for t in publish}
        self._subscriptions = [
            node.create_subscription(String, t, self._callback(t), QOS_OF_TOPIC[t])
            for t in subscribe]

    def publish(self, message: Message) -> None:
        self._publishers[TOPICS[type(message)]].publish(to_string(message))

    def matched(self, topic: str) -> int:
        """Subscriptions (in any process) that the publisher on ``topic`` has discovered."""
        return self._publishers[topic].get_subscription_count()

    def _callback(self, topic: str):
        def receive(msg: String) -> None:
            try:
                message = decode(msg.data)
                if TOPICS[type(message)] != topic:
                    raise InputError('message.type', f'{type(message).__name__} on {topic}')
            except InputError as error:
                self.bad[topic] += 1
                self.node.get_logger().warning(f'dropped a bad message on {topic}: {error}',
                                               throttle_duration_sec=5.0)
                return
            try:
                self._on_message(message)
            except InputError as error:
                # Decoded but meaningless here (an unknown UAV, a cell off the map...).
                self.bad[topic] += 1
                self.node.get_logger().warning(f'dropped a bad message on {topic}: {error}',
                                               throttle_duration_sec=5.0)
        return receive


def declare_dataclass(node, prefix: str, cls):
    """Declare one ROS parameter per field of ``cls``, named ``prefix.field`` (or just
    ``field`` with an empty prefix), default the field's default, and build ``cls`` from
    their values; a bad value raises InputError naming the parameter."""
    import dataclasses

    from rcl_interfaces.msg import ParameterDescriptor

    from .schema import from_mapping

    # Dynamic typing: a wrong type in a parameter file reaches from_mapping, which names it.
    any_type = ParameterDescriptor(dynamic_typing=True)
    values = {}
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if isinstance(default, tuple):
            default = list(default)
        name = f'{prefix}.{f.name}' if prefix else f.name
        values[f.name] = node.declare_parameter(name, default, any_type).value
        if isinstance(values[f.name], (list, tuple)) or hasattr(values[f.name], 'tolist'):
            values[f.name] = list(values[f.name])
    return from_mapping(cls, values, prefix or 'parameter')


def run_node(make_node, program: str, args=None) -> None:
    """``main()`` of a replanner node: spin until shutdown, or until the node is
    ``finished`` when its ``params.exit_on_done`` says so; bad parameters exit with 2."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        while rclpy.ok() and not (node.finished and node.params.exit_on_done):
            rclpy.spin_once(node, timeout_sec=0.1)
    except InputError as error:
        print(f'{program}: error: {error}')
        raise SystemExit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
