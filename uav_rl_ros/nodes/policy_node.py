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

"""policy_node: the UAV's brain -- one /uav/cmd_move for every /uav/rss.

It hears only what the UAV measures: /uav/rss (and, for policy ``es``, which climbs
the observed sum rate, /uav/reward), the /uav/episode start events (T and V) and
/trainer/checkpoint (a newly trained policy to switch to). It never subscribes to the
hidden truth. The logic is :class:`~uav_rl_ros.nodes.policy_core.PolicyCore`.

    policy_node                                   # the shipped DPG policy
    policy_node --ros-args -p checkpoint:=runs/default/policy.safetensors
    policy_node --ros-args -p policy:=es
"""

import math
import sys

from ..loaders import MAX_AREA_M
from .common import MAX_STEP_LIMIT, bad_parameter, guarded, parse_event, THROTTLE_S
from .policy_core import POLICIES, PolicyCore, PolicyError, PolicyFactory
from .. import transport

__all__ = ['DEFAULTS', 'DESCRIPTIONS', 'PolicyNode', 'check_parameters', 'main']

DEFAULTS = {
    'policy': 'dpg',
    'checkpoint': '',
    'exploration_noise': 0.0,
    'seed': 0,
    'max_step': 2.0,
    'start': [10.0, 10.0],
    'area': [0.0, 100.0, 0.0, 100.0],
    'altitude': 0.0,
    'horizon': 75,
}
DESCRIPTIONS = {
    'policy': 'dpg (learned), es, es_filtered, hover or random',
    'checkpoint': "dpg checkpoint file; '' = the shipped default; or a shipped policy's name",
    'exploration_noise': 'Gaussian std in the normalised action space, for data collection',
    'seed': "seed of the policy's own randomness (noise, random moves)",
    'max_step': 'V in metres (the episode start event overrides it)',
    'start': 'q_0 [x, y], where the UAV takes off',
    'area': '[xmin, xmax, ymin, ymax] the UAV flies in (the episode start event overrides it)',
    'altitude': "m, the UAV's, for the step gain; 0 = not told (the episode start event gives it)",
    'horizon': 'T (the episode start event overrides it)',
}
"""What ``ros2 param describe`` says of each parameter (msg_docs/nodes.md says more)."""


def check_parameters(v: dict):
    """One line naming the first bad parameter value, or None."""
    if v['policy'] not in POLICIES:
        why = (' (it needs the hidden truth, which policy_node never sees)'
               if v['policy'] in ('oracle', 'optimal') else '')
        if v['policy'].startswith('dpg:'):
            # uav-rl's dpg:PATH spelling: the node takes the file as its own parameter
            why = (f" (a learned policy's file goes in its own parameter: -p policy:=dpg "
                   f"-p checkpoint:={v['policy'][4:]})")
        return (f"parameter 'policy' = {v['policy']!r}: use one of "
                f"{', '.join(POLICIES)}{why}")
    if v['checkpoint'] and v['policy'] != 'dpg':
        return (f"parameter 'checkpoint' = {v['checkpoint']!r}: only policy dpg loads "
                f"checkpoints, policy is {v['policy']!r}")
    noise = v['exploration_noise']
    if not math.isfinite(noise) or noise < 0:
        return f"parameter 'exploration_noise' = {noise!r}: must be a std >= 0"
    if v['seed'] < 0:
        return f"parameter 'seed' = {v['seed']}: must be >= 0"
    # The bounds a start event's V and a message's coordinates have: 1e308 m was taken and
    # flown as 1e308 m moves where no start event said otherwise.
    if not math.isfinite(v['max_step']) or not 0 < v['max_step'] <= MAX_STEP_LIMIT:
        return (f"parameter 'max_step' = {v['max_step']!r}: must be a number in "
                f"(0, {MAX_STEP_LIMIT:g}] (m)")
    if len(v['start']) != 2 or not all(math.isfinite(c) and abs(c) <= MAX_AREA_M
                                       for c in v['start']):
        return (f"parameter 'start' = {v['start']!r}: expected [x, y] in metres, "
                f"|x|, |y| <= {MAX_AREA_M:g}")
    area = v['area']
    if (len(area) != 4 or not all(math.isfinite(c) and abs(c) <= MAX_AREA_M for c in area)
            or area[0] >= area[1] or area[2] >= area[3]):
        return (f"parameter 'area' = {area!r}: expected [xmin, xmax, ymin, ymax] in metres, "
                f"xmin < xmax and ymin < ymax, each within {MAX_AREA_M:g}")
    if not math.isfinite(v['altitude']) or not 0 <= v['altitude'] <= MAX_AREA_M:
        return (f"parameter 'altitude' = {v['altitude']!r}: must be a number in "
                f"[0, {MAX_AREA_M:g}] m (0 = not told)")
    if v['horizon'] < 1:
        return f"parameter 'horizon' = {v['horizon']}: must be >= 1 slot"
    return None


class PolicyNode:
    """The policy_node: parameters, endpoints and callbacks around a PolicyCore."""

    def __init__(self, args=None):
        self.node = transport.create_node('policy_node', args)
        self.logger = self.node.logger
        p = self.node.declare_parameters(DEFAULTS, validate=check_parameters,
                                         descriptions=DESCRIPTIONS)
        area = p['area']
        with bad_parameter('checkpoint', p['checkpoint'], PolicyError):
            factory = PolicyFactory(p['policy'], p['checkpoint'], p['seed'],
                                    p['exploration_noise'], p['start'],
                                    ((area[0], area[1]), (area[2], area[3])),
                                    p['altitude'] or None)
        self.core = PolicyCore(factory, p['horizon'], p['max_step'], warn=self._warn,
                               info=self.logger.info)
        n = self.node
        self.Twist = transport.msg('geometry_msgs/msg/Twist')
        self.Vector3 = transport.msg('geometry_msgs/msg/Vector3')
        self.pub = n.create_publisher('geometry_msgs/msg/Twist', 'uav/cmd_move',
                                      transport.RELIABLE)
        n.create_subscription('std_msgs/msg/Float64MultiArray', 'uav/rss', self.on_rss,
                              transport.RELIABLE)
        if factory.needs_reward:
            n.create_subscription('std_msgs/msg/Float64', 'uav/reward', self.on_reward,
                                  transport.RELIABLE)
            # An rss held for its reward says so, instead of a silent node.
            n.create_timer(1.0, self.core.check_waiting, steady=True)
        n.create_subscription('std_msgs/msg/String', 'uav/episode', self.on_episode,
                              transport.LATCHED)
        n.create_subscription('std_msgs/msg/String', 'trainer/checkpoint', self.on_checkpoint,
                              transport.LATCHED)
        what = p['policy']
        if factory.checkpoint:
            what += f' ({factory.checkpoint})'
        if p['exploration_noise'] > 0:
            what += f', exploration noise {p["exploration_noise"]:g}'
        also = (f' with its {n.resolve_topic("uav/reward")}' if factory.needs_reward else '')
        self.logger.info(f'policy {what}; answering {n.resolve_topic("uav/rss")}{also} on '
                         f'{n.resolve_topic("uav/cmd_move")}')
        self._flying = False

    def _warn(self, key: str, text: str):
        self.logger.warn_throttled(key, THROTTLE_S, text)

    def _send(self, move):
        if move is None:
            return
        # The core guarantees this; a non-finite Twist must never reach the wire.
        if not (math.isfinite(move.z) and math.isfinite(move.theta)):
            self._warn('send_nonfinite', 'refused to publish a non-finite move: hovering')
            move = move.__class__(0.0, 0.0, move.episode, move.slot)
        self.pub.publish(self.Twist(linear=self.Vector3(x=move.z),
                                    angular=self.Vector3(z=move.theta)))
        if not self._flying and self.core.num_users is not None:   # (a first bad reading
            self._flying = True                                        # hovers, K unknown)
            self.logger.info(f'flying: K = {self.core.num_users} users, T = '
                             f'{self.core.horizon} slots')

    @guarded('/uav/rss')
    def on_rss(self, msg):
        self._send(self.core.on_rss(msg.data, int(msg.layout.data_offset),
                                    [(d.label, d.size) for d in msg.layout.dim]))

    @guarded('/uav/reward')
    def on_reward(self, msg):
        self._send(self.core.on_reward(float(msg.data)))

    @guarded('/uav/episode')
    def on_episode(self, msg):
        self.core.on_episode(parse_event(msg.data))

    @guarded('/trainer/checkpoint')
    def on_checkpoint(self, msg):
        self.core.reload(str(msg.data))


def main(args=None):
    return transport.run_node(PolicyNode, args)


if __name__ == '__main__':
    sys.exit(main())
