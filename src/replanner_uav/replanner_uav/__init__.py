"""REPlanner UAV: goal-conditioned Q-learning, the contract wallet, the market, the engine."""
