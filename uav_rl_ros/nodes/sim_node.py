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

"""sim_node: the simulated world -- users, channel and UAV -- on ROS 2 topics.

It owns the hidden truth (:class:`~uav_rl_ros.nodes.sim_core.SimCore`), flies each
/uav/cmd_move and publishes per slot /uav/reward, /uav/pose, /uav/path and /uav/rss (in
that order; rss last, it triggers policy_node), the episode events on /uav/episode, the
users as /users/markers for RViz and the whole truth of an episode on /sim/truth for
recorders and analysis (no agent subscribes to those two).

Clocks: ``lockstep`` starts once a policy is matched (a /uav/rss reader and a
/uav/cmd_move writer), advances a slot when its move arrives (deterministic: the run
reproduces ``uav-rl eval``), at most ``slot_rate`` slots per second (0 = no cap), and
re-publishes the waiting /uav/rss after ``retransmit_s`` without a move, so a
policy_node that restarts, or a lost move, does not leave it stuck (the answers to
copies it no longer needs are dropped, see ``common.LateCopies``). ``realtime`` ticks at
``slot_rate`` Hz and flies the newest move heard since the last tick, else hovers.

sim_node owns time, as a simulator does: it publishes /clock (each slot's stamp), so
the other nodes may run with ``use_sim_time:=true``; on sim_node itself that is refused.
``frame_id``, ``retransmit_s`` and ``exit_when_done`` can be changed while it runs
(``ros2 param set``); the others are read-only.

    sim_node --ros-args -p scenario:=two-stage -p episodes:=5 -p slot_rate:=0
"""

import ctypes
import json
import math
import sys
import time

from .common import guarded, LateCopies, RSS_MOVE_OFFSET, rss_data, THROTTLE_S
from .sim_core import SimCore
from .. import transport
from ..scenarios import load_scenario, ScenarioError

__all__ = ['DEFAULTS', 'DESCRIPTIONS', 'SimNode', 'check_parameters', 'main']

DEFAULTS = {
    'scenario': 'heterogeneous',
    'seed': 0,
    'episodes': 0,
    'clock': 'lockstep',
    'slot_rate': 10.0,
    'retransmit_s': 0.5,
    'start_delay_s': 0.2,
    'frame_id': 'map',
    'exit_when_done': False,
}
CLOCKS = ('lockstep', 'realtime')
NOMINAL_SLOT_S = 0.1
"""Stamp spacing of lockstep slots when slot_rate is 0 (no real duration exists)."""
SERVICE_S = 0.05
"""Period of the lockstep housekeeping timer (start gate, retransmissions)."""
MAX_START_DELAY_S = 3600.0
"""start_delay_s above an hour is a typo (a value in ms, say), not a discovery wait."""
EXIT_DELAY_S = 0.5
"""exit_when_done waits this long so the last samples reach their readers."""
DESCRIPTIONS = {
    'scenario': 'built-in scenario name or a scenario YAML/JSON file',
    'seed': 'seed of the user draws and the channel, as uav-rl eval --seed',
    'episodes': 'episodes to fly; 0 = forever',
    'clock': 'lockstep (a slot per move) or realtime (a timer at slot_rate)',
    'slot_rate': 'Hz; lockstep: a cap (0 = as fast as moves come); realtime: the tick rate',
    'retransmit_s': 'lockstep: re-publish the waiting /uav/rss after this long (0 = never)',
    'start_delay_s': 'lockstep: from the policy matching to slot 0, for the other endpoints',
    'frame_id': 'frame of /uav/pose, /uav/path and /users/markers',
    'exit_when_done': 'exit once the episodes are flown, instead of idling',
}
"""What ``ros2 param describe`` says of each parameter (msg_docs/nodes.md says more)."""
LIVE = ('frame_id', 'retransmit_s', 'exit_when_done')
"""Parameters ``ros2 param set`` changes while sim_node runs; the rest are read-only."""
CLOCK_SOURCE = ('sim_node is the simulation clock (it publishes /clock); set use_sim_time '
                'on the other nodes')
M_MMAP_THRESHOLD = -3
"""glibc's mallopt parameter number (malloc.h)."""
MMAP_THRESHOLD = 128 * 1024
"""glibc's default mmap threshold, pinned (see :func:`pin_mmap_threshold`)."""


def check_parameters(v: dict):
    """One line naming the first bad parameter value, or None."""
    if v['clock'] not in CLOCKS:
        return f"parameter 'clock' = {v['clock']!r}: use lockstep or realtime"
    rate = v['slot_rate']
    if not math.isfinite(rate) or rate < 0:
        return (f"parameter 'slot_rate' = {rate!r}: must be >= 0 Hz "
                '(0 = as fast as the policy answers, lockstep only)')
    if v['clock'] == 'realtime' and rate == 0:
        return "parameter 'slot_rate' = 0.0: realtime needs a rate > 0 Hz"
    if not math.isfinite(v['retransmit_s']) or v['retransmit_s'] < 0:
        return (f"parameter 'retransmit_s' = {v['retransmit_s']!r}: must be a finite number "
                '>= 0 s (0 = never re-publish)')
    delay = v['start_delay_s']
    if not math.isfinite(delay) or not 0 <= delay <= MAX_START_DELAY_S:
        return (f"parameter 'start_delay_s' = {delay!r}: must be a number in "
                f'[0, {MAX_START_DELAY_S:g}] s')
    if v['episodes'] < 0:
        return f"parameter 'episodes' = {v['episodes']}: must be >= 0 (0 = run forever)"
    if v['seed'] < 0:
        return f"parameter 'seed' = {v['seed']}: must be >= 0"
    if not v['frame_id'].strip():
        return "parameter 'frame_id' = '': must name a frame"
    if v['frame_id'].startswith('/') or any(c.isspace() for c in v['frame_id']):
        # tf2 drops such a frame ("frame_id should not start with a /") and RViz draws nothing
        return (f"parameter 'frame_id' = {v['frame_id']!r}: a tf2 frame has no leading '/' "
                'and no spaces')
    try:
        load_scenario(v['scenario'])
    except ScenarioError as exc:
        return f"parameter 'scenario' = {v['scenario']!r}: {exc}"
    return None


class SimNode:
    """The sim_node: parameters, endpoints and callbacks around a SimCore."""

    def __init__(self, args=None):
        self.node = transport.create_node('sim_node', args)
        self.logger = self.node.logger
        self.node.refuse_sim_time(CLOCK_SOURCE)
        p = self.node.declare_parameters(DEFAULTS, validate=check_parameters, live=LIVE,
                                         on_change=self._on_parameters,
                                         descriptions=DESCRIPTIONS)
        self.params = p
        scn = load_scenario(p['scenario'])
        self.scenario = scn
        self.core = SimCore(scn, p['seed'], p['episodes'])
        self.lockstep = p['clock'] == 'lockstep'
        self.rate = p['slot_rate']
        self.retransmit_s = p['retransmit_s']
        self.frame_id = p['frame_id']
        self.exit_when_done = p['exit_when_done']
        period = 1.0 / self.rate if self.rate > 0 else NOMINAL_SLOT_S
        self.period_ns = int(round(period * 1e9))
        self.t0_ns = self.node.now_ns()
        self.m = {name: transport.msg(name) for name in (
            'std_msgs/msg/Float64', 'std_msgs/msg/String', 'std_msgs/msg/Header',
            'std_msgs/msg/Float64MultiArray', 'std_msgs/msg/MultiArrayLayout',
            'std_msgs/msg/MultiArrayDimension', 'std_msgs/msg/ColorRGBA',
            'geometry_msgs/msg/PointStamped', 'geometry_msgs/msg/Point',
            'geometry_msgs/msg/Pose', 'geometry_msgs/msg/PoseStamped',
            'geometry_msgs/msg/Vector3', 'nav_msgs/msg/Path',
            'visualization_msgs/msg/Marker', 'visualization_msgs/msg/MarkerArray',
            'rosgraph_msgs/msg/Clock')}
        n = self.node
        # Per-slot data and commands: reliable, volatile, depth 10 (rclpy's default).
        self.pub_reward = n.create_publisher('std_msgs/msg/Float64', 'uav/reward',
                                             transport.RELIABLE)
        self.pub_pose = n.create_publisher('geometry_msgs/msg/PointStamped', 'uav/pose',
                                           transport.RELIABLE)
        self.pub_rss = n.create_publisher('std_msgs/msg/Float64MultiArray', 'uav/rss',
                                          transport.RELIABLE)
        # State that late joiners need: latched (transient local, depth 1).
        self.pub_path = n.create_publisher('nav_msgs/msg/Path', 'uav/path', transport.LATCHED)
        self.pub_episode = n.create_publisher('std_msgs/msg/String', 'uav/episode',
                                              transport.LATCHED)
        self.pub_markers = n.create_publisher('visualization_msgs/msg/MarkerArray',
                                              'users/markers', transport.LATCHED)
        self.pub_truth = n.create_publisher('std_msgs/msg/String', 'sim/truth',
                                            transport.LATCHED)
        # Simulated time: every slot's stamp, for nodes running with use_sim_time.
        self.pub_clock = n.create_publisher('rosgraph_msgs/msg/Clock', '/clock',
                                            transport.RELIABLE.with_depth(1))
        self.sub_move = n.create_subscription('geometry_msgs/msg/Twist', 'uav/cmd_move',
                                              self.on_move, transport.RELIABLE)
        self._poses = []
        self._users = None           # the users of the newest /users/markers
        self._latest = None          # realtime: newest move since the last tick
        self._pending = None         # lockstep with a rate cap: the move for the next tick
        self._started = False
        self._waiting_logged = False
        self._matched_at = None      # when a policy was first matched (lockstep start)
        self._last_publish = time.monotonic()
        self.retransmits = 0
        self._copies = 0             # how often the waiting /uav/rss went out
        self.late = LateCopies()
        if not self.lockstep or self.rate > 0:
            n.create_timer(1.0 / self.rate, self.on_tick)
        if self.lockstep:
            n.create_timer(SERVICE_S, self.on_service)
        cap = (f'at most {self.rate:g} slots/s' if self.rate > 0 else 'as fast as moves come')
        clock = (f'lockstep ({cap})' if self.lockstep else f'realtime at {self.rate:g} Hz')
        total = p['episodes'] or 'endless'
        self.logger.info(f'scenario {scn.name}: K = {scn.num_users} users, T = {scn.horizon} '
                         f'slots, V = {scn.max_step:g} m; {clock}; seed {p["seed"]}, '
                         f'{total} episodes; moves on {n.resolve_topic("uav/cmd_move")}')
        if self.exit_when_done:
            self._check_exit_when_done()

    # -- callbacks ------------------------------------------------------------------------

    def _on_parameters(self, changed: dict):
        """``ros2 param set`` of a live parameter (already typed and validated)."""
        new_frame = changed.get('frame_id', self.frame_id)
        if new_frame != self.frame_id:
            self.frame_id = new_frame
            self._republish_in_frame()
        self.retransmit_s = changed.get('retransmit_s', self.retransmit_s)
        self.exit_when_done = changed.get('exit_when_done', self.exit_when_done)
        said = ', '.join(f'{k} = {v!r}' for k, v in changed.items())
        self.logger.info(f'parameters set: {said}')
        if changed.get('exit_when_done'):
            self._check_exit_when_done()

    def _check_exit_when_done(self):
        """exit_when_done is true: warn where it does nothing, exit if the episodes are flown."""
        if not self.core.episodes:
            self.logger.warning('exit_when_done has no effect: episodes = 0 flies forever')
        elif self.core.finished:
            self.logger.info(f'all {self.core.episodes} episodes were done: exiting')
            self.node.create_timer(EXIT_DELAY_S, _exit)

    @guarded('/uav/cmd_move')
    def on_move(self, msg):
        others = (msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y)
        if any(v != 0.0 for v in others):
            self.logger.warn_throttled('move_fields', THROTTLE_S,
                                       '/uav/cmd_move: only linear.x (step z) and angular.z '
                                       '(heading) are used; the other fields are ignored')
        raw = (float(msg.linear.x), float(msg.angular.z))
        if self.lockstep and self.late.is_late_copy(*raw):
            return                  # answers a copy of an rss whose move was taken
        z, th, problem = self.core.check_move(*raw)
        if problem:
            key = 'move_nonfinite' if problem.startswith('non-finite') else 'move_clipped'
            self.logger.warn_throttled(key, THROTTLE_S, f'/uav/cmd_move: {problem}')
        if not self.lockstep:
            self._latest = (z, th)
            return
        if not self.core.in_episode:
            self.logger.warn_throttled('move_idle', THROTTLE_S,
                                       '/uav/cmd_move with no slot waiting for a move: ignored')
            return
        if self.rate > 0:
            if self._pending is not None:
                self.logger.warn_throttled('move_extra', THROTTLE_S,
                                           'a second /uav/cmd_move for one slot: ignored')
                return
            self._pending = (z, th)
            self.late.taken(*raw, self._copies)
            return
        self.late.taken(*raw, self._copies)
        self._advance(z, th)

    def on_tick(self):
        """Rate timer: lockstep flies the waiting move; realtime flies the newest or hovers."""
        if self.lockstep:
            if self._pending is not None and self.core.in_episode:
                z, th = self._pending
                self._pending = None
                self._advance(z, th)
            return
        if not self.core.in_episode:
            if not self._started and not self.core.finished:
                self._started = True
                self._publish(self.core.begin_episode())
            return
        z, th = self._latest if self._latest is not None else (0.0, 0.0)
        self._latest = None
        self._advance(z, th)

    def on_service(self):
        """Lockstep housekeeping: start once the policy is matched; retransmit when stuck."""
        if not self._started:
            # Lockstep flies nothing without moves: slot 0 waits for the one who sends them
            # (a recorder or `ros2 topic echo` on /uav/rss alone would take R_0 from it).
            if (self.pub_rss.get_subscription_count() < 1
                    or self.sub_move.get_publisher_count() < 1):
                if not self._waiting_logged:
                    self._waiting_logged = True
                    self.logger.info(f'waiting for a subscriber on '
                                     f'{self.node.resolve_topic("uav/rss")} and a publisher '
                                     f'on {self.node.resolve_topic("uav/cmd_move")}')
                self._matched_at = None
                return
            if self._matched_at is None:
                self._matched_at = time.monotonic()
            # A node's endpoints match one by one, and slot 0's /uav/reward (R_0, published
            # once) is lost to a reader not matched yet; another DDS vendor's took 0.5-0.9 s.
            if time.monotonic() - self._matched_at < self.params['start_delay_s']:
                return
            self._started = True
            self._publish(self.core.begin_episode())
            return
        if (self.core.in_episode and self.retransmit_s > 0 and self._pending is None
                and time.monotonic() - self._last_publish >= self.retransmit_s):
            slot = self.core.current
            self._publish_rss(slot)
            self._last_publish = time.monotonic()
            self.retransmits += 1
            self._copies += 1
            self.logger.warn_throttled(
                'retransmit', THROTTLE_S,
                f'no move for slot {slot.slot} of episode {slot.episode} after '
                f'{self.retransmit_s:g} s: /uav/rss re-published')

    # -- publishing -----------------------------------------------------------------------

    def _advance(self, z: float, th: float):
        self._publish(self.core.step(z, th))

    def _stamp(self, slot):
        if self.lockstep:
            return transport.stamp(self.t0_ns + slot.index * self.period_ns)
        return transport.stamp(self.node.now_ns())

    def _republish_in_frame(self):
        # /uav/path and /users/markers are latched: a viewer that joins later (or an idle
        # sim between episodes) would keep showing them in the old frame.
        m = self.m
        self._poses = [m['geometry_msgs/msg/PoseStamped'](
            header=m['std_msgs/msg/Header'](stamp=p.header.stamp, frame_id=self.frame_id),
            pose=p.pose) for p in self._poses]
        if self._poses:
            header = m['std_msgs/msg/Header'](stamp=self._poses[-1].header.stamp,
                                              frame_id=self.frame_id)
            self.pub_path.publish(m['nav_msgs/msg/Path'](header=header, poses=list(self._poses)))
        if self._users is not None:
            self.pub_markers.publish(self._markers(self._users))

    def _publish(self, events):
        m = self.m
        for event in events:
            if event.kind == 'slot':
                self._publish_slot(event.payload)
            elif event.kind == 'episode':
                self.pub_episode.publish(m['std_msgs/msg/String'](data=json.dumps(event.payload)))
                if event.payload['event'] == 'end':
                    self._episode_done(event.payload)
            elif event.kind == 'truth':
                self.pub_truth.publish(m['std_msgs/msg/String'](data=event.payload))
            elif event.kind == 'markers':
                self._users = event.payload
                self.pub_markers.publish(self._markers(event.payload))

    def _publish_slot(self, s):
        m = self.m
        stamp = self._stamp(s)
        self.pub_clock.publish(m['rosgraph_msgs/msg/Clock'](clock=stamp))
        header = m['std_msgs/msg/Header'](stamp=stamp, frame_id=self.frame_id)
        point = m['geometry_msgs/msg/Point'](x=s.position[0], y=s.position[1],
                                             z=float(self.scenario.channel.altitude))
        self.pub_reward.publish(m['std_msgs/msg/Float64'](data=s.reward))
        self.pub_pose.publish(m['geometry_msgs/msg/PointStamped'](header=header, point=point))
        if s.slot == 0:
            self._poses = []
        self._poses.append(m['geometry_msgs/msg/PoseStamped'](
            header=header, pose=m['geometry_msgs/msg/Pose'](position=point)))
        self.pub_path.publish(m['nav_msgs/msg/Path'](header=header, poses=list(self._poses)))
        self._publish_rss(s)
        self._last_publish = time.monotonic()
        self._copies = 1

    def _publish_rss(self, s):
        m = self.m
        k = len(s.rss_dbw)
        layout = m['std_msgs/msg/MultiArrayLayout'](
            dim=[m['std_msgs/msg/MultiArrayDimension'](label='users', size=k, stride=k)],
            data_offset=RSS_MOVE_OFFSET)
        self.pub_rss.publish(m['std_msgs/msg/Float64MultiArray'](
            layout=layout, data=rss_data(s.episode, s.slot, s.rss_dbw, s.move)))

    def _markers(self, users):
        m = self.m
        slot = self.core.current
        stamp = self._stamp(slot) if slot is not None else transport.stamp(self.t0_ns)
        marker = m['visualization_msgs/msg/Marker'](
            header=m['std_msgs/msg/Header'](stamp=stamp, frame_id=self.frame_id),
            ns='users', id=0, type=m['visualization_msgs/msg/Marker'].SPHERE_LIST,
            action=m['visualization_msgs/msg/Marker'].ADD,
            scale=m['geometry_msgs/msg/Vector3'](x=2.0, y=2.0, z=2.0),
            color=m['std_msgs/msg/ColorRGBA'](r=1.0, g=0.55, b=0.0, a=1.0),
            points=[m['geometry_msgs/msg/Point'](x=float(x), y=float(y), z=0.0)
                    for x, y in users])
        return m['visualization_msgs/msg/MarkerArray'](markers=[marker])

    def _episode_done(self, end: dict):
        scn = self.scenario
        self.logger.info(f'episode {end["episode"]}: J = {end["return"]:.6f} bit/s/Hz over '
                         f'{end["slot"]} slots')
        if self.core.finished:
            resent = (f'; {self.retransmits} rss re-published, {self.late.dropped} late '
                      'answers to them dropped' if self.retransmits else '')
            self.logger.info(f'all {self.core.episodes} episodes done (mean J = '
                             f'{self.core.return_sum / self.core.completed:.6f}, '
                             f'scenario {scn.name}{resent})')
            if self.exit_when_done:
                self.node.create_timer(EXIT_DELAY_S, _exit)


def _exit():
    raise SystemExit(0)


def pin_mmap_threshold() -> bool:
    """Keep glibc's mmap threshold at its default; True where it was set.

    SimCore draws its users a block of episodes at a time (1.8 MB at K = 15, T = 75) and
    frees the previous block. glibc raises its threshold to the size of the first mmapped
    chunk freed, so from the third block on the arrays go to the main heap, where the
    small long-lived allocations made in between pin them: the heap grows by a few blocks'
    size and never shrinks (the +1.6 MB step of the 10-minute soak). A pinned threshold
    keeps them mmapped, returned to the system when freed.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):   # not glibc: nothing to pin
        return False
    return mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1


def main(args=None):
    pin_mmap_threshold()
    return transport.run_node(SimNode, args)


if __name__ == '__main__':
    sys.exit(main())
