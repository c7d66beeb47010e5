# The paper's evaluation grid: a 40x40 map with 3 UAVs and 15 POIs, 200 steps.
world:
  ros__parameters:
    scenario:
      name: paper-40x40-3uav-15poi
      width: 40
      length: 40
      uav_count: 3
      poi_count: 15
      nfz_fraction: 0.1
      nfz_block_min: 2
      nfz_block_max: 6
      redundancy: [1]
      max_steps: 200
      seed: 7
