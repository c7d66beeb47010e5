"""The world's side of a mission on the wire, with no transport: it takes a message and the
time and returns what to send. The world node and the in-process network drive it alike.

Each step it sends the tick, waits for every live UAV's action report (sending the tick
again every ``tick_resend`` seconds while one is missing, since a tick or a report may be
lost), then steps the :class:`~replanner_world.referee.Referee`. A UAV that has not been
heard for ``lost_after`` seconds is lost: the tick goes out again at once, so that the
others drop it from their market session. A UAV that announces itself as not flying joins
at the next step; one that restarts mid-mission (it announces itself as not flying though
the world counts it alive) is lost first and joins the same way.
"""
from __future__ import annotations

import math

from collections import Counter
from dataclasses import dataclass
from typing import ClassVar

from replanner_msgs_py.auth import ReplayGuard
from replanner_msgs_py.faults import parse_faults
from replanner_msgs_py.messages import (MARKET_TYPES, OPERATOR, ActionReport, Control,
                                        Envelope, Heartbeat, Message, parse_auction)
from replanner_msgs_py.schema import InputError, require

from .referee import Referee
from .reward import RewardConfig
from .rules import N_ACTIONS
from .scenario import Scenario


@dataclass(frozen=True)
class WorldParams:
    """The world's own parameters (the ``world`` block of a parameter file)."""

    scenario_file: str = ''
    """A resolved scenario JSON or a config YAML; empty: generate from ``scenario.*``."""
    planner: str = 'economic'
    """Name written into the result (the UAVs fly their own planner)."""
    out_dir: str = ''
    """Where result.json and result.png go at the end (empty: nowhere)."""
    rate: float = 0.0
    """Ticks per second at most; 0 runs lock-step as fast as the UAVs answer."""
    lost_after: float = 5.0
    """Seconds without hearing from a UAV after which it is lost (generous: 20 UAV
    processes on two cores can be slow to answer, and a lost UAV only comes back empty)."""
    tick_resend: float = 0.5
    """Seconds after which the tick goes out again while a live UAV's report is missing."""
    autostart: bool = True
    """Start once every UAV has sent a heartbeat (else wait for the start service)."""
    start_timeout: float = 300.0
    """With autostart, start anyway after this many seconds; UAVs not heard by then are
    lost from step 0."""
    exit_on_done: bool = False
    """Shut the node down when the mission is over (scripts use this)."""
    faults: str = ''
    """Faults applied to every message the world node receives (``loss=P,duplicate=P,
    reorder=P``), for tests of the protocol over ROS."""
    fault_seed: int = 0
    key_file: str = ''
    """The world's private key (``replanner keys``); with ``roster_file`` every message is
    signed, every message received must be signed by its sender, and only the operator's
    signed control messages start or reset a mission."""
    roster_file: str = ''
    record: str = ''
    """Record the mission into this MCAP file (``ros2 bag`` layout): every message the world
    sends and hears, on every topic with its ROS 2 type, until the mission ends; written
    under a temporary name, renamed into place then (empty: no recording)."""
    LIVE: ClassVar[tuple[str, ...]] = ('rate', 'tick_resend', 'lost_after')
    """The parameters that may change during a mission (``ros2 param set``); the others are
    read-only."""

    def __post_init__(self):
        require(self.rate >= 0, 'world.rate', 'must be non-negative')
        require(self.lost_after > 0, 'world.lost_after', 'must be positive')
        require(self.tick_resend > 0, 'world.tick_resend', 'must be positive')
        require(self.start_timeout > 0, 'world.start_timeout', 'must be positive')
        require(self.fault_seed >= 0, 'world.fault_seed', 'must be non-negative')
        parse_faults(self.faults)


class WorldController:
    """One world, mission after mission; each mission has an epoch of its own."""

    def __init__(self, scenario: Scenario, reward: RewardConfig, gamma: float,
                 params: WorldParams, now: float = 0.0, epoch: int = 1,
                 comm_range: float = 0.0):
        self.scenario = scenario
        self.comm_range = comm_range
        """The market's radio range, for the audit (``market.comm_range``)."""
        self.reward = reward
        self.gamma = gamma
        self.params = params
        self.epoch = epoch - 1
        self.guard = ReplayGuard()
        self.dropped: Counter = Counter()
        self.events: list[tuple[str, str]] = []
        self.steps_done = 0
        """Steps applied over all missions (the node publishes its views when it grows)."""
        self.reset(now)

    def reset(self, now: float, epoch: int | None = None) -> None:
        """A new mission, with a higher epoch than any before."""
        self.epoch = max(self.epoch + 1, epoch or 0)
        self.referee = Referee(self.scenario, self.reward, self.gamma, self.params.planner,
                               self.comm_range)
        self.reports: dict[int, ActionReport] = {}
        self.last_heard: dict[int, float] = {}
        self.seen: set[int] = set()
        """UAVs heard in this mission's epoch (one that then says it is not flying restarted)."""
        self.joining: set[int] = set()
        self.banned: set[int] = set()
        """UAVs every other one caught breaking the market's rules: out for the mission."""
        self.admitted: set[int] = set()
        """UAVs let in that have not reported yet (their heartbeats may still say that
        they are not flying)."""
        self.running = False
        self.finished = False
        self.result: dict | None = None
        self.created = now
        self.started_at = now
        self.tick_sent_at = now
        self.stepped_at = -math.inf
        self.last_round = (-1, -1)
        """The latest market round heard of: (session, round)."""
        self.round_opened: float | None = None
        """When it was first heard, until it closed."""
        self.round_latency: list[float] = []
        self._outbox: list[Message] = []

    @property
    def alive(self):
        return self.referee.world.alive

    # -- the transport's entry points --------------------------------------------------------

    def receive(self, envelope: Envelope, now: float) -> list[Message]:
        message = envelope.message
        try:
            if not self.guard.fresh(message.sender, envelope.seq):
                self.dropped['duplicate or replay'] += 1
            elif isinstance(message, Heartbeat):
                self._on_heartbeat(message, envelope.epoch, now)
            elif envelope.epoch != self.epoch:
                self.dropped['another mission epoch'] += 1
            else:
                if message.sender != OPERATOR:
                    self._heard(message.sender, now)
                if isinstance(message, Control):
                    self._on_control(message, now)
                elif isinstance(message, ActionReport):
                    self._on_report(message, now)
                elif isinstance(message, MARKET_TYPES):
                    self._on_market(message, now)
        except InputError as error:
            self.dropped[f'bad {error.field}'] += 1
            self.events.append(('warning', f'dropped a message: {error}'))
        return self._flush()

    def poll(self, now: float) -> list[Message]:
        if not self.running:
            self._maybe_start(now)
        else:
            self._lose_silent(now)
            self._maybe_step(now)
        return self._flush()

    def start(self, now: float) -> bool:
        """Start the mission now (the start service); False if it runs or is over."""
        if self.running or self.finished:
            return False
        self._begin(now)
        return True

    def _flush(self) -> list[Message]:
        out, self._outbox = self._outbox, []
        return out

    # -- mission control ---------------------------------------------------------------------

    def abandon(self, now: float) -> None:
        """End the mission as it stands: every UAV is gone for good and none can rejoin
        (the in-process network knows; over ROS the world waits for one to come back)."""
        if self.running and not any(self.alive):
            self.events.append(('warning', 'every UAV is lost for good: the mission ends at '
                                           f'step {self.referee.step}'))
            self._finish(now)

    def _maybe_start(self, now: float) -> None:
        n = self.scenario.n_uavs
        present = len(self.last_heard) == n
        waited = now - self.created > self.params.start_timeout and self.last_heard
        if self.params.autostart and not self.finished and (present or waited):
            self._begin(now)

    def _begin(self, now: float) -> None:
        self.running = True
        self.started_at = now
        for uav in range(self.scenario.n_uavs):
            if uav not in self.last_heard:
                self.events.append(('warning', f'UAV {uav} never appeared: lost from the start'))
                self.referee.lose(uav, ticked=False)
        self._send_tick(now)

    def _maybe_step(self, now: float) -> None:
        live = {u for u in range(self.scenario.n_uavs) if self.alive[u]}
        if not live and not self.joining:
            return   # every UAV is lost: the mission waits for one to join
        if live - set(self.reports):
            if now - self.tick_sent_at >= self.params.tick_resend:
                self._send_tick(now)    # a tick or a report may have been lost
            return
        if self.params.rate > 0 and now < self.stepped_at + 1.0 / self.params.rate:
            return   # read each time: a new rate (ros2 param set) holds from this step
        breaches = len(self.referee.breaches)
        self.referee.apply({u: r for u, r in self.reports.items() if u in live})
        self.reports = {}
        self.steps_done += 1
        for breach in self.referee.breaches[breaches:]:
            self.events.append(('error', f'market audit: {breach}'))
        if self.referee.done:
            self._finish(now)
            return
        self._admit()
        self.stepped_at = now
        self._send_tick(now)

    def _admit(self) -> None:
        """The UAVs that asked to join fly from the step about to be ticked."""
        for uav in sorted(self.joining):
            self.events.append(('info', f'UAV {uav} joins at step {self.referee.step}'))
            self.referee.revive(uav)
        self.admitted |= self.joining
        self.joining.clear()

    def _lose_silent(self, now: float) -> None:
        for uav, heard in sorted(self.last_heard.items()):
            if self.alive[uav] and now - heard > self.params.lost_after:
                self._lose(uav, f'UAV {uav} is silent: lost at step {self.referee.step}', now)

    def _on_caught(self, beat: Heartbeat, now: float) -> None:
        """A UAV's heartbeat names members it caught breaking the market's rules. One that
        every other live UAV names, two at least, is out of the mission: counted lost (its
        contracts are re-placed by a roll call) and never let in again. The world judges
        nothing: one member's word (a liar may accuse anyone) changes nothing but the list,
        so of two UAVs neither can put the other out."""
        if not beat.caught:
            return
        self.referee.audit.report_caught(beat.uav, beat.caught)
        first: dict[int, dict] = {}
        reporters: dict[int, set] = {}
        for entry in self.referee.audit.excluded():
            # Members may catch one liar for different breaches, in different rounds.
            first.setdefault(entry['uav'], entry)
            reporters.setdefault(entry['uav'], set()).update(entry['reported_by'])
        for uav, entry in sorted(first.items()):
            others = {u for u in range(self.scenario.n_uavs) if self.alive[u]} - {uav}
            if self.alive[uav] and len(others) >= 2 and others <= reporters[uav]:
                self.banned.add(uav)
                self._lose(uav, f'UAV {uav} {entry["offence"]} (auction {entry["auction"]}): '
                                f'every other UAV caught it; out of the mission at step '
                                f'{self.referee.step}', now)

    def _lose(self, uav: int, why: str, now: float) -> None:
        self.events.append(('warning', why))
        self.referee.lose(uav)
        self.reports.pop(uav, None)
        self._send_tick(now)   # the others learn it at once

    def _send_tick(self, now: float) -> None:
        self.tick_sent_at = now
        tick = self.referee.tick()
        self._outbox.append(tick)

    def _finish(self, now: float) -> None:
        self.running = False
        self.finished = True
        self.result = self.referee.result()
        self.finished_at = now
        for left in self.result['unserved']:
            who = (f"held in trust by UAV {left['in_trust'][0]}: no live UAV could reach it "
                   'in time' if left['in_trust'] else
                   f"held by UAVs {left['holders']}" if left['holders'] else 'held by no live UAV')
            self.events.append(('warning', f"POI {left['poi']} unserved "
                                           f"({left['visits_left']} visits left), {who}"))
        self._outbox.append(self.referee.tick())   # done=True: the UAVs may stop

    # -- what the world hears ----------------------------------------------------------------

    def _check_uav(self, uav: int) -> None:
        if not 0 <= uav < self.scenario.n_uavs:
            raise InputError('uav', f'no UAV {uav} in this scenario')

    def _heard(self, uav: int, now: float) -> None:
        self._check_uav(uav)
        self.last_heard[uav] = now
        self.seen.add(uav)

    def _on_heartbeat(self, beat: Heartbeat, epoch: int, now: float) -> None:
        self._check_uav(beat.uav)
        for caught in beat.caught:
            require(0 <= caught.uav < self.scenario.n_uavs, 'heartbeat.caught.uav',
                    f'no UAV {caught.uav} in this scenario')
            require(parse_auction(caught.auction) is not None, 'heartbeat.caught.auction',
                    'not an auction id')
        if epoch > self.epoch:
            self.dropped['another mission epoch'] += 1
            return
        flying = epoch == self.epoch and beat.step >= 0
        if flying or not self.running:
            self.last_heard[beat.uav] = now
        if flying:
            self.seen.add(beat.uav)
            self._on_caught(beat, now)
            return
        if not self.running:
            return
        # Not flying during the mission: a UAV the world counts lost, or one that restarted
        # (unless it was just let in, and this was sent before it heard so).
        self.last_heard[beat.uav] = now
        if self.alive[beat.uav] and beat.uav in self.seen and beat.uav not in self.admitted:
            self._lose(beat.uav, f'UAV {beat.uav} restarted: lost at step '
                                 f'{self.referee.step}, it joins again', now)
        if not self.alive[beat.uav] and beat.uav not in self.banned:
            self.joining.add(beat.uav)   # it joins with the next tick

    def _on_control(self, control: Control, now: float) -> None:
        """The operator's command for this epoch's mission (a replayed one of an earlier
        epoch was dropped above)."""
        if control.command == 'start':
            started = self.start(now)
            self.events.append(('info', 'started by the operator' if started else
                                'start refused: the mission runs or is over'))
        else:
            self.reset(now)
            self.events.append(('info', f'reset by the operator: mission {self.epoch} next'))

    def _on_report(self, report: ActionReport, now: float) -> None:
        n_contracts = len(self.scenario.contract_pois)
        require(0 <= report.action < N_ACTIONS, 'action', f'no action {report.action}')
        require(-1 <= report.target < self.scenario.n_pois, 'target', 'no such POI')
        for contract in (*report.contracts, *report.trust):
            require(0 <= contract < n_contracts, 'contracts', f'no contract {contract}')
        self._close_round(now)
        if self.running and report.step == self.referee.step and self.alive[report.uav]:
            self.reports.setdefault(report.uav, report)
            self.admitted.discard(report.uav)
            self._maybe_step(now)

    def _on_market(self, message, now: float) -> None:
        """Market messages are only counted and timed here. A round (every member's
        auction at once) runs from the first message the world hears of it to the first of
        a later round, or to the first report after its session."""
        self.referee.hear(message)
        session, turn = parse_auction(message.auction)
        heard = (session, turn // self.scenario.n_uavs)
        if heard > self.last_round:
            self._close_round(now)
            self.last_round, self.round_opened = heard, now

    def _close_round(self, now: float) -> None:
        if self.round_opened is not None:
            self.round_latency.append(now - self.round_opened)
            self.round_opened = None

    # -- figures -----------------------------------------------------------------------------

    def timing(self) -> dict:
        """Wall-clock figures of the mission, kept out of the (reproducible) result."""
        seconds = self.finished_at - self.started_at if self.finished else 0.0
        latency = sorted(self.round_latency)
        return {'uavs': self.scenario.n_uavs, 'steps': self.referee.step,
                'wall_seconds': round(seconds, 3),
                'ticks_per_second': round(self.referee.step / seconds, 2) if seconds else None,
                'rounds': len(latency),
                'round_ms_median': _quantile_ms(latency, 0.5),
                'round_ms_p95': _quantile_ms(latency, 0.95)}


def _quantile_ms(ordered: list[float], q: float) -> float | None:
    if not ordered:
        return None
    return round(ordered[min(int(q * len(ordered)), len(ordered) - 1)] * 1e3, 3)
