"""One UAV on the wire, with no transport: it takes a message and the time, and returns
what to send. The ROS node (:mod:`replanner_uav.uav_node`) and the in-process network
(:mod:`replanner_uav.network`) drive the very same agent.

What it does beyond the brain (:class:`~replanner_uav.uav.UavBrain`): it follows the
world's ticks (a new mission with a higher epoch, never a lower step; a tick of the same
step again means a UAV was lost, or that the world lacks this UAV's report, which it then
sends again), joins the mission (its share of the initial deal at step 0, an empty wallet
later), leaves it when the world counts it lost, runs a market session when one is due
(every ``market.period`` steps, and at the step from which the set of live UAVs holds,
with a roll call), tells the market which members were lost, drops duplicates, and sends a
heartbeat every ``heartbeat_period``.
"""
from __future__ import annotations

import math
from collections import Counter

import numpy as np

from replanner_msgs_py.auth import ReplayGuard
from replanner_msgs_py.messages import MARKET_TYPES, ActionReport, Envelope, Message, Tick
from replanner_msgs_py.schema import InputError, require
from replanner_world.rules import radio_groups
from replanner_world.scenario import Scenario

from .config import Settings
from .market import initial_deal
from .uav import UavBrain


def market_view(tick: Tick) -> int:
    """The membership view of the market (docs/market.md, section 1): how many UAVs the
    world's tick counts as not alive. Within a step it only grows."""
    return len(tick.alive) - sum(tick.alive)


class UavAgent:
    """One UAV's protocol: ticks, reports, heartbeats and its side of the market."""

    def __init__(self, uav: int, scenario: Scenario, values: np.ndarray, planner: str,
                 settings: Settings, deal_seed: int, heartbeat_period: float = 1.0,
                 learner=None, verify=None):
        self.uav = uav
        self.scenario = scenario
        self.values = values
        self.planner = planner
        self.settings = settings
        self.deal_seed = deal_seed
        self.heartbeat_period = heartbeat_period
        self.learner = learner
        self.verify = verify
        """Checks the signature of a message another member relays (None: unsigned)."""
        self.epoch = 0
        """The mission this UAV flies in (0: none yet); set by the world's ticks."""
        self.guard = ReplayGuard()
        self.dropped: Counter = Counter()
        """Messages dropped, by reason (the market's own reasons included)."""
        self.events: list[tuple[str, str]] = []
        self.missions_ended = 0
        self._outbox: list[Message] = []
        self._last_heartbeat = -math.inf
        self._new_mission()

    def _new_mission(self) -> None:
        """A fresh brain on the (possibly further learned) table, before the first tick."""
        self.brain = UavBrain(self.uav, self.scenario, self.values, self.planner,
                              self.settings, self)
        if self.market is not None:     # a relay is checked against the roster and mission
            self.market.verify, self.market.epoch = self.verify, self.epoch
        self.tick: Tick | None = None
        self.flying = False
        self.answered = -1
        self.report: ActionReport | None = None
        self.finished = False
        self.told_caught = 0
        """How many caught members the world has been told of."""
        self._grouped: tuple | None = None
        """The latest tick and its radio groups."""
        self.placed_roster = -1
        """The live set (by the step it holds from) whose contracts a roll call that reached
        every live UAV re-placed (-1: none yet): under a radio range a split swarm leaves a
        lost UAV's contracts for the first step at which it is one group again."""

    @property
    def market(self):
        return self.brain.market

    def publish(self, message: Message) -> None:
        """The brain's and the market's bus: everything they send leaves through here."""
        self._outbox.append(message)

    # -- the transport's entry points --------------------------------------------------------

    def receive(self, envelope: Envelope, now: float) -> list[Message]:
        """Handle one transmission; bad input is counted by reason and dropped."""
        message = envelope.message
        try:
            if message.sender == self.uav:
                pass
            elif not self.guard.fresh(message.sender, envelope.seq):
                self.dropped['duplicate or replay'] += 1
            elif isinstance(message, Tick):
                self._on_tick(message, envelope.epoch, now)
            elif envelope.epoch != self.epoch:
                self.dropped['another mission epoch'] += 1
            elif isinstance(message, MARKET_TYPES) and self.market is not None and self.flying:
                self._check_member(message.sender)
                self.market.on_message(message, now, envelope.text)
            self._tell_caught(now)
            self._try_report(now)
        except InputError as error:
            self.dropped[f'bad {error.field}'] += 1
            self.events.append(('warning', f'dropped a message: {error}'))
        return self._flush()

    def poll(self, now: float) -> list[Message]:
        """Deadlines and re-sends of the market, the heartbeat, and a report once due."""
        if self.market is not None and self.flying:
            self.market.tick(now)
        if now - self._last_heartbeat >= self.heartbeat_period:
            self.heartbeat(now)
        self._tell_caught(now)
        self._try_report(now)
        return self._flush()

    def _tell_caught(self, now: float) -> None:
        """A member this UAV caught breaking the market's rules goes to the world at once,
        in a heartbeat (docs/market.md, section 13)."""
        caught = 0 if self.market is None else len(self.market.breaches)
        if caught > self.told_caught:
            self.told_caught = caught
            self.heartbeat(now)

    def heartbeat(self, now: float) -> None:
        self._last_heartbeat = now
        trading = self.market is not None and self.market.active
        # Step -1: not flying (yet, or again): the world may let this UAV join.
        step = self.tick.step if self.flying and self.tick is not None else -1
        self.publish(self.brain.heartbeat(step, trading))

    def _flush(self) -> list[Message]:
        market = self.market
        if market is not None:
            for reason, count in market.dropped.items():
                self.dropped[reason] += count
            market.dropped.clear()
            self.events.extend(market.events)
            market.events.clear()
        out, self._outbox = self._outbox, []
        return out

    # -- ticks -------------------------------------------------------------------------------

    def _on_tick(self, tick: Tick, epoch: int, now: float) -> None:
        if epoch < self.epoch:
            self.dropped['tick of an earlier mission'] += 1
            return
        self._check_tick(tick)
        if epoch > self.epoch:
            self.epoch = epoch
            self._new_mission()
        if self.finished:
            return
        if self.tick is not None and tick.step < self.tick.step:
            self.dropped['tick of an earlier step'] += 1
            return
        if tick.done:
            self._learn(tick)
            self.tick, self.finished = tick, True
            self.missions_ended += 1
            return
        if self.tick is not None and tick.step == self.tick.step:
            self._same_step(tick, now)
            return
        self._learn(tick)
        self.tick = tick
        if not tick.alive[self.uav]:
            self._left_out()
            return
        if not self.flying:
            if tick.step > 0 and tick.roster != tick.step and self.market is not None:
                # New to a mission under way (restarted, or missed the world's word that it
                # was lost): wait, announcing itself as not flying, until the world lets it
                # join at a step with a roll call, so that what it held is re-placed.
                return
            self._join(tick)
        self.brain.observe_tick(tick)
        if self._market_due(tick):
            self.brain.prepare_market()
            members, adopt = self._radio_group(tick)
            roll = self._roll_due(tick)
            if roll and adopt is None:
                self.placed_roster = tick.roster
            self.market.begin(tick.step, members, now, tick.remaining, roll=roll,
                              adopt=adopt, view=market_view(tick),
                              live=[u for u, alive in enumerate(tick.alive) if alive],
                              visited=tick.visited)

    def _radio_group(self, tick: Tick) -> tuple[list[int], set | None]:
        """The members of this UAV's session: every live UAV, or under ``market.comm_range``
        its radio group (:func:`~replanner_uav.market.radio_groups`); and, for a group that
        is not the whole swarm, the POIs whose contracts nobody holds it may take: those
        that appeared at this step, nearest to one of its members (ties to the lower
        UAV). A lost UAV's contracts are re-placed only by a roll call that reaches every
        live UAV."""
        live = [u for u, alive in enumerate(tick.alive) if alive]
        groups = self._groups(tick)
        if groups is None or len(groups) == 1:
            return live, None
        group = next(g for g in groups if self.uav in g)
        cells = np.array(tick.cells, dtype=float)
        adopt = set()
        for poi in self.brain.appeared:
            gap = np.hypot(*(cells[live] - tick.pois[poi]).T)
            if live[int(np.argmin(gap))] in group:
                adopt.add(poi)
        return group, adopt

    def _same_step(self, tick: Tick, now: float) -> None:
        """The world sent this step's tick again: a UAV was lost meanwhile (the set of
        live UAVs only shrinks within a step), or it has not heard this UAV's report."""
        previous = self.tick
        newer = (tick.roster, -sum(tick.alive)) > (previous.roster, -sum(previous.alive))
        if not newer:
            if self.answered == tick.step and self.report is not None:
                self.publish(self.report)
            return
        self.tick = tick
        if not tick.alive[self.uav]:
            self._left_out()
            return
        lost = [u for u, was in enumerate(previous.alive) if was and not tick.alive[u]]
        if lost and self.market is not None and self.flying:
            self.market.lose(lost, now, view=market_view(tick))
        if self.answered == tick.step and self.report is not None:
            self.publish(self.report)

    def _market_due(self, tick: Tick) -> bool:
        period = self.settings.market.period
        return self.market is not None and (
            tick.step == 0 or (period > 0 and tick.step % period == 0)
            or tick.step in (tick.roster, tick.board) or self._reunited(tick))

    def _roll_due(self, tick: Tick) -> bool:
        """The set of live UAVs changed at this step (at step 0: a UAV never appeared, and
        its share of the deal is nobody's), or a POI appeared or moved, or a split swarm is
        one group again with a lost UAV's contracts not re-placed: the contracts that nobody
        holds go to the caller, in trust, to be placed."""
        return (tick.roster == tick.step and (tick.step > 0 or not all(tick.alive))) \
            or tick.board == tick.step > 0 or self._reunited(tick)

    def _regroup_cell(self, tick: Tick) -> int | None:
        """While a lost UAV's contracts wait for the swarm to be one radio group, the UAVs
        with nothing to fly to head for the lowest live UAV (the caller of the roll call
        that will re-place them); otherwise None."""
        groups = self._groups(tick)
        if groups is None or len(groups) == 1 or tick.roster <= self.placed_roster:
            return None
        caller = min(u for u, alive in enumerate(tick.alive) if alive)
        return self.scenario.grid.index(tick.cells[caller])

    def _reunited(self, tick: Tick) -> bool:
        """Under a radio range: the live set changed since a roll call last reached every
        live UAV, and at this step every live UAV is in one group."""
        groups = self._groups(tick)
        return groups is not None and len(groups) == 1 and tick.roster > self.placed_roster

    def _groups(self, tick: Tick) -> list[list[int]] | None:
        """The radio groups of the tick's live UAVs (None: unlimited range), found once
        per tick."""
        comm_range = self.settings.market.comm_range
        if comm_range <= 0:
            return None
        if self._grouped is None or self._grouped[0] is not tick:
            self._grouped = tick, radio_groups(tick.cells, tick.alive, comm_range)
        return self._grouped[1]

    def _join(self, tick: Tick) -> None:
        """The first tick this UAV flies in. From step 0 it takes its share of the initial
        deal (every UAV computes the same); joining later (or after a restart) it starts
        with an empty wallet, since its share went to the others, and buys in."""
        self.flying = True
        if tick.step == 0 and all(tick.alive):
            self.placed_roster = 0      # every UAV took its share of the deal
        if self.market is None or tick.step > 0:
            return
        deal = initial_deal(self.scenario.redundancy, range(self.scenario.n_uavs),
                            self.deal_seed, present=[r > 0 for r in tick.remaining])
        self.brain.deal(deal[self.uav])
        self.market.ledger.deal(deal)

    def _left_out(self) -> None:
        """The world counts this UAV as lost (it was slow, or restarted): the others are
        re-placing its contracts, so it lets them go and rejoins empty-handed."""
        if self.flying:
            self.events.append(('warning', 'the world counts this UAV as lost; rejoining '
                                           'with an empty wallet'))
        self.brain.release()
        self.flying = False

    def _try_report(self, now: float) -> None:
        """Report this step's move once no market session holds the UAV back."""
        tick = self.tick
        if tick is None or tick.done or not self.flying or tick.step <= self.answered:
            return
        if self.market is not None and self.market.active:
            return
        self.report = self.brain.report(tick, self._regroup_cell(tick))
        self.answered = tick.step
        self.publish(self.report)

    def _learn(self, tick: Tick) -> None:
        before = self.tick
        if self.learner is None or before is None or self.report is None \
                or tick.step != before.step + 1 or not before.alive[self.uav] \
                or self.answered != before.step:
            return
        self.learner.learn(before, self.report.action, tick)
        self.brain.forget_legs()

    # -- checks ------------------------------------------------------------------------------

    def _check_member(self, uav: int) -> None:
        require(0 <= uav < self.scenario.n_uavs, 'message.sender', f'no UAV {uav}')

    def _check_tick(self, tick: Tick) -> None:
        s = self.scenario
        for name in ('cells', 'alive', 'visited', 'idle'):
            require(len(getattr(tick, name)) == s.n_uavs, f'tick.{name}', 'not one per UAV')
        require(len(tick.remaining) == s.n_pois, 'tick.remaining', 'not one per POI')
        require(0 <= tick.step <= s.max_steps, 'tick.step', 'outside the mission')
        require(0 <= tick.roster <= tick.step + 1, 'tick.roster', 'not a step of the mission')
        require(all(0 <= r <= max(s.redundancy) for r in tick.remaining), 'tick.remaining',
                'more visits than any POI needs')
        for cell in tick.cells:
            require(len(cell) == 2 and 0 <= cell[0] < s.width and 0 <= cell[1] < s.length,
                    'tick.cells', 'off the grid')
        for pois in tick.visited:
            require(all(0 <= p < s.n_pois for p in pois), 'tick.visited', 'no such POI')
        require(len(tick.pois) == (s.n_pois if s.dynamic else 0), 'tick.pois',
                'not one per POI of a mission whose POIs change (none otherwise)')
        for cell in tick.pois:
            require(cell == () or (len(cell) == 2 and 0 <= cell[0] < s.width
                                   and 0 <= cell[1] < s.length), 'tick.pois', 'off the grid')
        require(0 <= tick.board <= tick.step, 'tick.board', 'not a step of the mission')
