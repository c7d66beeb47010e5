# A large map for the allocation work: 100x100, 6% NFZ in blocks, 20 UAVs, 60 POIs.
# `replanner fly --scenario config/bench/uav20_poi60_100x100.yaml --planner economic ...`
# (training takes about 4 minutes on 2 cores).
world:
  ros__parameters:
    scenario:
      name: bench-100x100-20uav-60poi
      width: 100
      length: 100
      uav_count: 20
      poi_count: 60
      nfz_fraction: 0.06
      nfz_block_min: 2
      nfz_block_max: 6
      redundancy: [1]
      max_steps: 200
      seed: 4242
