"""Every QoS profile of the swarm, defined once (publishers and subscribers use these)."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STATIC = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL,
                    history=HistoryPolicy.KEEP_LAST)
"""World data that does not change during a mission (map, result): late joiners get it."""

MARKET = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
"""Market messages: none may be lost, and a burst of offers must fit the queue."""

AUDIT_DEPTH = 50_000
"""History the world keeps of each market topic it listens to: it hears every answer of a
round (the square of the swarm at once), and counts them all (the result's messages)."""

CONTROL = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
"""Ticks and action reports of the lock-step mission."""

STATE = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
"""World state, markers and paths for viewers: only the latest matters."""

HEARTBEAT = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
"""Liveness and holdings of every UAV."""
