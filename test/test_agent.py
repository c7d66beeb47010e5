"""One UAV agent on the wire: which ticks it takes, and what it sends again."""
import dataclasses

import pytest

from replanner_msgs_py.messages import ActionReport, Announce, Envelope, Heartbeat
from replanner_uav.agent import UavAgent
from replanner_world.referee import Referee
from replanner_world.rules import HOVER

from conftest import small_settings


@pytest.fixture
def agent_and_ticks(small_scenario, small_tables):
    settings = small_settings()
    agent = UavAgent(0, small_scenario, small_tables['economic'][0], 'economic', settings,
                     small_scenario.seed)
    referee = Referee(small_scenario, settings.reward, settings.learning.gamma, 'economic')
    return agent, referee.tick()


class Wire:
    """Numbered transmissions from the world, as the network stamps them."""

    def __init__(self, agent, epoch=5):
        self.agent, self.epoch, self.seq = agent, epoch, 0

    def send(self, message, epoch=None, now=0.0):
        self.seq += 1
        return self.agent.receive(Envelope(self.epoch if epoch is None else epoch, self.seq,
                                           message), now)


def reports(messages):
    return [m for m in messages if isinstance(m, ActionReport)]


def test_a_re_sent_tick_of_an_answered_step_gets_the_report_again(agent_and_ticks):
    agent, tick0 = agent_and_ticks
    wire = Wire(agent)
    alone = dataclasses.replace(tick0, alive=(True, False, False), roster=0)
    out = wire.send(alone)
    first = reports(out)
    assert first and agent.answered == 0
    again = reports(wire.send(alone))       # the world did not hear it: the same report
    assert again == first


def test_a_lower_step_or_an_older_epoch_is_never_taken(agent_and_ticks):
    agent, tick0 = agent_and_ticks
    wire = Wire(agent)
    alone = dataclasses.replace(tick0, alive=(True, False, False))
    wire.send(alone)
    step3 = dataclasses.replace(alone, step=3, roster=0)
    wire.send(step3)
    held = dict(agent.brain.wallet.contracts)
    assert reports(wire.send(alone)) == [] and agent.tick.step == 3   # a replayed tick 0
    assert agent.dropped['tick of an earlier step'] == 1
    wire.send(dataclasses.replace(step3, step=4, done=True), epoch=4)  # an older mission
    assert not agent.finished and agent.dropped['tick of an earlier mission'] == 1
    assert agent.brain.wallet.contracts == held


def test_a_duplicate_transmission_is_dropped_and_a_new_epoch_starts_a_new_mission(
        agent_and_ticks):
    agent, tick0 = agent_and_ticks
    alone = dataclasses.replace(tick0, alive=(True, False, False))
    agent.receive(Envelope(5, 1, alone), 0.0)
    assert reports(agent.receive(Envelope(5, 1, alone), 0.0)) == []
    assert agent.dropped['duplicate or replay'] == 1
    agent.receive(Envelope(5, 2, dataclasses.replace(alone, step=1)), 0.0)
    out = agent.receive(Envelope(6, 3, alone), 0.0)           # the world's next mission
    assert agent.epoch == 6 and reports(out) and reports(out)[0].step == 0


def test_a_uav_that_restarts_mid_mission_waits_until_the_world_lets_it_join(agent_and_ticks):
    agent, tick0 = agent_and_ticks
    wire = Wire(agent)
    mid = dataclasses.replace(tick0, step=7, roster=0)          # alive, yet new to it
    assert reports(wire.send(mid)) == [] and not agent.flying
    beats = [m for m in agent.poll(10.0) if isinstance(m, Heartbeat)]
    assert beats and beats[0].step == -1                        # "not flying": let me in
    joined = dataclasses.replace(mid, step=8, roster=8)         # the world revived it
    out = wire.send(joined)
    assert agent.flying and agent.brain.wallet.contracts == {}
    assert [m for m in out if isinstance(m, Announce) and m.roll]   # it calls the roll


def test_the_result_names_the_pois_left_and_who_held_them(small_scenario):
    settings = small_settings()
    referee = Referee(small_scenario, settings.reward, settings.learning.gamma, 'economic')
    pois = small_scenario.contract_pois
    first = {pois[c]: c for c in reversed(range(len(pois)))}
    held, trusted = first[0], first[1]
    reports = {0: ActionReport(0, 0, HOVER, -1, (held,), (), False),
               1: ActionReport(1, 0, HOVER, -1, (), (trusted,), True)}
    for uav in range(2, small_scenario.n_uavs):
        reports[uav] = ActionReport(uav, 0, HOVER, -1, (), (), True)
    referee.apply(reports)
    unserved = {left['poi']: left for left in referee.result()['unserved']}
    assert set(unserved) == set(range(small_scenario.n_pois))
    assert unserved[0]['holders'] == [0] and unserved[0]['in_trust'] == []
    assert unserved[1]['holders'] == [] and unserved[1]['in_trust'] == [1]
    assert unserved[2]['visits_left'] == small_scenario.redundancy[2]
