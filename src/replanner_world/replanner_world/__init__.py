"""REPlanner world: the grid rules, scenarios, the mission world, metrics and plots."""
