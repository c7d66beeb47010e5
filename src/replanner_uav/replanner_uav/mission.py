"""The in-process engine: one mission flown by every UAV's brain, with no ROS.

The world (:class:`replanner_world.world.World`) and the brains never share state: each step
the brains observe what the world would broadcast, trade over a :class:`LocalBus` when a
market session is due, and each returns one action.
"""
from __future__ import annotations

from replanner_world.referee import Referee
from replanner_world.scenario import Scenario

from .config import Settings
from .market import LocalBus, initial_deal, run_session
from .uav import UavBrain


def make_brains(scenario: Scenario, tables, planner: str, settings: Settings,
                seed: int) -> list[UavBrain]:
    """Brains on one LocalBus; economic brains receive the initial random deal."""
    bus = LocalBus()
    brains = [UavBrain(u, scenario, tables[u], planner, settings, bus)
              for u in range(scenario.n_uavs)]
    if planner == 'economic':
        held = initial_deal(scenario.redundancy, range(scenario.n_uavs), seed)
        for brain in brains:
            brain.deal(held[brain.uav])
            bus.attach(brain.market)
    return brains


def trade(brains: list[UavBrain], session: int) -> bool:
    """One market session among the live economic brains; True if it converged."""
    for brain in brains:
        brain.prepare_market()
    return run_session([b.market for b in brains], session, now=float(session))


def allocate(scenario: Scenario, tables, settings: Settings, seed: int) -> list[list[int]]:
    """The tours the market settles on at step 0, from a random deal (used by the trainer)."""
    brains = make_brains(scenario, tables, 'economic', settings, seed)
    trade(brains, 0)
    return [list(b.tour.order) for b in brains]


def fly(scenario: Scenario, tables, planner: str, settings: Settings,
        seed: int | None = None) -> dict:
    """Fly one mission and return its ``replanner.result/1`` document.

    Exactly the protocol of the ROS nodes, in one process: the referee ticks, every brain
    observes the tick, trades when a session is due, and reports its move; the world's
    audit hears every market message.
    """
    seed = scenario.seed if seed is None else seed
    referee = Referee(scenario, settings.reward, settings.learning.gamma, planner)
    brains = make_brains(scenario, tables, planner, settings, seed)
    brains[0].bus.listeners.append(referee.hear)
    while not referee.done:
        tick = referee.tick()
        for brain in brains:
            brain.observe_tick(tick)
        if brains[0].market_due(tick.step):
            referee.audit.session_peers(tick.step, len(brains))
            trade(brains, tick.step)
        for brain in brains:
            referee.hear(brain.heartbeat(tick.step, trading=False))
        referee.apply({b.uav: b.report(tick) for b in brains})
    return referee.result()
