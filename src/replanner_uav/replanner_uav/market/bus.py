"""The market on an in-process bus without faults (the trainer's allocations, and tests):
every message reaches every other agent (one addressed to a UAV only that UAV), in publish
order. Missions use :mod:`replanner_uav.network`, which can lose, duplicate and reorder."""
from __future__ import annotations

from collections import deque

from replanner_msgs_py.messages import Message, is_for

from .agent import MarketAgent


class LocalBus:
    def __init__(self):
        self.agents: list[MarketAgent] = []
        self.queue: deque = deque()
        self.delivered = 0

    def attach(self, agent: MarketAgent) -> None:
        self.agents.append(agent)

    def publish(self, message: Message) -> None:
        self.queue.append(message)

    def drain(self, now: float = 0.0) -> None:
        while self.queue:
            self.deliver(self.queue.popleft(), now)

    def deliver(self, message: Message, now: float = 0.0) -> None:
        for agent in self.agents:
            if is_for(message, agent.uav):
                agent.on_message(message, now)
                self.delivered += 1


def run_session(agents, session: int, now: float = 0.0, remaining=()) -> bool:
    """Run one session among in-process agents sharing a :class:`LocalBus`; True if converged.

    Starting an agent may already publish (its first announcement), so each is started and
    the bus drained in id order, exactly as messages would arrive over ROS.
    """
    agents = sorted(agents, key=lambda a: a.uav)
    peers = [a.uav for a in agents]
    bus = agents[0].bus
    for agent in agents:
        agent.begin(session, peers, now, remaining)
    bus.drain(now)
    return all(a.session.converged for a in agents)
