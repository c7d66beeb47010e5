"""The in-process engine: one mission flown by every UAV's brain, with no ROS.

The world (:class:`replanner_world.world.World`) and the brains never share state: each step
the brains observe what the world would broadcast, trade over a :class:`LocalBus` when a
market session is due, and each returns one action.
"""
from __future__ import annotations

import numpy as np

from replanner_world.metrics import build_result
from replanner_world.reward import euclidean_to, step_reward
from replanner_world.scenario import Scenario
from replanner_world.world import World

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
    """Fly one mission and return its ``replanner.result/1`` document."""
    seed = scenario.seed if seed is None else seed
    world = World(scenario)
    brains = make_brains(scenario, tables, planner, settings, seed)
    dist = euclidean_to(scenario.width, scenario.length, scenario.poi_cells)
    gamma = settings.learning.gamma
    period = settings.market.period
    rewards = np.zeros(scenario.n_uavs)
    sessions = converged = 0
    while not world.done:
        step = world.step_count
        for brain in brains:
            brain.observe(step, world.cells[brain.uav], world.remaining, world.visited[brain.uav])
        if planner == 'economic' and (step == 0 or (period and step % period == 0)):
            sessions += 1
            converged += trade(brains, step)
        targets = np.array([[-1 if (g := b.target()) is None else g for b in brains]])
        goals = np.array([[b.open_goals() for b in brains]])
        held = goals[0].copy()
        priorities = [b.priority() for b in brains]
        actions = [b.act(world.cells, priorities, world.alive) for b in brains]
        old, alive = world.cells[None].copy(), world.alive[None].copy()
        out = world.step(actions)
        visited = out.visited[0]
        rewarded = (visited >= 0) & (held[np.arange(len(brains)), np.maximum(visited, 0)]
                                     if planner == 'economic' else True)
        rewards += step_reward(settings.reward, gamma, scenario.max_steps, world.step_count,
                               dist, old, out, targets, goals, rewarded[None], alive)[0]
    messages = _message_counts(brains, sessions, converged)
    return build_result(scenario, planner, world, rewards, messages)


def _message_counts(brains: list[UavBrain], sessions: int, converged: int) -> dict:
    counts = {'auctions': 0, 'offers': 0, 'passes': 0, 'awards': 0, 'acks': 0,
              'turn_passes': 0, 'trades': 0, 'sessions': sessions,
              'converged_sessions': converged}
    for brain in brains:
        if brain.market is None:
            continue
        sent = brain.market.sent
        counts['offers'] += sent['offer']
        counts['passes'] += sent['pass']
        counts['awards'] += sent['award']
        counts['acks'] += sent['ack']
        counts['trades'] += brain.market.trades
        counts['auctions'] += brain.market.auctions
        counts['turn_passes'] += sent['announce'] - brain.market.auctions
    return counts
