"""The market under an adversary that picks the schedule (docs/market.md, section 11)."""
from hypothesis import HealthCheck, settings

from replanner_uav.adversary import MarketMachine

TestMarketUnderAnAdversary = MarketMachine.TestCase
TestMarketUnderAnAdversary.settings = settings(
    max_examples=150, stateful_step_count=60, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
