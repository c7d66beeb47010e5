# The paper's case study (config/case_study.yaml) as a live mission: 4 of its 20 POIs appear
# and 3 move, at steps between 10 and 60. A ROS 2 parameter file for the world node.
world:
  ros__parameters:
    scenario:
      name: paper-40x40-3uav-20poi-dynamic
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
      appear_count: 4
      move_count: 3
      change_window: [10, 60]
