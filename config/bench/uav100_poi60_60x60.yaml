# A 100-UAV mission for `replanner bench mission`: 60x60, 8% NFZ in blocks, 60 POIs
# (all 100 UAV nodes in one process in the benchmark).
world:
  ros__parameters:
    scenario:
      name: bench-60x60-100uav-60poi
      width: 60
      length: 60
      uav_count: 100
      poi_count: 60
      nfz_fraction: 0.08
      nfz_block_min: 2
      nfz_block_max: 6
      redundancy: [1]
      max_steps: 200
      seed: 6060
