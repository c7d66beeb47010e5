"""The in-process network: the world and every UAV agent on a simulated broadcast bus.

A discrete-event simulation in simulated seconds: a message takes ``LATENCY`` to reach each
receiver, every endpoint is polled every ``POLL`` (its deadlines and re-sends), and a
:class:`~replanner_msgs_py.faults.FaultModel` decides the fate of every delivery. Each
transmission is stamped with its sender's epoch and sequence number, as on the wire. The
same inputs and fault seed give the same mission, delivery for delivery.
"""
from __future__ import annotations

import heapq
from collections import Counter
from dataclasses import dataclass

from replanner_msgs_py.faults import FaultInjector, FaultModel, Kill
from replanner_msgs_py.messages import (MARKET_TYPES, TOPICS, WORLD, ActionReport, Envelope,
                                        Heartbeat, Message, Tick, encode, is_for)

LATENCY = 0.001
"""Simulated seconds a message takes to arrive."""
POLL = 0.05
"""Simulated seconds between two polls of every endpoint (the nodes' timer)."""

TO_WORLD = (ActionReport, Heartbeat, *MARKET_TYPES)
TO_UAVS = (Tick, *MARKET_TYPES)


class Stalled(RuntimeError):
    """The mission made no progress for the simulated time allowed."""


@dataclass(order=True)
class _Delivery:
    time: float
    order: int
    receiver: int
    envelope: Envelope


class SimNetwork:
    """Broadcast among the world (id -1) and the UAV agents, with faults and kills."""

    def __init__(self, world, agents, faults: FaultModel = FaultModel(), fault_seed: int = 0,
                 kills=(), observer=None, recorder=None):
        self.world = world
        self.agents = {agent.uav: agent for agent in agents}
        self.injector = FaultInjector(faults, fault_seed)
        self.kills: list[Kill] = sorted(kills, key=lambda k: (k.step, k.after, k.uav))
        self.killed: list[Kill] = []
        self.mid_session: list[bool] = []
        """For each kill: the victim was in a market session."""
        self.observer = observer
        """Called with the network after every delivery (invariant checks)."""
        self.recorder = recorder
        """A :class:`~replanner_world.recording.Recorder` of every transmission, or None."""
        self.now = 0.0
        self.deliveries = 0
        self.step = -1
        self.step_deliveries = 0
        self._queue: list[_Delivery] = []
        self._order = 0
        self._seq: Counter = Counter()

    @property
    def dead(self) -> set[int]:
        return {k.uav for k in self.killed}

    def run(self, stall_after: float = 600.0) -> None:
        """Until the world's mission is over; :class:`Stalled` if nothing moves (no step,
        no turn of any market session) for ``stall_after`` simulated seconds. (A long
        session is not a stall: at 20% loss a 9-UAV session of 250 turns takes longer.)"""
        self._check_kills()
        next_poll = 0.0
        progress = (self._progress(), self.now)
        while not self.world.finished:
            if self._queue and self._queue[0].time <= next_poll:
                self._deliver(heapq.heappop(self._queue))
                continue
            self.now = next_poll
            self._poll_all()
            if len(self.dead) == len(self.agents):
                self.world.abandon(self.now)
            next_poll = round(next_poll + POLL, 9)
            moved = self._progress()
            if moved != progress[0]:
                progress = (moved, self.now)
            elif self.now - progress[1] > stall_after:
                raise Stalled(f'no step and no market turn for {stall_after} simulated s '
                              f'at step {self.world.referee.step}')

    def _progress(self) -> tuple:
        sessions = [a.market.progress for u, a in sorted(self.agents.items())
                    if u not in self.dead and a.market is not None]
        return self.world.steps_done, tuple(sessions)

    def _poll_all(self) -> None:
        self._send(WORLD, self.world.poll(self.now))
        for uav, agent in sorted(self.agents.items()):
            if uav not in self.dead:
                self._send(uav, agent.poll(self.now))

    def _deliver(self, delivery: _Delivery) -> None:
        self.now = delivery.time
        receiver = delivery.receiver
        if receiver in self.dead:
            return
        endpoint = self.world if receiver == WORLD else self.agents[receiver]
        out = endpoint.receive(delivery.envelope, self.now)
        self.deliveries += 1
        self.step_deliveries += 1
        self._send(receiver, out)
        self._check_kills()
        if self.observer is not None:
            self.observer(self)

    def _send(self, sender: int, messages: list[Message]) -> None:
        if sender in self.dead:
            return
        epoch = (self.world if sender == WORLD else self.agents[sender]).epoch
        for message in messages:
            if isinstance(message, Tick) and message.step > self.step:
                self.step, self.step_deliveries = message.step, 0
                self._check_kills()
            envelope = Envelope(epoch, self._seq[sender], message)
            self._seq[sender] += 1
            if self.recorder is not None:
                self.recorder.record(TOPICS[type(message)], encode(envelope), self.now)
            for receiver in self._receivers(sender, message):
                for delay in self.injector.fate():
                    self._order += 1
                    heapq.heappush(self._queue, _Delivery(
                        round(self.now + LATENCY + delay, 9), self._order, receiver, envelope))

    def _receivers(self, sender: int, message: Message) -> list[int]:
        out = [WORLD] if sender != WORLD and isinstance(message, TO_WORLD) else []
        if isinstance(message, TO_UAVS):
            out += [u for u in sorted(self.agents) if is_for(message, u)]
        return out

    def _check_kills(self) -> None:
        while self.kills and (self.kills[0].step, self.kills[0].after) <= \
                (self.step, self.step_deliveries):
            kill = self.kills.pop(0)
            market = self.agents[kill.uav].market
            self.killed.append(kill)
            self.mid_session.append(market is not None and market.active)

    def faults_block(self, faults: FaultModel, fault_seed: int, kills) -> dict:
        """What was injected, for the result."""
        return {'model': {'loss': faults.loss, 'duplicate': faults.duplicate,
                          'reorder': faults.reorder},
                'seed': fault_seed, 'kills': [k.describe() for k in kills],
                'injected': dict(self.injector.counts),
                'killed': [{'uav': k.uav, 'step': k.step, 'after': k.after,
                            'mid_session': mid} for k, mid in zip(self.killed, self.mid_session)],
                'deliveries': self.deliveries}
