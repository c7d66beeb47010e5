"""A mission's messages as a ROS 2 MCAP recording.

Every transmission on its topic, as ``std_msgs/msg/String`` in CDR with its ``ros2msg``
schema (the ``ros2`` profile of MCAP, as rosbag2 writes it), stamped with the mission's
clock: what ``ros2 bag``, Foxglove and the ``mcap`` / ``rosbags`` readers open. Written by
the ``mcap-ros2-support`` library, to a temporary file renamed into place when complete.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

STRING = ('std_msgs/msg/String', 'string data')
"""The type of every topic: the JSON text of one transmission (see messages.encode)."""


class Recorder:
    """``with Recorder(path) as rec: rec.record(topic, text, seconds)``."""

    def __init__(self, path):
        from mcap_ros2.writer import Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self._tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f'.{self.path.name}.',
                                         suffix='.tmp')
        self._file = os.fdopen(fd, 'wb')
        self._writer = Writer(self._file)
        self._schema = self._writer.register_msgdef(*STRING)
        self.messages = 0

    def record(self, topic: str, text: str, seconds: float) -> None:
        stamp = round(seconds * 1e9)
        self._writer.write_message(topic, self._schema, {'data': text}, log_time=stamp,
                                   publish_time=stamp, sequence=self.messages)
        self.messages += 1

    def close(self) -> None:
        self._writer.finish()
        self._file.close()
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(self._tmp, 0o666 & ~umask)    # mkstemp made it private
        os.replace(self._tmp, self.path)

    def discard(self) -> None:
        self._file.close()
        Path(self._tmp).unlink(missing_ok=True)

    def __enter__(self) -> 'Recorder':
        return self

    def __exit__(self, kind, error, trace) -> None:
        if kind is None:
            self.close()
        else:
            self.discard()
