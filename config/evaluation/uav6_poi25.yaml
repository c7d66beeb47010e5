# The paper's evaluation grid: a 40x40 map with 6 UAVs and 25 POIs, 200 steps.
world:
  ros__parameters:
    scenario:
      name: paper-40x40-6uav-25poi
      width: 40
      length: 40
      uav_count: 6
      poi_count: 25
      nfz_fraction: 0.1
      nfz_block_min: 2
      nfz_block_max: 6
      redundancy: [1]
      max_steps: 200
      seed: 7
