# A 50-UAV mission for `replanner bench mission`: 60x60, 8% NFZ in blocks, 60 POIs
# (10 UAV nodes per process in the benchmark).
world:
  ros__parameters:
    scenario:
      name: bench-60x60-50uav-60poi
      width: 60
      length: 60
      uav_count: 50
      poi_count: 60
      nfz_fraction: 0.08
      nfz_block_min: 2
      nfz_block_max: 6
      redundancy: [1]
      max_steps: 200
      seed: 6060
