# Parameters every REPlanner UAV shares (and the in-process engine uses).
# A ROS 2 parameter file; the keys are exactly the fields of replanner_uav.config.
/**:
  ros__parameters:
    learning:
      epsilon: 0.5
      epsilon_decay: 0.9999
      gamma: 0.95
      learning_rate: 0.1
      episode_steps: 200
      episodes: 25000
      parallel_episodes: 1024
      exploring_starts: 0.5
      q_init: 0.01
      seed: 0
    reward:
      poi_reward: 100.0
      time_decay: 0.5
      step_cost: 1.0
      move_cost: 0.1
      nfz_penalty: 10.0
      collision_penalty: 20.0
      alpha: 0.5
      beta: 0.5
    market:
      capital: 1000.0
      min_gain: 2.0
      period: 20
      max_rounds: 500
      offer_timeout: 30.0
      retry_interval: 1.0
      latency_price: 1.0
      makespan_price: 5.0
      rebalance_price: 50.0
      comm_range: 0.0          # radio range in cells; 0: every UAV hears every other
