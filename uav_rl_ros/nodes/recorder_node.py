# Copyright 2025 uav_rl_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""recorder_node: record a tracking run into a rosbag2-compatible MCAP bag.

Subscribes, without decoding, to every tracking topic of ``msg_docs/topics.md``
(names relative to the node namespace, so ``-r __ns:=/uav2`` records that run, and each
topic can be remapped with ``-r``) and writes the CDR bytes as they arrived, so
``ros2 bag info``/``play``, Foxglove and rosbags read the file. The episode's hidden
truth, which sim_node latches on ``/sim/truth``, becomes the MCAP metadata record
``uav_rl_ros.episode.<id>`` (scenario, users, powers, start, channel; each value JSON),
which is where ``uav-rl replay`` finds it to recompute the optimum.

Parameters (``-p NAME:=VALUE``):

- ``output`` (string, default ``tracking_<date>_<time>.mcap`` in the working directory,
  or ``tracking_<date>_<time>`` with ``bag_dir``): the file, or the bag directory.
- ``bag_dir`` (bool, false): write a bag directory with ``metadata.yaml`` (what
  ``ros2 bag record`` makes) instead of a single ``.mcap`` file.
- ``record_path`` (bool, true) / ``record_markers`` (bool, true): also record
  ``/uav/path`` / ``/users/markers`` (the largest messages, for viewers only).
- ``overwrite`` (bool, false): replace an existing file.
- ``compression`` (``zstd`` | ``lz4`` | ``none``): chunk compression.
- ``flush_interval_s`` (float, 0.5): a chunk is written out at the latest this long
  after its first message, so a ``kill -9`` loses at most about that much.
- ``drop_repeats`` (bool, true): leave out a ``/uav/rss`` identical to the one before
  it. That is sim_node re-publishing a slot whose move went missing (``retransmit_s``);
  recorded twice, the slot would read as the start of a new episode.

Log time is the receive time, made strictly increasing in callback order; publish time
is the DDS source timestamp, the publisher's clock when it wrote the sample (as rosbag2
records it). The tracking reader matches slots in publish-time order, so a sample that
arrives late (a reliable retransmission under load, after samples of other topics
published later) still lands in its own slot.
SIGINT/SIGTERM close the bag cleanly (summary, ``rosbag2`` metadata record, and
``metadata.yaml`` for a bag directory).

For example:

    recorder_node --ros-args -p output:=run.mcap
    recorder_node --ros-args -p output:=run_bag -p bag_dir:=true -r __ns:=/uav2
"""

from datetime import datetime
import os
from pathlib import Path
import threading
import time

from .. import transport
from ..bag import BagError, BagWriter
from ..bag.cdr import decode_string
from ..bag.errors import CdrError
from ..bag.tracking import EPISODE_METADATA_PREFIX, truth_record
from ..bag.writer import COMPRESSIONS
from .common import bad_parameter

__all__ = ['TOPICS', 'TRUTH_TOPIC', 'TrackingRecorder', 'default_output', 'main',
           'truth_metadata']

# (name relative to the node namespace, type, QoS profile of the topic contract)
TOPICS = (
    ('uav/cmd_move', 'geometry_msgs/msg/Twist', 'reliable'),
    ('uav/rss', 'std_msgs/msg/Float64MultiArray', 'reliable'),
    ('uav/reward', 'std_msgs/msg/Float64', 'reliable'),
    ('uav/pose', 'geometry_msgs/msg/PointStamped', 'reliable'),
    ('uav/path', 'nav_msgs/msg/Path', 'latched'),
    ('users/markers', 'visualization_msgs/msg/MarkerArray', 'latched'),
    ('uav/episode', 'std_msgs/msg/String', 'latched'),
)
TRUTH_TOPIC = ('sim/truth', 'std_msgs/msg/String', 'latched')
# The reader side keeps more than the publishers' depth: in lockstep a slot's messages
# and an episode's end and next start arrive in one burst, and a keep-last-1 reader
# history would drop the older of two unread latched samples.
READER_DEPTH = 1000
# Truth keys the tracking reader decodes as arrays under these names.

DEFAULTS = {
    'output': '',
    'bag_dir': False,
    'record_path': True,
    'record_markers': True,
    'overwrite': False,
    'compression': 'zstd',
    'flush_interval_s': 0.5,
    'drop_repeats': True,
}
DESCRIPTIONS = {
    'output': "the file (or bag directory); '' = tracking_<date>_<time>.mcap",
    'bag_dir': 'write a bag directory with metadata.yaml, as ros2 bag record',
    'record_path': 'also record /uav/path',
    'record_markers': 'also record /users/markers',
    'overwrite': 'replace an existing file',
    'compression': 'chunk compression: zstd, lz4 or none',
    'flush_interval_s': 'a chunk is written at the latest this long after its first message',
    'drop_repeats': 'leave out a /uav/rss identical to the one before (a retransmission)',
}
"""What ``ros2 param describe`` says of each parameter (msg_docs/nodes.md says more)."""


def _check(values):
    if values['compression'] not in COMPRESSIONS:
        return (f"parameter 'compression' = {values['compression']!r}: use one of "
                f"{', '.join(COMPRESSIONS)}")
    if not values['flush_interval_s'] > 0:
        return (f"parameter 'flush_interval_s' = {values['flush_interval_s']!r}: must be "
                '> 0 seconds')
    out = values['output']
    if out and not values['bag_dir'] and not out.endswith('.mcap'):
        return (f"parameter 'output' = {out!r}: a single-file bag must end in .mcap "
                '(or set bag_dir:=true for a bag directory)')
    return None


def default_output(bag_dir: bool, now=None) -> str:
    """``tracking_<date>_<time>`` (+ ``.mcap`` for a single file), in the working dir."""
    stamp = (now or datetime.now()).strftime('%Y-%m-%d_%H-%M-%S')
    return f'tracking_{stamp}' if bag_dir else f'tracking_{stamp}.mcap'


def truth_metadata(text: str):
    """Return ``(record name, {key: JSON text})`` of a /sim/truth message; or ValueError.

    The record is ``bag.tracking.truth_record``'s, which readers decode the same way.
    """
    episode, data = truth_record(text)
    return f'{EPISODE_METADATA_PREFIX}{episode}', data


class TrackingRecorder:
    """The recording logic without middleware: messages and truths in, a bag out.

    ``topics`` maps the recorded (resolved) topic names to ``(type, QoS profile)``.
    Thread-safe, so a multi-threaded executor may call it from several callbacks.
    """

    def __init__(self, path, topics: dict, *, bag_dir=False, compression='zstd',
                 flush_interval_s=0.5, overwrite=False, custom_data=None, repeat_topics=()):
        self.writer = BagWriter(path, bag_dir=bag_dir, compression=compression,
                                flush_interval_s=flush_interval_s, overwrite=overwrite,
                                custom_data=custom_data)
        self.path = Path(path)
        for name, (ros_type, profile) in topics.items():
            self.writer.add_topic(name, ros_type, profile)
        self._lock = threading.Lock()
        self._last_ns = 0
        self._last_payload = {name: None for name in repeat_topics}
        self.messages = 0
        self.truths = 0
        self.repeats = 0

    def _receive_time(self) -> int:
        # Wall-clock receive time (what rosbag2 logs), never going backwards, so file
        # order, log order and callback order agree even across a clock step.
        now = time.time_ns()
        with self._lock:
            if now <= self._last_ns:
                now = self._last_ns + 1
            self._last_ns = now
            return now

    def message(self, topic: str, data, publish_ns: int = 0) -> bool:
        """Record one message of ``topic`` as received (CDR bytes); False if left out.

        ``publish_ns`` is the DDS source timestamp (0: unknown, the receive time is used).
        For the ``repeat_topics``, a payload identical to that topic's previous one is
        left out (a retransmission).
        """
        data = bytes(data)
        if topic in self._last_payload:
            with self._lock:
                if self._last_payload[topic] == data:
                    self.repeats += 1
                    return False
                self._last_payload[topic] = data
        t = self._receive_time()
        self.writer.write(topic, data, t, publish_ns or t)
        self.messages += 1
        return True

    def truth(self, data) -> str:
        """Record one /sim/truth message (CDR std_msgs/String); returns the record name."""
        name, record = truth_metadata(decode_string(bytes(data)))
        self.writer.add_metadata(name, record)
        self.truths += 1
        return name

    def close(self) -> None:
        self.writer.close()


class RecorderNode:
    """The node: parameters, one raw subscription per topic, the recorder."""

    def __init__(self, args=None):
        self.node = transport.create_node('recorder_node', args)
        self.logger = self.node.logger
        p = self.node.declare_parameters(DEFAULTS, validate=_check, descriptions=DESCRIPTIONS)
        wanted = [t for t in TOPICS
                  if not (t[0] == 'uav/path' and not p['record_path'])
                  and not (t[0] == 'users/markers' and not p['record_markers'])]
        names = {rel: self.node.resolve_topic(rel) for rel, _, _ in wanted + [TRUTH_TOPIC]}
        output = p['output'] or default_output(p['bag_dir'])
        ns = self.node.namespace
        with bad_parameter('output', output, BagError):
            self.recorder = TrackingRecorder(
                output, {names[rel]: (ros_type, profile) for rel, ros_type, profile in wanted},
                bag_dir=p['bag_dir'], compression=p['compression'],
                flush_interval_s=p['flush_interval_s'], overwrite=p['overwrite'],
                custom_data={'recorded_by': 'uav_rl_ros recorder_node', 'namespace': ns},
                repeat_topics=[names['uav/rss']] if p['drop_repeats'] else [])
        self.output = os.path.abspath(output)
        for rel, ros_type, profile in wanted:
            self.node.create_subscription(ros_type, rel, self._writer_for(names[rel]),
                                          _reader_qos(profile), raw=True, stamped=True)
        self.node.create_subscription(TRUTH_TOPIC[1], TRUTH_TOPIC[0], self._on_truth,
                                      _reader_qos(TRUTH_TOPIC[2]), raw=True)
        self.logger.info(f'recording {len(wanted)} topics under {ns} (+ {names["sim/truth"]} '
                         f'as metadata) to {self.output}')

    def _writer_for(self, topic):
        record = self.recorder.message

        def callback(data, source_ns):
            try:
                record(topic, data, source_ns)
            except BagError as err:   # the disk filled, the bag was closed: say so, go on
                self.logger.warn_throttled(f'write:{topic}', 5.0, f'{topic}: {err}')
        return callback

    def _on_truth(self, data):
        try:
            self.recorder.truth(data)
        except (ValueError, CdrError, BagError) as err:
            self.logger.warn_throttled('truth', 5.0, f'/sim/truth: {err} (not recorded)')

    def close(self):
        rec = self.recorder
        rec.close()
        repeats = f', {rec.repeats} repeated /uav/rss left out' if rec.repeats else ''
        self.logger.info(f'closed {self.output}: {rec.messages} messages, '
                         f'{rec.truths} episode truths{repeats}')


def _reader_qos(profile: str):
    base = transport.LATCHED if profile == 'latched' else transport.RELIABLE
    return base.with_depth(READER_DEPTH)


def main(args=None):
    built = []

    def build(argv):
        node = RecorderNode(argv)
        built.append(node)
        return node

    try:
        return transport.run_node(build, args)
    finally:
        # After spinning stops (SIGINT/SIGTERM, shutdown): finish the file.
        for node in built:
            node.close()


if __name__ == '__main__':
    raise SystemExit(main())
