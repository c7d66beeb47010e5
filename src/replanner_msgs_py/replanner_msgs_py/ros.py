"""Carrying the JSON messages over ROS 2 as std_msgs/String, robust to bad input."""
from __future__ import annotations

import copy
import ctypes
import functools
import logging
import os
import re
import sys
import time
from collections import Counter, OrderedDict, deque

from std_msgs.msg import String

from . import qos
from .faults import FaultInjector, FaultModel
from .messages import ADDRESSED_TOPICS, TOPICS, Envelope, Heartbeat, Message, decode, encode
from .schema import InputError

QOS_OF_TOPIC = {topic: (qos.HEARTBEAT if cls is Heartbeat else
                        qos.CONTROL if topic.startswith('world/') else qos.MARKET)
                for cls, topic in TOPICS.items()}


PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
              'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
SEPARATOR = '=' * 80


def type_name(msg_class) -> str:
    """``pkg/msg/Type`` of a ROS 2 message class."""
    return f"{msg_class.__module__.split('.')[0]}/msg/{msg_class.__name__}"


@functools.lru_cache(maxsize=None)
def message_definition(name: str) -> str:
    """The definition of message type ``pkg/msg/Type`` as rosbag2 stores it in a
    recording: its ``.msg`` text, then each message type it uses (once, depth first) after a
    separator line and ``MSG: pkg/Type``, from the installed interface files."""
    texts, order = {}, []

    def visit(pkg: str, kind: str) -> None:
        if (pkg, kind) in texts:
            return
        texts[(pkg, kind)] = text = _msg_file(pkg, kind)
        order.append((pkg, kind))
        for line in text.splitlines():
            field = line.split('#', 1)[0].split()
            if len(field) < 2 or '=' in field[1]:
                continue                # blank, comment or constant
            base = re.split(r'[\[<]', field[0], maxsplit=1)[0]
            if base in PRIMITIVES:
                continue
            parts = base.split('/')
            visit(parts[0] if len(parts) > 1 else pkg, parts[-1])

    pkg, _, kind = name.split('/')
    visit(pkg, kind)
    head, *used = order
    return '\n'.join([texts[head].rstrip('\n')] + [
        f'{SEPARATOR}\nMSG: {p}/{k}\n{texts[(p, k)].rstrip()}' for p, k in used]) + '\n'


def offered_qos(profile) -> str:
    """A QoS profile as rosbag2 records a topic's ``offered_qos_profiles`` (YAML, policies
    by name)."""
    import yaml

    def duration(value) -> dict:
        return {'sec': value.nanoseconds // 10**9, 'nsec': value.nanoseconds % 10**9}
    return yaml.safe_dump([{
        'history': profile.history.name.lower(), 'depth': profile.depth,
        'reliability': profile.reliability.name.lower(),
        'durability': profile.durability.name.lower(), 'deadline': duration(profile.deadline),
        'lifespan': duration(profile.lifespan), 'liveliness': profile.liveliness.name.lower(),
        'liveliness_lease_duration': duration(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': profile.avoid_ros_namespace_conventions}],
        sort_keys=False)


def _msg_file(pkg: str, kind: str) -> str:
    prefixes = [*filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)),
                sys.prefix]
    for prefix in prefixes:
        path = os.path.join(prefix, 'share', pkg, 'msg', f'{kind}.msg')
        if os.path.exists(path):
            with open(path, encoding='utf-8') as handle:
                return handle.read()
    raise FileNotFoundError(f'no interface file for {pkg}/msg/{kind} under {prefixes}')


SIGNED_PARAMETERS = ('this node is signed: its parameters cannot change through the '
                     'parameter services, which carry no signature (restart it to change them)')


class MessageLink:
    """Publishers and subscriptions of a node for some message topics.

    Outgoing messages are stamped with the node's epoch and a sequence number that keeps
    growing across restarts (it starts from the clock). A payload that does not decode, or
    decodes to a type that does not belong on its topic, or whose handling raises, is
    logged (throttled), counted in ``bad`` per topic, and dropped. With a fault model the
    link loses, duplicates and holds back incoming messages, as the in-process network
    does (held copies are released by :meth:`release`).

    With ``address`` (a UAV id) the subscriptions on the topics of answers to a seller
    take only those addressed to this UAV, filtered by DDS before Python sees them
    (:func:`filter_addressed`); ``filtered`` tells whether the middleware could. ``depth``
    deepens the history of every subscription (a listener that hears everything).
    """

    def __init__(self, node, publish: set[str], subscribe: set[str], on_envelope,
                 faults: FaultModel = FaultModel(), fault_seed: int = 0, keys=None,
                 address: int | None = None, depth: int | None = None):
        self.node = node
        self.received: Counter = Counter()
        """Transmissions delivered to this node, by topic (after any DDS filter)."""
        self.published: Counter = Counter()
        self.bad: Counter = Counter()
        self.rejected: Counter = Counter()
        """Messages dropped by the link, by reason."""
        self.signer, self.roster = keys if keys is not None else (None, None)
        self.epoch = 0
        self._seq = time.time_ns() // 1000
        self._on_envelope = on_envelope
        self.injector = FaultInjector(faults, fault_seed)
        self._held: list[tuple[float, str, Envelope]] = []
        self._own: deque = deque(maxlen=OWN_KEPT)
        self._own_texts: set[str] = set()
        self._publishers = {t: node.create_publisher(String, t, QOS_OF_TOPIC[t]) for t in publish}
        self._subscriptions = {
            t: node.create_subscription(String, t, self._callback(t),
                                        _deeper(QOS_OF_TOPIC[t], depth))
            for t in subscribe}
        self.tap = None
        """Called with (topic, String) for every message sent and every one received (a
        recording of the link)."""
        self.filtered = address is not None and all(
            filter_addressed(self._subscriptions[t], address)
            for t in sorted(ADDRESSED_TOPICS & set(subscribe)))

    def publish(self, message: Message) -> None:
        self._seq += 1
        text = encode(Envelope(self.epoch, self._seq, message),
                      self.signer.sign if self.signer is not None else None)
        topic = TOPICS[type(message)]
        self.published[topic] += 1
        self._remember_own(text)
        msg = String(data=text)
        self._publishers[topic].publish(msg)
        if self.tap is not None:
            self.tap(topic, msg)

    def _remember_own(self, text: str) -> None:
        """DDS delivers a node's own messages back to it: it knows them without decoding."""
        if len(self._own) == self._own.maxlen:
            self._own_texts.discard(self._own[0])
        self._own.append(text)
        self._own_texts.add(text)

    def matched(self, topic: str) -> int:
        """Subscriptions (in any process) that the publisher on ``topic`` has discovered."""
        return self._publishers[topic].get_subscription_count()

    def release(self, now: float) -> None:
        """Deliver the held-back copies that are due."""
        due = [h for h in self._held if h[0] <= now]
        self._held = [h for h in self._held if h[0] > now]
        for _, topic, envelope in due:
            self._handle(topic, envelope)

    def _callback(self, topic: str):
        def receive(msg: String) -> None:
            self.received[topic] += 1
            if self.tap is not None:
                self.tap(topic, msg)
            if msg.data in self._own_texts:
                return
            try:
                envelope = decoded(msg.data, self.roster)
                if TOPICS[type(envelope.message)] != topic:
                    raise InputError('message.type',
                                     f'{type(envelope.message).__name__} on {topic}')
            except InputError as error:
                self._drop(topic, error)
                return
            now = time.monotonic()
            for delay in self.injector.fate():
                if delay > 0:
                    self._held.append((now + delay, topic, envelope))
                else:
                    self._handle(topic, envelope)
        return receive

    def _handle(self, topic: str, envelope: Envelope) -> None:
        try:
            self._on_envelope(envelope)
        except Exception as error:  # noqa: BLE001 - no input may end the node
            self._drop(topic, error)

    def _drop(self, topic: str, error: Exception) -> None:
        self.bad[topic] += 1
        self.rejected[f'{error.field}: {error.problem}' if isinstance(error, InputError)
                      else type(error).__name__] += 1
        self.node.get_logger().warning(f'dropped a bad message on {topic}: {error}',
                                       throttle_duration_sec=5.0)


def _deeper(profile, depth: int | None):
    """``profile`` with a history of ``depth`` (None: as it is)."""
    if depth is None:
        return profile
    deeper = copy.copy(profile)
    deeper.depth = depth
    return deeper


OWN_KEPT = 1024
"""A node's own transmissions it recognises when DDS delivers them back to it."""
DECODED_KEPT = 4096
"""Transmissions whose decoding a process remembers (see :func:`decoded`)."""
_decoded: OrderedDict = OrderedDict()


def decoded(text: str, roster) -> Envelope:
    """:func:`~replanner_msgs_py.messages.decode` (and verify with ``roster``), once per
    process for each distinct text: the nodes a process hosts all hear the same broadcast,
    and the same bytes under the same keys decode and verify alike (replays are the
    receivers' :class:`~replanner_msgs_py.auth.ReplayGuard`'s business)."""
    key = (roster.fingerprint if roster is not None else None, text)
    outcome = _decoded.get(key)
    if outcome is None:
        try:
            outcome = decode(text, roster.verify if roster is not None else None)
        except InputError as error:
            outcome = error
        _decoded[key] = outcome
        if len(_decoded) > DECODED_KEPT:
            _decoded.popitem(last=False)
    if isinstance(outcome, InputError):
        raise outcome
    return outcome


def filter_addressed(subscription, uav: int) -> bool:
    """Have DDS deliver to ``subscription`` only the messages whose JSON names ``uav`` as
    their ``auctioneer`` (answers to that seller's announcements), as a content-filtered
    topic.
    rclpy 7 (Jazzy) has no content-filter API, so this calls rcl's; False if the
    middleware cannot filter (every message then arrives, and the market ignores the
    answers to other sellers). Fast DDS filters on the first 255 characters of a string:
    the field is there in the canonical encoding (sorted keys: right after ``auction``).
    Text that names no seller there, on one line, is filtered out: to this receiver it
    is lost."""
    lib = _rcl()
    if lib is None:
        return False
    handle = ctypes.c_void_p(subscription.handle.pointer)
    options = ctypes.create_string_buffer(256)   # rcl_subscription_content_filter_options_t
    space = '[[:space:]]*'
    pattern = f"'.*\"auctioneer\"{space}:{space}{int(uav)}{space}[,}}].*'".encode()
    argv = (ctypes.c_char_p * 1)(pattern)
    if lib.rcl_subscription_content_filter_options_init(handle, b'data MATCH %0',
                                                         ctypes.c_size_t(1), argv, options):
        return False
    try:
        if lib.rcl_subscription_set_content_filter(handle, options):
            _rcutils().rcutils_reset_error()
            return False
        return lib.rcl_subscription_is_cft_enabled(handle)
    finally:
        lib.rcl_subscription_content_filter_options_fini(handle, options)


@functools.cache
def _rcl():
    try:
        lib = ctypes.CDLL('librcl.so')
    except OSError:
        return None
    lib.rcl_subscription_is_cft_enabled.restype = ctypes.c_bool
    return lib


@functools.cache
def _rcutils():
    return ctypes.CDLL('librcutils.so')


def load_keys(key_file: str, roster_file: str, field: str):
    """(signer, roster) for a signed swarm, None for an unsigned one."""
    from .auth import Roster, Signer
    from .schema import require
    require(bool(key_file) == bool(roster_file), field,
            'give both the key file and the roster, or neither')
    if not key_file:
        return None
    return Signer.load(key_file), Roster.load(roster_file)


def log_events(logger, events: list[tuple[str, str]]) -> None:
    """Log the (level, text) events a core object collected, and forget them. (rclpy keys
    a logger's severity on the calling line, so each level has a line of its own.)"""
    for level, text in events:
        if level == 'error':
            logger.error(text)
        elif level == 'warning':
            logger.warning(text)
        else:
            logger.info(text)
    events.clear()


def declare_dataclass(node, prefix: str, cls, live=()):
    """Declare one ROS parameter per field of ``cls``, named ``prefix.field`` (or just
    ``field`` with an empty prefix), default the field's default, and build ``cls`` from
    their values; a bad value raises InputError naming the parameter. Fields not in
    ``live`` are read-only, so ``ros2 param set`` refuses them; :func:`watch_dataclass`
    applies the live ones."""
    import dataclasses

    from .schema import from_mapping

    values = {}
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if isinstance(default, tuple):
            default = list(default)
        name = _parameter_name(prefix, f.name)
        values[f.name] = _plain(node.declare_parameter(name, default,
                                                       descriptor(f.name in live)).value)
    return from_mapping(cls, values, prefix)


def descriptor(live: bool = False):
    """A parameter's descriptor: read-only unless ``live``, and of dynamic type (a wrong
    type in a parameter file reaches from_mapping, which names it)."""
    from rcl_interfaces.msg import ParameterDescriptor
    return ParameterDescriptor(
        dynamic_typing=True, read_only=not live,
        description='can change while the node runs' if live else
        'fixed while the node runs: restart the node to change it')


def refuse_parameter_changes(node, reason: str = '', allowed=()) -> None:
    """Refuse every change through the parameter services but to the ``allowed`` names
    (a signed node allows none: the services carry no signature, so anyone on the domain
    could call them). This covers the parameters rclpy declares itself, such as
    ``use_sim_time``: switching a running node's clock would stop its timers."""
    from rcl_interfaces.msg import SetParametersResult

    def check(parameters) -> SetParametersResult:
        refused = [p.name for p in parameters if p.name not in allowed]
        if refused:
            return SetParametersResult(successful=False, reason=reason or (
                f'{refused[0]} cannot change while the node runs (restart it to change it)'))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(check)


def overrides(node) -> dict:
    """The parameter values the node was started with (files, ``-p``), by name."""
    # rclpy keeps them in this attribute (no public accessor).
    return {name: p.value for name, p in getattr(node, '_parameter_overrides', {}).items()}


def refuse_undeclared(node, sections) -> None:
    """A parameter given to the node (a file, ``-p``) under one of the node's ``sections``
    ('' for names without a dot) that it never declared is a typo: InputError, not a
    setting silently ignored. Other nodes' sections in a shared file are left alone."""
    for name in sorted(overrides(node)):
        section = name.split('.', 1)[0] if '.' in name else ''
        if section in sections and not node.has_parameter(name):
            raise InputError(name, 'unknown parameter of this node')


def watch_dataclass(node, prefix: str, current, apply) -> None:
    """Take new values of the live parameters declared by :func:`declare_dataclass` for the
    dataclass ``current()`` while the node runs: a value is checked as a parameter file's
    would be (a bad one is refused with the reason) and ``apply`` gets the new dataclass
    at once."""
    import dataclasses

    from rcl_interfaces.msg import SetParametersResult

    from .schema import from_mapping
    pending = {}

    def check(parameters) -> SetParametersResult:
        params = current()
        names = {_parameter_name(prefix, f.name): f.name for f in dataclasses.fields(params)}
        changes = {names[p.name]: _plain(p.value) for p in parameters if p.name in names}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            pending[0] = from_mapping(type(params), {**dataclasses.asdict(params), **changes},
                                      prefix)
        except InputError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def commit(parameters) -> None:
        if 0 in pending:
            apply(pending.pop(0))

    node.add_on_set_parameters_callback(check)
    node.add_post_set_parameters_callback(commit)


def _parameter_name(prefix: str, field: str) -> str:
    return f'{prefix}.{field}' if prefix else field


def _plain(value):
    """A parameter value as from_mapping takes it (ROS arrays arrive as array.array)."""
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        return list(value)
    return value


class RosLogHandler(logging.Handler):
    """The pure modules' Python log records (e.g. fields a reader ignored) in the ROS log."""

    def emit(self, record: logging.LogRecord) -> None:
        import rclpy.logging
        logger = rclpy.logging.get_logger(record.name)
        if record.levelno >= logging.ERROR:
            logger.error(record.getMessage())
        else:
            logger.warning(record.getMessage())


def make_executor(context=None):
    """The executor of every replanner process: rclpy's events executor (callbacks
    dispatched from C++, about four times less CPU per message than the single-threaded
    executor, which rebuilds its wait set in Python for every wake), unless
    ``REPLANNER_EXECUTOR=single`` asks for the classic one."""
    import os

    from rclpy.executors import SingleThreadedExecutor
    choice = os.environ.get('REPLANNER_EXECUTOR', 'events')
    if choice == 'single':
        return SingleThreadedExecutor(context=context)
    if choice != 'events':
        raise InputError('REPLANNER_EXECUTOR', f"expected 'events' or 'single', got {choice!r}")
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def run_node(make_node, program: str, args=None) -> None:
    """``main()`` of a replanner node process; see :func:`run_nodes`."""
    run_nodes(lambda: [make_node()], program, args)


def run_nodes(make_nodes, program: str, args=None) -> None:
    """``main()`` of a process hosting replanner nodes on one executor (as ROS 2
    composition does): spin until shutdown, or until every node is ``finished`` when
    their ``params.exit_on_done`` says so; bad parameters exit with 2."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    library = logging.getLogger('replanner')
    library.addHandler(RosLogHandler(logging.WARNING))
    rclpy.init(args=args)
    nodes = []
    try:
        executor = make_executor()
        nodes = make_nodes()
        for node in nodes:
            executor.add_node(node)
        while rclpy.ok() and not all(n.finished and n.params.exit_on_done for n in nodes):
            executor.spin_once(timeout_sec=0.1)
    except InputError as error:
        print(f'{program}: error: {error}', file=sys.stderr)
        raise SystemExit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
