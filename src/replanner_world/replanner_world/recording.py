"""A mission's messages as a ROS 2 MCAP recording.

Every transmission on its topic, as ``std_msgs/msg/String`` in CDR with its ``ros2msg``
schema (the ``ros2`` profile of MCAP, as rosbag2 writes it), stamped with the mission's
clock: what ``ros2 bag``, Foxglove and the ``mcap`` / ``rosbags`` readers open. Written by
the ``mcap-ros2-support`` library; the caller writes it whole or not at all
(:func:`~replanner_world.fields.atomic_write`).
"""
from __future__ import annotations

STRING = ('std_msgs/msg/String', 'string data')
"""The type of every topic: the JSON text of one transmission (see messages.encode)."""


class Recorder:
    """Records into an open binary file; :meth:`finish` writes the summary."""

    def __init__(self, handle):
        from mcap_ros2.writer import Writer

        self._writer = Writer(handle)
        self._schema = self._writer.register_msgdef(*STRING)
        self.messages = 0

    def record(self, topic: str, text: str, seconds: float) -> None:
        stamp = round(seconds * 1e9)
        self._writer.write_message(topic, self._schema, {'data': text}, log_time=stamp,
                                   publish_time=stamp, sequence=self.messages)
        self.messages += 1

    def finish(self) -> None:
        self._writer.finish()
