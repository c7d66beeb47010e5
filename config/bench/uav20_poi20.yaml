# A 20-UAV mission for `replanner bench mission`: the case-study map size, 20 UAVs, 20 POIs.
world:
  ros__parameters:
    scenario:
      name: bench-40x40-20uav-20poi
      width: 40
      length: 40
      uav_count: 20
      poi_count: 20
      nfz_fraction: 0.1
      nfz_block_min: 2
      nfz_block_max: 6
      redundancy: [1]
      max_steps: 200
      seed: 7
