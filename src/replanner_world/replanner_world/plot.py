"""The trajectory figure of a mission, like the paper's case study: grid, NFZ, POIs, paths."""
from __future__ import annotations

import matplotlib

matplotlib.use('Agg')

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .fields import atomic_write  # noqa: E402


def plot_result(result: dict, path) -> None:
    """Draw ``result`` (``replanner.result/1``) to a PNG at ``path``, atomically."""
    s = result['scenario']
    width, length = s['width'], s['length']
    fig, ax = plt.subplots(figsize=(7, 7 * length / width), dpi=110)
    nfz = np.zeros((length, width))
    for x, y in s['no_fly_zones']:
        nfz[y, x] = 1
    ax.imshow(nfz, cmap='Greys', vmin=0, vmax=2.5, origin='lower',
              extent=(-0.5, width - 0.5, -0.5, length - 0.5))
    colours = plt.get_cmap('tab10')
    for u, cells in enumerate(result['paths']):
        xy = np.array(cells)
        ax.plot(xy[:, 0], xy[:, 1], '-', lw=1.8, color=colours(u % 10), label=f'UAV {u}')
        ax.plot(*xy[0], 's', ms=8, color=colours(u % 10), mec='black')
    done = {v['poi'] for v in result['visits']}
    for j, (x, y) in enumerate(s['pois']):
        ax.plot(x, y, '*', ms=12, mec='black',
                color='gold' if j in done else 'white')
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(-0.5, length - 0.5)
    ax.set_aspect('equal')
    ttr = result['ttr'] if result['ttr'] is not None else '-'
    ax.set_title(f"{s['name']} | {result['planner']} | GC {result['gc']:.0f}% "
                 f"TTR {ttr} DT {result['dt']:.1f} | collisions {result['collisions']} "
                 f"NFZ {result['nfz_violations']}", fontsize=9)
    ax.legend(loc='upper right', fontsize=7, framealpha=0.8)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format='png'))
    plt.close(fig)
