"""The initial deal: the contracts every UAV starts a mission with, computed by each UAV
alike from the scenario's seed."""
from __future__ import annotations

import numpy as np


def initial_deal(redundancy, uavs, seed: int, present=None) -> dict[int, dict[int, int]]:
    """Deal every contract at random and evenly, never two contracts of one POI to one UAV.

    POIs come in random order and each gives its contracts to that many of the least-loaded
    UAVs, so holdings never differ by more than one. A pure function of the scenario seed and
    the UAV set, so that every UAV computes the same deal on its own. With ``present`` (a
    flag per POI), only the contracts of the POIs present at the start are dealt; the others
    enter the market when their POI appears.
    """
    rng = np.random.default_rng([seed, 0x5EED])
    uavs = sorted(uavs)
    rank = dict(zip(uavs, rng.permutation(len(uavs)).tolist()))
    first = np.cumsum([0] + list(redundancy))
    held: dict[int, dict[int, int]] = {u: {} for u in uavs}
    for poi in rng.permutation(len(redundancy)).tolist():
        if present is not None and not present[poi]:
            continue
        takers = sorted(uavs, key=lambda u: (len(held[u]), rank[u]))[:redundancy[poi]]
        for copy, uav in enumerate(takers):
            held[uav][int(first[poi]) + copy] = poi
    return held
