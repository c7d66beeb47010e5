"""The in-process engine: one mission flown by the world and every UAV agent, with no ROS.

The world (:class:`replanner_world.controller.WorldController`) and the agents
(:class:`replanner_uav.agent.UavAgent`) never share state: they exchange the very messages
of the ROS nodes over a simulated network (:class:`replanner_uav.network.SimNetwork`),
which can lose, duplicate and reorder them and kill UAVs, deterministically from a seed.
"""
from __future__ import annotations

import json

from replanner_msgs_py.faults import FaultModel
from replanner_world.controller import WorldController, WorldParams
from replanner_world.fields import atomic_write
from replanner_world.recording import RESULT_TOPIC, Recorder
from replanner_world.scenario import Scenario

from .agent import UavAgent
from .config import Settings
from .market import LocalBus, initial_deal, run_session
from .network import SimNetwork
from .uav import UavBrain


def allocate(scenario: Scenario, tables, settings: Settings, seed: int) -> list[list[int]]:
    """The tours the market settles on at step 0, from a random deal (used by the trainer):
    one session on a fault-free bus, no world. A UAV keeps what its table cannot reach yet
    (that is what it must learn to reach)."""
    bus = LocalBus()
    brains = [UavBrain(u, scenario, tables[u], 'economic', settings, bus, training=True)
              for u in range(scenario.n_uavs)]
    held = initial_deal(scenario.redundancy, range(scenario.n_uavs), seed)
    for brain in brains:
        brain.deal(held[brain.uav])
        brain.prepare_market()
        bus.attach(brain.market)
    run_session([b.market for b in brains], 0, remaining=scenario.redundancy)
    return [list(b.tour.order) for b in brains]


def make_agents(scenario: Scenario, tables, planner: str, settings: Settings,
                seed: int) -> list[UavAgent]:
    """The agents, on copies of the tables when POIs change (a UAV learns each new POI as
    a goal: the caller's tables stay as trained)."""
    own = (lambda values: values.copy()) if scenario.dynamic else (lambda values: values)
    return [UavAgent(u, scenario, own(tables[u]), planner, settings, seed)
            for u in range(scenario.n_uavs)]


def fly(scenario: Scenario, tables, planner: str, settings: Settings,
        seed: int | None = None, faults: FaultModel = FaultModel(), fault_seed: int = 0,
        kills=(), observer=None, record=None) -> dict:
    """Fly one mission and return its ``replanner.result/1`` document.

    Exactly the protocol of the ROS nodes, in one process. With ``faults`` or ``kills``
    the result has a ``faults`` block with what was injected; ``observer(network)`` is
    called after every delivery; ``record`` (a path) gets every transmission as an MCAP
    recording (see :mod:`replanner_world.recording`), in simulated seconds.
    """
    seed = scenario.seed if seed is None else seed
    world = WorldController(scenario, settings.reward, settings.learning.gamma,
                            WorldParams(planner=planner), comm_range=settings.market.comm_range)
    agents = make_agents(scenario, tables, planner, settings, seed)

    def mission(recorder=None) -> dict:
        network = SimNetwork(world, agents, faults, fault_seed, kills, observer, recorder)
        network.run()
        result = world.result
        if faults.active or kills:
            result['faults'] = network.faults_block(faults, fault_seed, kills)
        if recorder is not None:
            recorder.record(RESULT_TOPIC, json.dumps(result), network.now)
        return result

    if record is None:
        return mission()
    results = []

    def write(tmp):
        with open(tmp, 'wb') as handle:
            recorder = Recorder(handle)
            results.append(mission(recorder))
            recorder.finish()
    atomic_write(record, write)
    return results[0]
