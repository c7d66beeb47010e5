"""The trajectory figure of a mission, like the paper's case study: grid, NFZ, POIs, paths."""
from __future__ import annotations

import matplotlib

matplotlib.use('Agg')

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .fields import atomic_write  # noqa: E402


def figure(rows: int, cols: int, panel: tuple[float, float]):
    """A figure of ``rows`` x ``cols`` panels of size ``panel`` (inches); axes as a 2-D list."""
    fig, axes = plt.subplots(rows, cols, figsize=(panel[0] * cols, panel[1] * rows), dpi=110,
                             squeeze=False)
    return fig, [list(row) for row in axes]


def save_figure(fig, path) -> None:
    """Write ``fig`` as a PNG at ``path``, atomically, and free it."""
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format='png'))
    plt.close(fig)


def plot_result(result: dict, path) -> None:
    """Draw ``result`` (``replanner.result/1``) to a PNG at ``path``, atomically."""
    s = result['scenario']
    fig, axes = figure(1, 1, (7, 7 * s['length'] / s['width']))
    draw_result(axes[0][0], result, f"{s['name']} | {result['planner']}")
    save_figure(fig, path)


def draw_result(ax, result: dict, title: str) -> None:
    """Grid, NFZ, POIs (gold once visited) and every UAV's path, on ``ax``."""
    s = result['scenario']
    width, length = s['width'], s['length']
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
    where = [tuple(p) for p in s['pois']]
    for j, appear in enumerate(s.get('poi_appear', [])):     # where a late POI appeared
        if appear:
            ax.annotate(f'from {appear}', where[j], fontsize=6, xytext=(4, 4),
                        textcoords='offset points')
    for move in s.get('poi_moves', []):     # where a POI was, and when it left
        j, start = move['poi'], where[move['poi']]
        ax.plot(*start, '*', ms=9, mec='grey', color='none')
        ax.annotate('', xy=move['to'], xytext=start,
                    arrowprops={'arrowstyle': '->', 'ls': ':', 'color': 'grey'})
        middle = ((start[0] + move['to'][0]) / 2, (start[1] + move['to'][1]) / 2)
        ax.annotate(f"moved {move['step']}", middle, fontsize=6, color='grey',
                    ha='center', va='bottom')
        where[j] = tuple(move['to'])
    for j, (x, y) in enumerate(where):
        ax.plot(x, y, '*', ms=12, mec='black',
                color='gold' if j in done else 'white')
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(-0.5, length - 0.5)
    ax.set_aspect('equal')
    ttr = result['ttr'] if result['ttr'] is not None else '-'
    ax.set_title(f"{title}\nGC {result['gc']:.0f}% TTR {ttr} DT {result['dt']:.1f} | "
                 f"collisions {result['collisions']} NFZ {result['nfz_violations']}", fontsize=9)
    ax.legend(loc='upper right', fontsize=7, framealpha=0.8)
