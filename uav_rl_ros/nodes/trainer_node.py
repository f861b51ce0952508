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

"""trainer_node: learns the DPG policy from the live topics, and from recorded runs.

It assembles transitions from /uav/rss, /uav/cmd_move, /uav/reward and /uav/episode
(:class:`~uav_rl_ros.nodes.trainer_core.TrainerCore`), updates the agent as it goes,
writes ``checkpoint.safetensors`` (to resume) to ``out_dir`` every ``checkpoint_every_s``
seconds and at exit, and announces a policy on /trainer/checkpoint, where policy_node picks
it up, only when it has learned something since the last one and its validation score is
no worse than that of the policy flying (``flying_policy`` at first, then the last one
announced); only then is ``policy.safetensors`` (to fly) written, so that file is always
the last policy announced. A restart announces it again if it still meets the bar.
``logs_dir`` pre-fills the replay buffer from MCAP tracking runs.

    trainer_node --ros-args -p out_dir:=runs/live -p checkpoint_every_s:=30.0
"""

import math
import os
import sys

from .common import bad_parameter, bag_notices_to, guarded, parse_event, THROTTLE_S
from .. import transport
from ..scenarios import config_dir

__all__ = ['DEFAULTS', 'DESCRIPTIONS', 'TrainerNode', 'check_parameters', 'main']

DEFAULTS = {
    'config': '',
    'out_dir': 'runs/trainer_node',
    'checkpoint_every_s': 60.0,
    'logs_dir': '',
    'resume': True,
    'flying_policy': 'dpg',
}
DESCRIPTIONS = {
    'config': "TrainConfig YAML; '' = the package's config/train_default.yaml",
    'out_dir': 'where checkpoint.safetensors and policy.safetensors go (default: + namespace)',
    'checkpoint_every_s': 'checkpoint (and announce a better policy) this often, and at exit',
    'logs_dir': 'MCAP tracking runs to pre-fill the replay buffer from',
    'resume': 'continue from out_dir/checkpoint.safetensors if present',
    'flying_policy': "the policy flown before the first announcement (dpg, dpg:FILE or '')",
}
"""What ``ros2 param describe`` says of each parameter (msg_docs/nodes.md says more)."""


QUEUE_DEPTH = 1000
"""History depth of the per-slot subscriptions: how far the trainer may fall behind."""
DRAIN_S = 3.0
"""At a stop, how long trainer_node may take the messages already received (ros2 launch
sends SIGTERM 5 s after its SIGINT)."""


def default_config() -> str:
    return str(config_dir() / 'train_default.yaml')


def check_parameters(v: dict):
    """One line naming the first bad parameter value, or None."""
    every = v['checkpoint_every_s']
    if not math.isfinite(every) or every <= 0:
        return f"parameter 'checkpoint_every_s' = {every!r}: must be > 0 s"
    if not v['out_dir'].strip():
        return "parameter 'out_dir' = '': must name a directory"
    out = v['out_dir']
    if os.path.exists(out) and not os.path.isdir(out):
        return f"parameter 'out_dir' = {out!r}: exists and is not a directory"
    try:    # made now: a checkpoint that cannot be written would be lost only at the first save
        os.makedirs(out, exist_ok=True)
    except OSError as e:
        return f"parameter 'out_dir' = {out!r}: cannot be created: {e.strerror or e}"
    if not os.access(out, os.W_OK | os.X_OK):
        return f"parameter 'out_dir' = {out!r}: not writable"
    if v['config'] and not os.path.isfile(v['config']):
        return f"parameter 'config' = {v['config']!r}: no such file"
    if v['flying_policy'] and v['flying_policy'] != 'dpg' \
            and not v['flying_policy'].startswith('dpg:'):
        return (f"parameter 'flying_policy' = {v['flying_policy']!r}: use dpg (the shipped "
                "policy), dpg:FILE or '' (no comparison)")
    if v['flying_policy'].startswith('dpg:'):
        # A file that is not there could not be scored, and the bar would silently be off.
        from ..policy_registry import check_policy_spec, PolicySpecError
        try:
            check_policy_spec(v['flying_policy'])
        except PolicySpecError as exc:
            return f"parameter 'flying_policy' = {v['flying_policy']!r}: {exc}"
    if v['logs_dir'] and not os.path.exists(v['logs_dir']):
        return f"parameter 'logs_dir' = {v['logs_dir']!r}: no such file or directory"
    return None


class TrainerNode:
    """The trainer_node; ``spin``/``shutdown`` so that run_node saves at exit."""

    def __init__(self, args=None):
        from ..learner.checkpoint import CheckpointError
        from ..learner.config import ConfigError, TrainConfig
        from .trainer_core import TrainerCore

        self.node = transport.create_node('trainer_node', args)
        self.logger = self.node.logger
        p = self.node.declare_parameters(DEFAULTS, validate=check_parameters,
                                         descriptions=DESCRIPTIONS)
        config = p['config'] or default_config()
        out_dir = p['out_dir']
        if out_dir == DEFAULTS['out_dir'] and self.node.namespace.strip('/'):
            # Two UAVs' trainers, each under its namespace, must not resume each other.
            out_dir = os.path.join(out_dir, *self.node.namespace.strip('/').split('/'))
            self.logger.info(f'out_dir {out_dir} (the default, under namespace '
                             f'{self.node.namespace})')
        with bad_parameter('config', config, ConfigError):
            cfg = TrainConfig.from_yaml(config)
            # The config's scenarios are loaded here: a K they cannot take is the config's fault.
            with bad_parameter('out_dir', out_dir, CheckpointError):
                self.core = TrainerCore(cfg, out_dir, log=self.logger.info,
                                        warn=self._warn, resume=p['resume'])
        if p['logs_dir']:
            self._fill_from_logs(p['logs_dir'])
        n = self.node
        self.String = transport.msg('std_msgs/msg/String')
        self.pub = n.create_publisher('std_msgs/msg/String', 'trainer/checkpoint',
                                      transport.LATCHED)
        # Reliable like the publishers, but a deep queue: gradient updates run between
        # messages, and a lockstep sim does not wait for the trainer.
        deep = transport.RELIABLE.with_depth(QUEUE_DEPTH)
        n.create_subscription('std_msgs/msg/Float64MultiArray', 'uav/rss', self.on_rss, deep)
        n.create_subscription('geometry_msgs/msg/Twist', 'uav/cmd_move', self.on_move, deep)
        n.create_subscription('std_msgs/msg/Float64', 'uav/reward', self.on_reward, deep)
        n.create_subscription('std_msgs/msg/String', 'uav/episode', self.on_episode,
                              transport.LATCHED)
        self.timer = n.create_timer(p['checkpoint_every_s'], self.on_timer, steady=True)
        self.flying_policy = p['flying_policy'] or None
        if self.core.agent.updates > 0:
            # A restart announces the policy its run last announced, if it still meets the bar.
            path, why_not = self.core.resumed_policy(self.flying_policy)
            if why_not:
                self.logger.info(why_not)
            elif path is not None:
                self._announce(path)
        self.logger.info(f'training config {config} into {self.core.out} (checkpoint every '
                         f'{p["checkpoint_every_s"]:g} s); replay {len(self.core.buffer)} '
                         'transitions')

    def _fill_from_logs(self, path: str):
        try:
            from ..learner.logs import fill_buffer_from_logs
        except ImportError as exc:
            raise transport.ParameterError(f"parameter 'logs_dir' = {path!r}: reading MCAP "
                                           f'logs is not available in this build ({exc})'
                                           ) from None
        with bad_parameter('logs_dir', path, OSError, ValueError), bag_notices_to(self.logger):
            added = fill_buffer_from_logs(self.core.trainer, path)
        self.logger.info(f'replay buffer: {added} transitions from {path}')

    def _warn(self, key: str, text: str):
        self.logger.warn_throttled(key, THROTTLE_S, text)

    def _announce(self, path):
        self.pub.publish(self.String(data=str(path)))

    def save(self, announce: bool = True):
        core = self.core
        path = core.checkpoint()
        self.logger.info(f'checkpoint: {core.transitions} live transitions, '
                         f'{core.trainer.episodes} episodes, {core.agent.updates} updates -> '
                         f'{path}')
        if announce:
            published, why_not = core.announce_candidate(self.flying_policy)
            if why_not:
                self.logger.info(why_not)
            else:
                score = core.flying_score
                scored = (f', validation score {score:.6g}'
                          if score is not None and math.isfinite(score) else '')
                self.logger.info(f'announced {published} on /trainer/checkpoint '
                                 f'({core.agent.updates} updates{scored})')
                self._announce(published)
        return path

    def on_timer(self):
        if self.core.unsaved > 0:
            try:
                self.save()
            except OSError as exc:   # a full disk must not end the training
                self._warn('save', f'checkpoint to {self.core.out} failed: {exc}')

    @guarded('/uav/rss')
    def on_rss(self, msg):
        self.core.on_rss(msg.data, int(msg.layout.data_offset),
                         [(d.label, d.size) for d in msg.layout.dim])

    @guarded('/uav/cmd_move')
    def on_move(self, msg):
        self.core.on_move(float(msg.linear.x), float(msg.angular.z))

    @guarded('/uav/reward')
    def on_reward(self, msg):
        self.core.on_reward(float(msg.data))

    @guarded('/uav/episode')
    def on_episode(self, msg):
        self.core.on_episode(parse_event(msg.data))

    # run_node drives these: spin until shutdown, then save what is unsaved.
    def spin(self):
        self.node.spin()

    def shutdown(self):
        try:
            # What the topics delivered before the stop is still in the queues (a validation
            # at a checkpoint can keep the callbacks away for seconds while a lockstep sim
            # flies on): take it into the buffer before the last checkpoint. No timer
            # meanwhile: a checkpoint there would validate.
            self.node.destroy_timer(self.timer)
            before = self.core.transitions
            if self.node.drain(DRAIN_S) and self.core.transitions > before:
                self.logger.info(f'took {self.core.transitions - before} transitions heard '
                                 'before the stop')
            if self.core.unsaved > 0:
                self.save(announce=False)
            else:
                # A walkthrough's: an empty out_dir after a run that heard nothing live,
                # and not a word of why.
                self.logger.info(f'no live transitions since the last checkpoint: nothing '
                                 f'written to {self.core.out}')
        finally:
            self.node.shutdown()


def main(args=None):
    return transport.run_node(TrainerNode, args)


if __name__ == '__main__':
    sys.exit(main())
