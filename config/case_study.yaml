# The paper's case study: a 40x40 grid, 3 UAVs, 20 POIs, 200 steps. A ROS 2 parameter file
# for the world node; `replanner --scenario` reads its scenario block.
world:
  ros__parameters:
    scenario:
      name: paper-40x40-3uav-20poi
      width: 40
      length: 40
      uav_count: 3
      poi_count: 20
      nfz_fraction: 0.1
      nfz_block_min: 2
      nfz_block_max: 6
      redundancy: [1]
      max_steps: 200
      seed: 7
