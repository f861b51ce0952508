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

"""replay_node: publish the topics of a recorded bag again, at the recorded pace.

Like ``ros2 bag play``, but a node of this suite: the recorded CDR bytes go out
unchanged (``publish_raw``) with each topic's recorded type and offered QoS. Recorded
names are published relative to the node namespace, so ``-r __ns:=/replay`` moves the
whole set and ``-r /uav/rss:=/other/rss`` moves one topic.

Parameters (``-p NAME:=VALUE``):

- ``bag`` (string, required): a ``.mcap`` file or a rosbag2 bag directory.
- ``rate`` (float, 1.0): playback speed; 1.0 keeps the recorded timing (log times),
  2.0 is twice as fast, 0 publishes as fast as possible.
- ``loop`` (bool, false): start again at the end, until SIGINT/SIGTERM.
- ``delay`` (float, 1.0 s): wait before the first message, so subscribers can match.
- ``wait_subscribers`` (int, 0): before playing, also wait until every topic has at
  least this many matched subscribers (``ros2 bag play`` leaves this to ``delay``).
- ``topics`` (string list, all): replay only these recorded topic names.

Topics whose type the transport cannot publish are skipped with a warning. The node
exits when the bag is done (code 0); a bad bag or parameter exits with code 2.

For example:

    replay_node --ros-args -p bag:=run.mcap -p rate:=2.0
    replay_node --ros-args -p bag:=run.mcap -p rate:=0 -r __ns:=/replay
"""

import time

from .. import transport
from ..bag import BagError, open_bag
from ..bag.qos import PROFILES
from ..transport.common import shutdown_event
from .common import bad_parameter, bag_notices_to
from .recorder_node import TOPICS, TRUTH_TOPIC

__all__ = ['ReplayNode', 'main', 'publisher_qos']

DEFAULTS = {'bag': '', 'rate': 1.0, 'loop': False, 'delay': 1.0, 'wait_subscribers': 0,
            'topics': ['']}
DESCRIPTIONS = {
    'bag': 'a .mcap file or a bag directory (required)',
    'rate': 'playback speed (0 = as fast as possible)',
    'loop': 'start again at the end',
    'delay': 'seconds before the first message',
    'wait_subscribers': 'also wait until every topic has this many subscribers',
    'topics': "replay only these recorded topic names ([''] = all)",
}
"""What ``ros2 param describe`` says of each parameter (msg_docs/nodes.md says more)."""
# Played as fast as possible, a reliable keep-last-10 writer overwrites samples a
# subscriber has not acknowledged yet; a deeper writer history loses none of them.
# (History depth takes no part in QoS matching.)
FAST_DEPTH = 1000
_LINGER_S = 0.5  # after the last message: let reliable deliveries finish
_TICK_S = 0.05
_WAIT_WARN_S = 5.0  # wait_subscribers: say again which topics still lack subscribers
# The topic contract (msg_docs/topics.md): name (under any namespace) -> (type, QoS profile).
CONTRACT = {rel: (ros_type, profile) for rel, ros_type, profile in TOPICS + (TRUTH_TOPIC,)}
CONTRACT['trainer/checkpoint'] = ('std_msgs/msg/String', 'latched')


def contract_qos(name: str, ros_type: str) -> list:
    """Return the contract's offered profile of a recorded topic, [] for one outside it.

    Matched by the name's tail (``/uav2/uav/path`` is ``uav/path`` under ``/uav2``) and the type.
    """
    for rel, (want_type, profile) in CONTRACT.items():
        if (name == '/' + rel or name.endswith('/' + rel)) and ros_type == want_type:
            return [dict(PROFILES[profile])]
    return []


def _check(values):
    if not values['bag']:
        return "parameter 'bag' is required: -p bag:=FILE.mcap (or a bag directory)"
    if not values['rate'] >= 0:
        return f"parameter 'rate' = {values['rate']!r}: must be >= 0 (0 = as fast as possible)"
    if not values['delay'] >= 0:
        return f"parameter 'delay' = {values['delay']!r}: must be >= 0 seconds"
    if values['wait_subscribers'] < 0:
        return f"parameter 'wait_subscribers' = {values['wait_subscribers']}: must be >= 0"
    return None


def publisher_qos(recorded: list, fast: bool) -> 'transport.QoS':
    """Return the transport QoS of a recorded topic from its offered profiles (the first)."""
    qos = recorded[0] if recorded else {}
    depth = qos.get('depth')
    depth = depth if isinstance(depth, int) and not isinstance(depth, bool) and depth > 0 else 10
    latched = qos.get('durability') == 'transient_local'
    reliable = qos.get('reliability') != 'best_effort'
    if fast and not latched:
        depth = max(depth, FAST_DEPTH)
    return transport.QoS(depth=depth, reliable=reliable, transient_local=latched)


class ReplayNode:
    """Opens the bag, makes one publisher per topic; ``spin`` plays it."""

    def __init__(self, args=None):
        self.node = transport.create_node('replay_node', args)
        self.logger = self.node.logger
        p = self.node.declare_parameters(DEFAULTS, validate=_check, descriptions=DESCRIPTIONS)
        self.rate, self.loop, self.delay = p['rate'], p['loop'], p['delay']
        self.wait_subscribers = p['wait_subscribers']
        with bad_parameter('bag', p['bag'], BagError), bag_notices_to(self.logger):
            self.bag = open_bag(p['bag'])
        only = [t for t in p['topics'] if t]
        unknown = [t for t in only if t not in self.bag.topics]
        if unknown:
            raise transport.ParameterError(
                f"parameter 'topics': {unknown[0]!r} is not in {p['bag']} (topics: "
                f"{', '.join(sorted(self.bag.topics))})")
        self.publishers = {}
        from_contract = []
        for name, info in sorted(self.bag.topics.items()):
            if only and name not in only:
                continue
            if info.message_encoding != 'cdr':
                self.logger.warning(f'{name}: message encoding {info.message_encoding!r} '
                                    'is not CDR; skipped')
                continue
            offered = info.qos
            if not offered:
                # No recorded QoS (a bag written by rosbags, say): the contract's for its topics,
                # else what `ros2 bag play` uses, the default profile (reliable, volatile, 10).
                offered = contract_qos(name, info.type)
                if offered:
                    q = offered[0]
                    from_contract.append(
                        f"{name} ({q['reliability']}, {q['durability']}, depth {q['depth']})")
            try:
                self.publishers[name] = self.node.create_publisher(
                    info.type, name.lstrip('/'), publisher_qos(offered, self.rate == 0))
            except (transport.TransportError, ValueError) as err:
                self.logger.warning(f'{name}: cannot publish {info.type} ({err}); skipped')
        if not self.publishers:
            self.bag.close()
            raise transport.ParameterError(
                f"parameter 'bag' = {p['bag']!r}: no topic this transport can publish "
                f"(topics: {', '.join(sorted(self.bag.topics)) or 'none'})")
        if from_contract:
            self.logger.info(f'{len(from_contract)} topics have no recorded QoS: offering '
                             'the topic contract\'s (msg_docs/topics.md), e.g. '
                             f'{from_contract[0]}; any other topic without one gets the '
                             'default profile (reliable, volatile, depth 10)')
        self.published = 0
        count = sum(self.bag.topics[n].count for n in self.publishers)
        pace = 'as fast as possible' if self.rate == 0 else f'at {self.rate:g}x'
        self.logger.info(f'replaying {count} messages on {len(self.publishers)} topics from '
                         f'{p["bag"]} {pace}{" in a loop" if self.loop else ""}'
                         f'{" (truncated file)" if self.bag.truncated else ""}')

    # run_node spins whatever has spin/shutdown: here spinning is playing.

    def _stopped(self) -> bool:
        return shutdown_event.is_set()

    def _wait_until(self, deadline: float) -> bool:
        """Sleep (serving the node) until ``deadline`` (monotonic s); False if stopped."""
        while True:
            if self._stopped():
                return False
            left = deadline - time.monotonic()
            if left <= 0:
                return True
            self.node.spin_once(min(left, _TICK_S))

    def _wait_for_subscribers(self) -> bool:
        began = time.monotonic()
        said = None
        while True:
            short = {n: pub.get_subscription_count() for n, pub in self.publishers.items()
                     if pub.get_subscription_count() < self.wait_subscribers}
            if not short:
                return True
            if said is None:
                said = time.monotonic()
                self.logger.info(f'waiting for {self.wait_subscribers} subscriber(s) on '
                                 f'{len(short)} topics, e.g. {next(iter(short))}')
            elif time.monotonic() - said >= _WAIT_WARN_S:
                said = time.monotonic()
                counts = ', '.join(f'{n} ({c})' for n, c in list(short.items())[:4])
                more = ' ...' if len(short) > 4 else ''
                self.logger.warning(
                    f'still waiting after {said - began:.0f} s for {self.wait_subscribers} '
                    f'subscriber(s) on {len(short)} topics: {counts}{more}; a subscriber '
                    'whose QoS does not match the offered one is never counted')
            if not self._wait_until(time.monotonic() + _TICK_S):
                return False

    def play_once(self) -> bool:
        """Publish the bag through once; False when interrupted."""
        if not self._wait_until(time.monotonic() + self.delay):
            return False
        if self.wait_subscribers and not self._wait_for_subscribers():
            return False
        first = None
        start = time.monotonic()
        for topic, log_time, data in self.bag.messages(list(self.publishers)):
            if self.rate > 0:
                if first is None:
                    first = log_time
                # File order is the recorder's order; a log time that goes backwards is
                # published at once rather than re-ordered.
                if not self._wait_until(start + (log_time - first) / 1e9 / self.rate):
                    return False
            elif self._stopped():
                return False
            self.publishers[topic].publish_raw(data)
            self.published += 1
        return True

    def spin(self):
        while self.play_once() and self.loop:
            pass
        if not self._stopped():
            self._wait_until(time.monotonic() + _LINGER_S)
        self.logger.info(f'published {self.published} messages')

    def shutdown(self):
        self.bag.close()
        self.node.shutdown()


def main(args=None):
    return transport.run_node(ReplayNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
