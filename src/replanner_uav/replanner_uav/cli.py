"""``replanner``: resolve scenarios, train the tables, fly missions, check results, benchmark.

Bad input of any kind ends with one line ``replanner: error: <field>: <problem>`` and exit
code 2; nothing is left half-written.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

from replanner_msgs_py.faults import parse_faults, parse_kill
from replanner_msgs_py.schema import InputError
from replanner_world.fields import read_json, write_json
from replanner_world.metrics import outcome, read_result, replay
from replanner_world.scenario import load_scenario

from .baselines import BASELINES, REFERENCE_SOLUTIONS, fly_baseline
from .config import LearningConfig, Settings, effective_parameters, load_settings
from .evaluate import DEFAULT_CACHE as EVALUATION_CACHE
from .evaluate import QUICK, Plan, run_plan
from .store import DEFAULT_CACHE, atomic_text, cached_tables, table_dir, train_tables
from .paths import CASE_STUDY, EVALUATION_OUT, ROOT
from .uav import PLANNERS

AUTHORS_AGENT_STEPS = 100_000
"""Agent-steps/s of the authors' pure-Python loop on a 20x20 map (their NFZ-blind table)."""
PAPER_EPISODES = LearningConfig().episodes


def _common(parser: argparse.ArgumentParser, scenario_required: bool = True) -> None:
    parser.add_argument('--scenario', required=scenario_required, metavar='FILE',
                        default=None if scenario_required else str(CASE_STUDY),
                        help='config YAML (ROS parameter file with a scenario block) or a '
                             'resolved replanner.scenario/1 JSON')
    _config(parser)
    parser.add_argument('--episodes', type=_non_negative, default=None,
                        help='training episodes (default: learning.episodes, 25000)')


def _config(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--config', metavar='FILE', default=None,
                        help='learning/reward/market parameters (default: built-in, the '
                             'same as config/replanner.yaml)')


def _allow_incomplete(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--allow-incomplete', action='store_true',
                        help='exit 0 even if the mission ended with POIs left (market '
                             'breaches still exit 4)')


def _non_negative(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected an integer, got {text!r}') from None
    if value < 0:
        raise argparse.ArgumentTypeError(f'must be non-negative, got {value}')
    return value


def _positive(text: str) -> int:
    value = _non_negative(text)
    if value == 0:
        raise argparse.ArgumentTypeError('must be at least 1')
    return value


def _sizes(text: str) -> set[int]:
    from .missionbench import RUNS
    known = {load_scenario(ROOT / run.config).n_uavs for run in RUNS}
    try:
        sizes = {int(part) for part in text.split(',')}
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected numbers of UAVs, got {text!r}') from None
    if not sizes <= known:
        raise argparse.ArgumentTypeError(f'no run with {sorted(sizes - known)} UAVs '
                                         f'(there are {sorted(known)})')
    return sizes


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='replanner',
        description='Economic reinforcement learning for UAV swarms (REPlanner): '
                    'train, fly and measure missions in-process.')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    p = sub.add_parser('scenario', help='resolve a scenario config into replanner.scenario/1 JSON',
                       description='Resolve a scenario config (deterministic from its seed) '
                                   'and write the replanner.scenario/1 JSON.')
    p.add_argument('--scenario', required=True, metavar='FILE', help='config YAML or JSON')
    p.add_argument('--out', required=True, metavar='FILE', help='scenario JSON to write')

    p = sub.add_parser('train', help='train every UAV table of a scenario',
                       description='Train one goal-conditioned Q-table per UAV with the fast '
                                   'batched trainer; write the tables and the learning curve '
                                   '(EAR and GC per episode, CSV).')
    _common(p)
    p.add_argument('--planner', choices=PLANNERS, default='economic',
                   help='behaviour during training (default: economic)')
    p.add_argument('--tables', metavar='DIR', default=None,
                   help=f'where to write the tables (default: the cache, under {DEFAULT_CACHE})')
    p.add_argument('--resume', action='store_true',
                   help='continue training the tables in --tables (a further iteration)')
    p.add_argument('--curve', metavar='FILE', default=None,
                   help='also copy the learning curve CSV here')

    p = sub.add_parser('fly', help='fly one mission in-process and write the result',
                       description='Fly one mission with the trained tables (training first '
                                   'if none are cached) and write a replanner.result/1 JSON '
                                   'and a trajectory PNG.')
    _common(p)
    p.add_argument('--planner', choices=PLANNERS + BASELINES, required=True,
                   help='a learned planner, or a baseline with exact shortest paths (no tables)')
    p.add_argument('--out', required=True, metavar='FILE', help='result JSON to write')
    p.add_argument('--png', metavar='FILE', default=None,
                   help='trajectory figure (default: the --out path with .png)')
    p.add_argument('--tables', metavar='DIR', default=None,
                   help='fly with the tables in DIR (as `replanner train --tables` wrote them)')
    p.add_argument('--cache', metavar='DIR', default=str(DEFAULT_CACHE),
                   help='where trained tables are cached, per scenario, settings and planner '
                        f'(default: {DEFAULT_CACHE})')
    p.add_argument('--seed', type=_non_negative, default=None,
                   help="seed of the mission's initial contract deal (default: scenario seed)")
    p.add_argument('--faults', metavar='SPEC', default='',
                   help='message faults on every delivery, e.g. loss=0.1,duplicate=0.05,'
                        'reorder=0.1 (probabilities; default: none)')
    p.add_argument('--fault-seed', type=_non_negative, default=0,
                   help='seed of the fault draws (default: 0)')
    p.add_argument('--kill', metavar='U@S[+M]', action='append', default=[],
                   help='UAV U dies for good at step S, after M deliveries of that step '
                        '(repeatable)')
    p.add_argument('--record', metavar='FILE.mcap', default=None,
                   help='also write every transmission of the mission (every topic, '
                        'std_msgs/String, simulated time) as a ROS 2 MCAP recording')
    _allow_incomplete(p)

    p = sub.add_parser('tables', help='print the directory of the cached tables (training '
                                      'them first if none are cached)',
                       description='Make sure tables are cached for this scenario, settings '
                                   'and planner (training them if not) and print their '
                                   'directory; scripts/mission.sh gives it to the UAV nodes.')
    _common(p)
    p.add_argument('--planner', choices=PLANNERS, required=True)
    p.add_argument('--cache', metavar='DIR', default=str(DEFAULT_CACHE),
                   help=f'the table cache (default: {DEFAULT_CACHE})')

    p = sub.add_parser('params', help='check and merge parameters into the file every node '
                                      'of a mission gets',
                       description='Merge a parameter file (the one --config takes; it may '
                                   'also hold a world block) and NAME:=VALUE overrides over '
                                   'the defaults, check every key and value, and write the '
                                   'resulting ROS 2 parameter file (stdout without --out). '
                                   'scripts/mission.sh, world.sh and uav.sh use it.')
    _config(p)
    p.add_argument('--param', metavar='NAME:=VALUE', action='append', default=[],
                   help='set one parameter, e.g. world.rate:=5 or market.capital:=500 '
                        '(repeatable; the value is YAML)')
    p.add_argument('--out', metavar='FILE', default=None, help='parameter file to write')

    p = sub.add_parser('keys', help='make the key pairs of a signed mission',
                       description='Make an Ed25519 key pair for every UAV of the scenario, '
                                   'the world and the operator in DIR: <name>.key (private, '
                                   'readable by its owner only; give each node its own) and '
                                   'roster.json (every public key, for every node).')
    p.add_argument('--scenario', required=True, metavar='FILE', help='config YAML or JSON')
    p.add_argument('--out', required=True, metavar='DIR', help='where the keys go')

    p = sub.add_parser('check', help="replay a result's paths, or a recording, under the "
                                     'rules and compare',
                       description='Recompute dt, gc, ttr, visits and collisions from the '
                                   'paths of a replanner.result/1 JSON, or, from a mission '
                                   'recording (.mcap) alone, its paths (from the ticks), those '
                                   'and its NFZ violations (from the action reports), and '
                                   'compare them with the result it holds; exit 1 on '
                                   'mismatch.')
    p.add_argument('result', metavar='RESULT', help='result JSON, or a recording (.mcap)')

    p = sub.add_parser('outcome', help='say whether a result is a successful mission '
                                       '(exit 0, 3 or 4)',
                       description='Print the summary of a replanner.result/1 JSON and whether '
                                   'the mission succeeded: exit 3 if it ended with POIs left, '
                                   '4 if the contract audit found market breaches, else 0.')
    p.add_argument('result', metavar='RESULT', help='result JSON')
    _allow_incomplete(p)

    p = sub.add_parser('evaluate', help="rerun the paper's evaluation over many seeds, with "
                                        'baselines, and write the report',
                       description="The paper's five experiments (time against swarm size, "
                                   'completion against steps, distance against POIs, reward '
                                   'over iterations, the case study) over 10 seeds each, with '
                                   'greedy, SSI and OR-Tools baselines on the same maps; '
                                   'figures, CSVs and report.md in --out. Finished cells are '
                                   'cached, so a rerun resumes.')
    p.add_argument('--quick', action='store_true',
                   help='2 seeds, small maps and short training: a smoke run (about a minute)')
    p.add_argument('--out', metavar='DIR', default=str(EVALUATION_OUT),
                   help=f'where the report goes (default: {EVALUATION_OUT})')
    p.add_argument('--cache', metavar='DIR', default=str(EVALUATION_CACHE),
                   help=f'finished cells (default: {EVALUATION_CACHE})')
    p.add_argument('--jobs', type=_positive, default=None,
                   help='worker processes (default: one per core)')
    _config(p)

    p = sub.add_parser('bench', help='print training throughput, or mission speed over ROS',
                       description='train (default): train fresh tables for a while and print '
                                   'agent-steps/s, episodes/s and the time of one paper '
                                   'iteration. mission: fly missions over ROS '
                                   '(scripts/mission.sh) with 3, 9 and 20 UAV processes, '
                                   'signed and (3, 9) unsigned, 50 UAVs ten to a process and '
                                   '100 UAV nodes in one process, and print wall time, '
                                   'ticks/s, the latency of a market round, messages '
                                   'received and CPU per UAV per step, and whether the '
                                   'result is that of replanner fly. faults: fly the evaluation maps '
                                   'in-process with message loss, duplication, reordering '
                                   'and kills, checking the market after every delivery. '
                                   'allocation: economic against ssi-minimax and OR-Tools '
                                   'on 40x40 maps (3/6/9 UAVs x 15/20/25 POIs), tuning and '
                                   'held-out seeds: completion time against the best known '
                                   'and a lower bound, per map. dds: what Fast DDS and '
                                   'rclpy alone cost per message received and sent, with 1, '
                                   '5 and 19 subscriber processes. range: live missions '
                                   '(the live case study at 5 seeds, with 3 and 6 UAVs) '
                                   'flown in-process at radio ranges of 5-30 cells against '
                                   'unlimited range: TTR and DT ratios. adversary: market '
                                   'sessions under schedules an adversary picks (hypothesis '
                                   'state machine), every invariant after every step.')
    p.add_argument('target', nargs='?',
                   choices=('train', 'mission', 'faults', 'allocation', 'dds', 'range',
                            'adversary'),
                   default='train')
    _common(p, scenario_required=False)
    p.add_argument('--planner', choices=PLANNERS + ('both',), default='both')
    p.add_argument('--seeds', type=_positive, default=2,
                   help='faults: fault seeds per map and setting (default: 2)')
    p.add_argument('--jobs', type=_positive, default=None,
                   help='faults, allocation: worker processes (default: one per core)')
    p.add_argument('--schedules', type=_positive, default=1000,
                   help='adversary: schedules to run (default: 1000)')
    p.add_argument('--liars', action='store_true',
                   help='adversary: let one member of some schedules lie with its valid key')
    p.add_argument('--steps', type=_positive, default=60,
                   help='adversary: the adversary\'s moves per schedule at most (default: 60)')
    p.add_argument('--split', choices=('tuning', 'held-out', 'unseen', 'both'),
                   default='both',
                   help='allocation: which maps (both: tuning and held-out; default)')
    p.add_argument('--reference-solutions', type=_positive, default=REFERENCE_SOLUTIONS,
                   help='allocation: improving solutions the OR-Tools reference may go '
                        f'through (default: {REFERENCE_SOLUTIONS})')
    p.add_argument('--out', metavar='FILE', default=None,
                   help='allocation, mission, dds: also write the table (markdown) here '
                        '(mission: and the curve beside it, as FILE with .png)')
    p.add_argument('--sizes', type=_sizes, default=None, metavar='N,N,...',
                   help='mission: only the runs with these numbers of UAVs '
                        '(of 3, 9, 20, 50, 100; default: all)')
    return parser


class _Warnings(logging.Handler):
    """The library's warnings (e.g. fields a reader ignored), one line each on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        print(f'replanner: {record.levelname.lower()}: {record.getMessage()}', file=sys.stderr)


def main(argv=None) -> int:
    library = logging.getLogger('replanner')
    if not any(isinstance(h, _Warnings) for h in library.handlers):
        library.addHandler(_Warnings(logging.WARNING))
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except InputError as error:
        print(f'replanner: error: {error}', file=sys.stderr)
        return 2
    except OSError as error:    # a path given that cannot be written (or read)
        where = error.filename or 'file'
        print(f'replanner: error: {where}: {error.strerror or error}', file=sys.stderr)
        return 2


def _settings(args) -> Settings:
    settings = load_settings(args.config)
    if getattr(args, 'episodes', None) is not None:
        settings = settings.with_learning(episodes=args.episodes)
    return settings


def cmd_scenario(args) -> int:
    scenario = load_scenario(args.scenario)
    write_json(args.out, scenario.to_json())
    print(f'{Path(args.out).resolve()}: {scenario.name} ({scenario.digest})')
    return 0


def cmd_train(args) -> int:
    scenario = load_scenario(args.scenario)
    settings = _settings(args)
    directory = Path(args.tables).resolve() if args.tables else \
        table_dir(DEFAULT_CACHE, scenario, settings, args.planner)
    _, stats = train_tables(scenario, settings, args.planner, directory, resume=args.resume)
    if args.curve:
        atomic_text(args.curve, (directory / 'curve.csv').read_text())
    last = stats.ear[-100:]
    print(f'{directory}: {stats.episodes} episodes in {stats.seconds:.1f} s, '
          f'{stats.agent_steps / max(stats.seconds, 1e-9):,.0f} agent-steps/s, '
          f'EAR of the last {len(last)}: {sum(last) / max(len(last), 1):.1f}')
    return 0


def cmd_fly(args) -> int:
    from replanner_world.plot import plot_result

    from .mission import fly
    from .store import load_tables

    scenario, settings = load_scenario(args.scenario), _settings(args)
    faults, kills = parse_faults(args.faults), [parse_kill(k) for k in args.kill]
    out = Path(args.out).resolve()
    png = Path(args.png).resolve() if args.png else out.with_suffix('.png')
    outputs = [(out, '--out'), (png, '--png'), (args.record, '--record')]
    for path, flag in outputs:
        _check_out(path, flag)
    _check_distinct([(path, flag) for path, flag in outputs if path is not None])
    killed = set()
    for kill in kills:
        if kill.uav >= scenario.n_uavs:
            raise InputError('kill', f'no UAV {kill.uav} in the scenario')
        if kill.uav in killed:
            raise InputError('kill', f'UAV {kill.uav} is killed twice (a kill is for good)')
        killed.add(kill.uav)
    if args.planner in BASELINES:
        if faults.active or kills or args.record:
            raise InputError('faults' if faults.active or kills else 'record',
                             'baselines fly without messages')
        result = fly_baseline(scenario, args.planner, settings)
    else:
        tables = load_tables(args.tables, scenario) if args.tables else \
            cached_tables(scenario, settings, args.planner, args.cache)
        result = fly(scenario, [t.values for t in tables], args.planner, settings, args.seed,
                     faults, args.fault_seed, kills, record=args.record)
    write_json(out, result)
    plot_result(result, png)
    print(f'{out}: {summary(result)}; figure {png}')
    code, why = outcome(result, args.allow_incomplete)
    print(f'{out}: {why}', file=sys.stderr if code else sys.stdout)
    return code


def summary(result: dict) -> str:
    return (f"{result['planner']} GC {result['gc']:.1f}% TTR {result['ttr']} "
            f"DT {result['dt']:.1f} EAR {result['ear']:.1f} collisions {result['collisions']} "
            f"NFZ violations {result['nfz_violations']}")


def cmd_outcome(args) -> int:
    path = Path(args.result).resolve()
    result = read_result(path)
    text, (code, why) = _of_result(args.result, lambda: (
        summary(result), outcome(result, args.allow_incomplete)))
    print(f'{path}: {text}')
    print(f'{path}: {why}', file=sys.stderr if code else sys.stdout)
    return code


def _of_result(path: str, compute):
    """``compute()`` on a result document, whose missing or mistyped fields are bad input."""
    try:
        return compute()
    except (KeyError, TypeError, ValueError) as error:
        if isinstance(error, InputError):
            raise
        raise InputError(path, f'not a replanner.result/1 document: {error}') from None


def cmd_tables(args) -> int:
    scenario, settings = load_scenario(args.scenario), _settings(args)
    cached_tables(scenario, settings, args.planner, args.cache)
    print(table_dir(args.cache, scenario, settings, args.planner).resolve())
    return 0


def cmd_params(args) -> int:
    import yaml
    text = yaml.safe_dump(effective_parameters(args.config, args.param), sort_keys=False)
    if args.out is None:
        print(text, end='')
    else:
        atomic_text(args.out, text)
        print(Path(args.out).resolve())
    return 0


def cmd_keys(args) -> int:
    from replanner_msgs_py.auth import make_keys
    scenario = load_scenario(args.scenario)
    roster = make_keys(args.out, scenario.n_uavs, scenario.digest)
    print(f'{Path(roster).resolve()}: keys of the world, the operator and {scenario.n_uavs} UAVs')
    return 0


def cmd_check(args) -> int:
    problems = []
    if args.result.endswith('.mcap'):
        from replanner_world.recording import check_recording
        result, again, problems = check_recording(args.result)
        source, keys = 'the recording', ('paths', 'dt', 'gc', 'ttr', 'collisions',
                                         'nfz_violations', 'visits')
    else:
        result = read_result(args.result)
        again = _of_result(args.result, lambda: replay(result))
        source, keys = 'its paths', ('dt', 'gc', 'ttr', 'collisions', 'visits')
    bad = [k for k in keys if k in again and _comparable(k, again[k]) != _comparable(
        k, result.get(k))]
    for key in bad:
        said, found = result.get(key), again[key]
        if key == 'paths' and isinstance(said, list):
            said, found = _first_difference(said, found)
        print(f'{key}: result says {json.dumps(said)}, '
              f'{source} {"give" if source == "its paths" else "gives"} {json.dumps(found)}')
    for problem in problems:
        print(f'recording: {problem}')
    consistent = not bad and not problems
    print(f'{Path(args.result).resolve()}: ' +
          (f'consistent with {source}' if consistent else 'MISMATCH'))
    return 0 if consistent else 1


def _first_difference(said: list, found: list) -> tuple[str, str]:
    """Where two path lists first differ, as one line each (not kilobytes of cells)."""
    for u in range(max(len(said), len(found))):
        a = said[u] if u < len(said) and isinstance(said[u], list) else []
        b = found[u] if u < len(found) else []
        for t in range(max(len(a), len(b))):
            if t >= len(a) or t >= len(b) or a[t] != b[t]:
                def cell(path):
                    return path[t] if t < len(path) else 'the end of its path'
                return f'UAV {u} at step {t}: {cell(a)}', f'{cell(b)}'
    return 'the same cells', f'{len(found)} paths'


def _comparable(key: str, value):
    """A result's value as the format defines it (a visit may carry fields of other
    writers: only its poi, uav and step are compared)."""
    if key == 'visits' and isinstance(value, list):
        return [tuple(v.get(k) for k in ('poi', 'uav', 'step')) if isinstance(v, dict) else v
                for v in value]
    return value


def cmd_evaluate(args) -> int:
    from .report import write_report

    settings = load_settings(args.config)
    plan = QUICK if args.quick else Plan()
    records, done = run_plan(plan, settings, args.cache, args.jobs)
    command = 'replanner evaluate' + (' --quick' if args.quick else '') + f' --out {args.out}'
    cpu = sum(record['seconds'] for record in records.values())
    rows = write_report(plan, records, args.out, command, cpu)
    print(f'{len(records)} cells ({done.run} run, {done.cached} from the cache '
          f'{Path(args.cache).resolve()}); report {Path(args.out).resolve() / "report.md"}')
    for claim, measured, verdict in rows:
        print(f'- {claim}: {verdict}. {measured}')
    return 0


def cmd_bench(args) -> int:
    commands = {'mission': bench_mission, 'faults': bench_faults, 'train': bench_train,
                'allocation': bench_allocation, 'dds': bench_dds, 'range': bench_range,
                'adversary': bench_adversary}
    _check_out(args.out)
    return commands[args.target](args)


def _check_distinct(outputs) -> None:
    """Refuse two outputs that are one file (the second would overwrite the first)."""
    seen = {}
    for path, flag in outputs:
        where = Path(path).resolve()
        if where in seen:
            raise InputError(flag, f'{path} is also the {seen[where]} file')
        seen[where] = flag


def _check_out(path, flag: str = '--out') -> None:
    """Refuse at once an output path that could never be written (before a long run)."""
    if path is None:
        return
    target = Path(path)
    if target.is_dir():
        raise InputError(flag, f'{path} is a directory')
    parent = next(p for p in target.resolve().parents if p.exists())
    if not parent.is_dir():
        raise InputError(flag, f'{parent} is not a directory')


def bench_faults(args) -> int:
    from .faultbench import bench, evaluation_configs, table
    settings = load_settings(args.config)
    configs = evaluation_configs(ROOT)
    records = bench(configs, settings, args.seeds, args.jobs or os.cpu_count() or 1)
    print(f'{len(records)} in-process missions on {len(configs)} maps (config/evaluation); '
          'invariants checked after every delivery; TTR ratio: median / max')
    for row in table(records):
        print(row)
    for record in records:
        if record['broken'] or record['gc'] != 100.0 or record['breaches']:
            print(f"FAILED {record['run']}: gc {record['gc']} breaches {record['breaches']} "
                  f"{record['broken']}")
    return 0


def bench_adversary(args) -> int:
    from . import adversary
    start = time.perf_counter()
    try:
        totals = adversary.run(args.schedules, args.steps, args.liars)
    except Exception as error:      # a broken invariant, or a member that raised (I7)
        found = error.exceptions if isinstance(error, ExceptionGroup) else (error,)
        for each in found:
            print(f'VIOLATION: {type(each).__name__}: {each}')
            for note in getattr(each, '__notes__', ()):    # hypothesis: the schedule, shrunk
                print(note)
        return 1
    seconds = time.perf_counter() - start
    print(f"{totals['schedules']} schedules of at most {args.steps} adversary moves "
          f'(2-4 UAVs, 1-6 POIs; hypothesis, derandomized), every invariant checked after '
          f'every delivery and every move: no violation ({seconds:.0f} s)')
    for key, value in sorted(totals.items()):
        if key != 'schedules':
            print(f'  {key}: {value}')
    return 0


def bench_allocation(args) -> int:
    from . import allocbench
    settings = _settings(args)
    splits = ('tuning', 'held-out') if args.split == 'both' else (args.split,)
    selected = allocbench.maps(splits)
    records = allocbench.bench(selected, settings, args.jobs or os.cpu_count() or 1,
                               args.reference_solutions)
    table = allocbench.rows(records)
    summary = allocbench.summary(records)
    print('\n'.join(table + [''] + summary))
    if args.out:
        atomic_text(args.out, '\n'.join(table + [''] + [f'- {line}' for line in summary])
                    + '\n')
    return 0


def bench_range(args) -> int:
    from . import rangebench
    settings, records = _settings(args), []
    for scenario in rangebench.maps():
        records += rangebench.fly_ranges(scenario, settings)
        print(f'{scenario.name}: ' + ', '.join(
            f"{r['range']:g}: TTR {r['ttr']} DT {r['dt']:.1f}" for r in records[-len(
                rangebench.RANGES):]), flush=True)
    table = rangebench.rows(records)
    print('\n'.join(table))
    three = [s for s in rangebench.maps() if s.n_uavs == 3]
    losses = rangebench.loss_rows(rangebench.fly_losses(three, settings))
    print('\n'.join(losses))
    if args.out:
        atomic_text(args.out, '\n'.join(table + ['', 'With a UAV lost:', ''] + losses) + '\n')
        rangebench.plot(records, Path(args.out).with_suffix('.png'))
    return 0


def bench_mission(args) -> int:
    from . import missionbench

    planner = 'economic' if args.planner == 'both' else args.planner
    runs = [r for r in missionbench.RUNS
            if args.sizes is None or _uav_count(r.config) in args.sizes]
    records = _rows_as_they_come(missionbench.rows,
                                 (lambda run=run: missionbench.fly_mission(run, planner)
                                  for run in runs))
    if records is None:
        return 1
    if args.out:
        atomic_text(args.out, '\n'.join(missionbench.rows(records)) + '\n')
        missionbench.plot(records, Path(args.out).with_suffix('.png'))
    return 0


def bench_dds(args) -> int:
    from . import ddsbench

    records = _rows_as_they_come(ddsbench.rows, (lambda n=n: ddsbench.run(n)
                                                 for n in ddsbench.SUBSCRIBERS))
    if records is None:
        return 1
    if args.out:
        atomic_text(args.out, '\n'.join(ddsbench.rows(records)) + '\n')
    return 0


def _rows_as_they_come(rows, runs) -> list[dict] | None:
    """Print the table's header, then each run's row as it finishes; None (the error on
    stderr) if a run failed."""
    records = []
    print('\n'.join(rows([])))
    for measure in runs:
        try:
            records.append(measure())
        except RuntimeError as error:
            print(error, file=sys.stderr)
            return None
        print(rows(records)[-1], flush=True)
    return records


def _uav_count(config: str) -> int:
    return load_scenario(ROOT / config).n_uavs


def bench_train(args) -> int:
    scenario = load_scenario(args.scenario)
    settings = _settings(args)
    episodes = args.episodes if args.episodes is not None \
        else 4 * settings.learning.parallel_episodes
    planners = PLANNERS if args.planner == 'both' else (args.planner,)
    print(f'scenario {scenario.name}: {scenario.width}x{scenario.length}, '
          f'{scenario.n_uavs} UAVs, {scenario.n_pois} POIs, {len(scenario.no_fly_zones)} NFZ '
          f'cells; {settings.learning.parallel_episodes} parallel episodes')
    from .trainer import Trainer
    for planner in planners:
        Trainer(scenario, settings, planner).train(settings.learning.parallel_episodes)  # JIT
        trainer = Trainer(scenario, settings, planner)
        started = time.perf_counter()
        stats = trainer.train(episodes)
        seconds = time.perf_counter() - started
        rate = stats.agent_steps / seconds
        iteration = seconds * PAPER_EPISODES / max(stats.episodes, 1)
        print(f'{planner:>9}: {rate:,.0f} agent-steps/s '
              f'({rate / AUTHORS_AGENT_STEPS:.1f}x the authors\' ~100k), '
              f'{stats.episodes / seconds:,.0f} episodes/s, '
              f'one paper iteration ({PAPER_EPISODES:,} episodes) ~{iteration:.1f} s')
    return 0


COMMANDS = {'scenario': cmd_scenario, 'train': cmd_train, 'fly': cmd_fly, 'tables': cmd_tables,
            'params': cmd_params, 'keys': cmd_keys, 'check': cmd_check, 'outcome': cmd_outcome,
            'evaluate': cmd_evaluate, 'bench': cmd_bench}

if __name__ == '__main__':
    sys.exit(main())
