"""A mission's messages as a ROS 2 MCAP recording.

Every message on its topic, with its ROS 2 type and that type's definition (the ``ros2msg``
schema and CDR of the ``ros2`` profile of MCAP, as rosbag2 writes them), stamped with the
mission's clock: what ``ros2 bag``, Foxglove and the ``mcap`` / ``rosbags`` readers open.
The swarm's own topics carry ``std_msgs/msg/String`` (the JSON of one transmission, see
``messages.encode``). Written by the ``mcap`` library (zstd chunks, CRCs), messages encoded
by ``mcap-ros2-support``, each channel with the ``offered_qos_profiles`` the profile asks
for, into a :class:`~replanner_world.fields.Staged` file: a recording is whole or not
there.

:func:`read_recording` reads one back with the same library; :func:`check_recording`
recomputes a mission's metrics from it alone.
"""
from __future__ import annotations

import io
import json
import struct
import zlib
from collections import Counter
from pathlib import Path

from replanner_msgs_py.messages import ActionReport, Tick, decode
from replanner_msgs_py.schema import InputError

from .metrics import replay
from .rules import N_ACTIONS
from .scenario import scenario_from_json

STRING = ('std_msgs/msg/String', 'string data')
"""The type of the swarm's topics and its definition."""
RESULT_TOPIC = '/world/result'


class Recorder:
    """Records into an open binary file; :meth:`finish` writes the summary."""

    def __init__(self, handle):
        from mcap.writer import CompressionType, Writer

        self._writer = Writer(handle, compression=CompressionType.ZSTD)
        self._writer.start(profile='ros2', library='replanner: mcap, mcap-ros2-support')
        self._writer.add_metadata('rosbag2', {'ROS_DISTRO': 'jazzy'})   # as rosbag2 writes
        self._schemas = {}
        """Type name -> (schema id, CDR encoder)."""
        self._channels = {}
        self.messages = 0

    def record(self, topic: str, text: str, seconds: float) -> None:
        """One transmission of the swarm (a JSON text) at ``seconds`` on the mission clock."""
        self.record_message(topic, *STRING, {'data': text}, round(seconds * 1e9))

    def record_message(self, topic: str, type_name: str, definition: str, message,
                       stamp_ns: int, qos: str = '') -> None:
        """Any message (a mapping, or a ROS message object) of type ``type_name``; ``qos``:
        the topic's ``offered_qos_profiles`` as rosbag2 writes them (empty: not known, a
        player offers its default)."""
        topic = '/' + topic.lstrip('/')     # names as rosbag2 records them
        if type_name not in self._schemas:
            # The CDR encoder mcap-ros2-support's own writer uses; its writer cannot give a
            # channel the metadata of the ros2 profile.
            from mcap_ros2._dynamic import serialize_dynamic
            schema = self._writer.register_schema(type_name, 'ros2msg', definition.encode())
            self._schemas[type_name] = (schema, serialize_dynamic(type_name,
                                                                  definition)[type_name])
        schema, encode = self._schemas[type_name]
        if topic not in self._channels:
            self._channels[topic] = self._writer.register_channel(
                topic, 'cdr', schema, {'offered_qos_profiles': qos})
        self._writer.add_message(self._channels[topic], stamp_ns, encode(message), stamp_ns,
                                 self.messages)
        self.messages += 1

    def finish(self) -> None:
        self._writer.finish()


def read_recording(path, topics) -> list[tuple[str, str]]:
    """(topic, text) of every ``std_msgs/String`` message on ``topics`` in the recording, in
    log-time order, read by the ``mcap`` reader with its ROS 2 decoder, every chunk's CRC
    checked."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = Path(path).resolve()
    try:
        data = path.read_bytes()
        _check_summary(data)
        reader = make_reader(io.BytesIO(data), validate_crcs=True,
                             decoder_factories=[DecoderFactory()])
        return [(channel.topic, decoded.data) for _, channel, _, decoded in
                reader.iter_decoded_messages(topics=list(topics), log_time_order=True)]
    except FileNotFoundError:
        raise InputError(str(path), 'no such recording') from None
    except Exception as error:  # noqa: BLE001 - whatever a damaged file makes the readers raise
        why = str(error) or type(error).__name__
        raise InputError(str(path), f'not a readable MCAP recording: {why}') from None


FOOTER = struct.Struct('<BQQQI')
"""The MCAP footer record: opcode, length, summary start, summary offset start, summary
CRC (then the closing magic, 8 bytes)."""


def _check_summary(data: bytes) -> None:
    """The summary section's CRC, which the ``mcap`` reader leaves unchecked (it checks the
    chunks'): a damaged index would otherwise go unnoticed."""
    if len(data) < FOOTER.size + 8:
        raise ValueError('too short for an MCAP file')
    end = len(data) - 8
    _, _, start, _, crc = FOOTER.unpack_from(data, end - FOOTER.size)
    if crc and start:
        if not 0 < start < end or zlib.crc32(data[start:end - 4]) != crc:
            raise ValueError('the summary section fails its CRC')


def check_recording(path) -> tuple[dict, dict, list[str]]:
    """The result a recording holds; what its ticks and action reports give under the
    rules, from the recording alone (paths, visits, GC, TTR, DT, collisions and NFZ
    violations; EAR needs the reward settings, which a recording does not carry); and
    where the recording contradicts itself (ticks that break the rules or show the POIs
    elsewhere than the scenario has them, moves without a report)."""
    path = Path(path).resolve()
    texts = read_recording(path, (RESULT_TOPIC, '/world/tick', '/world/action'))
    results = [text for topic, text in texts if topic == RESULT_TOPIC]
    if not results:
        raise InputError(f'{path}: {RESULT_TOPIC}', 'no result: the mission did not end while '
                                                    'it was recorded')
    try:
        result = json.loads(results[-1])
        scenario = scenario_from_json(result['scenario'], f'{path}: result.scenario')
    except (ValueError, TypeError, KeyError) as error:
        if isinstance(error, InputError):
            raise
        raise InputError(f'{path}: {RESULT_TOPIC}', f'not a result document: {error}') from None
    ticks, reports = _mission_messages(texts, path)
    paths, missed = _paths(scenario, ticks)
    problems = _unreported(paths, reports, missed) + _misreported(scenario, paths, reports)
    try:
        again = replay({'scenario': result['scenario'], 'paths': paths})
        problems += _tick_problems(scenario, ticks, again['visits'])
    except InputError as error:
        problems.append(f'the ticks make a move the rules forbid: {error.problem} '
                        f'({error.field.replace("result.", "")})')
        again = {}
    again['paths'] = paths
    again['nfz_violations'] = _violations(scenario, paths, reports)
    return result, again, problems
def _mission_messages(texts, path):
    """The ticks of the mission that ended (its epoch's: a recording may hold others) and
    the first report of each UAV for each step (the one the world applies)."""
    envelopes = []
    for topic, text in texts:
        if topic == RESULT_TOPIC:
            continue
        try:
            envelopes.append(decode(text))
        except InputError:
            continue        # a malformed message was on the wire; the world dropped it too
    ended = [e.epoch for e in envelopes if isinstance(e.message, Tick) and e.message.done]
    if not ended:
        raise InputError(f'{path}: /world/tick', 'no tick ends the mission')
    ticks, reports = [], {}
    for envelope in envelopes:
        m = envelope.message
        if envelope.epoch != ended[-1]:
            continue
        if isinstance(m, Tick):
            ticks.append(m)
        elif isinstance(m, ActionReport):
            reports.setdefault((m.uav, m.step), m.action)
    return ticks, reports


def _paths(scenario, ticks) -> tuple[list[list[list[int]]], set]:
    """Each UAV's path: its cell at every step at whose first tick it was alive (a UAV
    back from being lost holds its cell for the steps it missed); and those steps it
    missed, as (UAV, step) pairs."""
    paths = [[list(c)] for c in scenario.uav_starts]
    missed = set()
    first = {}
    for tick in ticks:
        first.setdefault(tick.step, tick)
    for step in sorted(first):
        if step == 0:
            continue
        for u, (cell, alive) in enumerate(zip(first[step].cells, first[step].alive)):
            if alive:
                path = paths[u]
                if len(path) < step:        # back from being lost
                    missed.update((u, t) for t in range(len(path) - 1, step))
                path.extend([path[-1]] * (step - len(path)))
                path.append(list(cell))
    return paths, missed


def _tick_problems(scenario, ticks, visits) -> list[str]:
    """Ticks that contradict the rules, or each other: a tick of a step whose UAV cells
    differ from its first, or whose POIs, visits still needed or last POI change are not
    what the scenario and the visits give at that step."""
    out, expected = [], {}
    for tick in ticks:
        if tick.step not in expected:
            expected[tick.step] = (tick.cells, *_expected_tick(scenario, tick.step, visits))
        cells, pois, remaining, board = expected[tick.step]
        for wrong, what in ((tick.cells != cells, 'UAV cells other than its first'),
                            (tuple(tick.pois) != pois, 'the POIs elsewhere than the scenario '
                                                      'has them'),
                            (tuple(tick.remaining) != remaining, 'visits still needed other '
                                                                'than the visits give'),
                            (tick.board != board, f'the last POI change at step '
                                                  f'{tick.board}, not {board}')):
            if wrong:
                out.append(f'a tick of step {tick.step} shows {what}')
    return out[:5] + ([f'... and {len(out) - 5} more'] if len(out) > 5 else [])


def _expected_tick(scenario, step: int, visits) -> tuple:
    """What the rules say a tick of ``step`` shows: the POIs, the visits each still needs,
    the last POI change."""
    done = Counter(v['poi'] for v in visits if v['step'] <= step)
    remaining = tuple(need - done[j] if scenario.appear_steps[j] <= step else 0
                      for j, need in enumerate(scenario.redundancy))
    pois = scenario.board_cells(step) if scenario.dynamic else ()
    return pois, remaining, scenario.last_change(step)


def _misreported(scenario, paths, reports) -> list[str]:
    """Action reports whose move is not the one the ticks show."""
    grid = scenario.grid
    wrong = [(u, t, reports[(u, t)]) for u, path in enumerate(paths)
             for t in range(len(path) - 1) if (u, t) in reports
             and 0 <= reports[(u, t)] < N_ACTIONS
             and grid.next_cell[grid.index(path[t]), reports[(u, t)]] != grid.index(path[t + 1])]
    return [f"UAV {u}'s report for step {t} (action {a}) is not the move the ticks show"
            for u, t, a in wrong[:5]] + \
        ([f'... and {len(wrong) - 5} more'] if len(wrong) > 5 else [])


def _unreported(paths, reports, missed) -> list[str]:
    """Steps a UAV made (not those it missed while lost) with no action report of it."""
    missing = [(u, t) for u, path in enumerate(paths) for t in range(len(path) - 1)
               if (u, t) not in reports and (u, t) not in missed]
    return [f'no action report of UAV {u} for step {t}' for u, t in missing[:5]] + \
        ([f'... and {len(missing) - 5} more steps without one'] if len(missing) > 5 else [])


def _violations(scenario, paths, reports) -> int:
    """Moves the rules refused, of the reports the world applied: a UAV's report for step
    ``t`` counts when its path goes on to step ``t + 1``."""
    grid = scenario.grid
    count = 0
    for u, path in enumerate(paths):
        for t in range(len(path) - 1):
            action = reports.get((u, t))
            if action is not None and 0 <= action < N_ACTIONS:
                count += bool(grid.refused[grid.index(path[t]), action])
    return count
