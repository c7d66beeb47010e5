"""``replanner bench mission``: missions over ROS from 3 to 100 UAVs, and where the cost goes.

Each row flies one mission with ``scripts/mission.sh`` (its own DDS domain, kept on this
machine) and reads what the nodes wrote: the world's timing (wall, steps, the latency of
every market round it heard, from its first message to the next round's) and each UAV
node's stats (what it received and sent by topic, its process's CPU since the first tick). The same mission is then flown
in-process (``replanner fly``, the same cached tables) and the two results compared.
"""
from __future__ import annotations

import json
import subprocess
import tempfile
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from replanner_world.fields import read_json

from .paths import ROOT


@dataclass(frozen=True)
class Run:
    config: str
    per_process: int
    signed: bool = True


RUNS = (Run('config/case_study.yaml', 1), Run('config/case_study.yaml', 1, False),
        Run('config/evaluation/uav9_poi20.yaml', 1),
        Run('config/evaluation/uav9_poi20.yaml', 1, False),
        Run('config/bench/uav20_poi20.yaml', 1),
        Run('config/bench/uav50_poi60_60x60.yaml', 10),
        Run('config/bench/uav100_poi60_60x60.yaml', 100))
"""The curve: 3, 9 and 20 UAV processes (3 and 9 unsigned too), 50 UAVs ten to a process,
100 UAV nodes in one process."""
TIMEOUT = 3600
"""Seconds a mission may take (mission.sh --timeout)."""

COLUMNS = ('UAVs', 'per process', 'signed', 'wall s', 'ticks/s', 'steps', 'GC %',
           'market rounds', 'auctions', 'round ms median', 'round ms p95',
           'received per UAV-step', 'received per UAV-round', 'CPU ms per UAV-step',
           'same as fly')


def fly_mission(run: Run, planner: str) -> dict:
    """One mission over ROS and in-process; a record of the figures."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'm'
        command = ['bash', str(ROOT / 'scripts' / 'mission.sh'), '--scenario',
                   str(ROOT / run.config), '--planner', planner, '--out', str(out),
                   '--timeout', str(TIMEOUT), '--uavs-per-process', str(run.per_process)]
        done = subprocess.run(command + ([] if run.signed else ['--unsigned']),
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f'{" ".join(command)} failed ({done.returncode}):\n'
                               f'{done.stderr[-4000:]}')
        timing = read_json(out / 'timing.json')
        result = read_json(out / 'result.json')
        stats = [read_json(p) for p in sorted((out / 'stats').glob('uav_*.json'))]
        same = fly_in_process(out / 'scenario.json', planner, Path(tmp) / 'fly.json') == result
    return record(run, timing, result, stats, same)


def fly_in_process(scenario: Path, planner: str, out: Path) -> dict:
    done = subprocess.run([str(ROOT / '.venv' / 'bin' / 'replanner'), 'fly', '--scenario',
                           str(scenario), '--planner', planner, '--out', str(out)],
                          capture_output=True, text=True)
    if done.returncode not in (0, 3):     # 3: POIs left, still a result to compare
        raise RuntimeError(f'replanner fly failed ({done.returncode}):\n{done.stderr[-4000:]}')
    return json.loads(out.read_text())


def record(run: Run, timing: dict, result: dict, stats: list[dict], same: bool) -> dict:
    """The row's figures: messages received per UAV per step (every topic, after the DDS
    filters), and the CPU of the UAV processes per UAV per step."""
    uavs, steps = timing['uavs'], max(timing['steps'], 1)
    received = [sum(s['received'].values()) for s in stats]
    market = result['messages']
    rounds = max(timing['rounds'], 1)
    cpu = defaultdict(float)
    for s in stats:             # the nodes of one process share its clock: count it once
        cpu[s['pid']] = max(cpu[s['pid']], s['process_cpu_seconds'])
    return {'uavs': uavs, 'per_process': run.per_process, 'signed': run.signed,
            'wall_seconds': timing['wall_seconds'], 'ticks_per_second': timing['ticks_per_second'],
            'steps': timing['steps'], 'gc': result['gc'], 'market_rounds': rounds,
            'auctions': market['auctions'],
            'round_ms_median': timing['round_ms_median'],
            'round_ms_p95': timing['round_ms_p95'],
            'received_per_uav_step': round(sum(received) / max(len(received), 1) / steps, 1),
            'received_per_uav_round': round(sum(received) / max(len(received), 1) / rounds, 1),
            'cpu_ms_per_uav_step': round(1e3 * sum(cpu.values()) / (uavs * steps), 2),
            'world_cpu_seconds': timing.get('world_cpu_seconds'),
            'reporting_uavs': len(stats), 'same_as_fly': same}


def rows(records: list[dict]) -> list[str]:
    """The records as a markdown table."""
    lines = ['| ' + ' | '.join(COLUMNS) + ' |', '|' + '---|' * len(COLUMNS)]
    for r in records:
        cells = (r['uavs'], r['per_process'], 'yes' if r['signed'] else 'no',
                 r['wall_seconds'], r['ticks_per_second'], r['steps'], r['gc'],
                 r['market_rounds'], r['auctions'], r['round_ms_median'], r['round_ms_p95'],
                 r['received_per_uav_step'], r['received_per_uav_round'],
                 r['cpu_ms_per_uav_step'], 'yes' if r['same_as_fly'] else 'NO')
        lines.append('| ' + ' | '.join(str(c) for c in cells) + ' |')
    return lines


def plot(records: list[dict], path) -> None:
    """Ticks/s, market round latency and messages received per UAV against the swarm size
    (signed runs), on log axes."""
    from replanner_world.plot import figure, save_figure

    signed = sorted((r for r in records if r['signed']), key=lambda r: r['uavs'])
    sizes = [r['uavs'] for r in signed]
    fig, axes = figure(1, 3, (4.2, 3.4))
    panels = (('ticks/s', [('ticks_per_second', 'ticks/s')]),
              ('market round, ms', [('round_ms_median', 'median'), ('round_ms_p95', 'p95')]),
              ('per UAV', [('received_per_uav_step', 'received per step'),
                           ('received_per_uav_round', 'received per round'),
                           ('cpu_ms_per_uav_step', 'CPU ms per step')]))
    for ax, (title, series) in zip(axes[0], panels):
        for key, label in series:
            ax.plot(sizes, [r[key] or float('nan') for r in signed], marker='o', label=label)
        ax.set_xscale('log')
        ax.set_yscale('log')
        ax.set_xticks(sizes, [str(s) for s in sizes])
        ax.set_xlabel('UAVs')
        ax.set_title(title)
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=8)
    if sizes:
        axes[0][2].plot(sizes, [signed[0]['received_per_uav_round'] * s / sizes[0]
                                for s in sizes], linestyle=':', color='grey',
                        label='linear from the first')
        axes[0][2].legend(fontsize=8)
    save_figure(fig, path)
