# Copyright 2026 uav_rl_ros maintainers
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

"""Ping-pong benchmark of the DDS transport between two processes.

``ping`` mode (default): this process publishes a ``std_msgs/Float64MultiArray`` of 17
doubles (a /uav/rss sample with 15 users) on ``/bench/ping``; a child process running
this script answers each one on ``/bench/pong``. Prints round-trip p50/p90/p99/max,
round trips per second and messages per second (both directions).

``slot`` mode: the shape of one closed-loop slot of the suite. This process plays
sim_node and publishes, per slot, /uav/reward (Float64), /uav/pose (PointStamped),
/uav/path (Path with the episode's poses so far, ``--horizon`` slots per episode) and
/uav/rss (Float64MultiArray, 15 users); the child plays policy_node, subscribes to all
four and answers each rss with a /uav/cmd_move Twist. Latency is from the first publish
of a slot to the Twist's arrival.

    .venv/bin/python bench/bench_dds.py [--mode ping|slot] [--count 5000] [--warmup 300]

Runs on Cyclone DDS over loopback on a domain id no other process here holds.
"""

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from uav_rl_ros.cli import OneLineParser  # noqa: E402
from uav_rl_ros import transport as tp  # noqa: E402
from uav_rl_ros.transport.testing import loopback_env  # noqa: E402

F64MA = 'std_msgs/msg/Float64MultiArray'
USERS = 15


def child(mode: str):
    node = tp.create_node('bench_echo', [])
    if mode == 'ping':
        pong = node.create_publisher(F64MA, '/bench/pong', tp.RELIABLE)
        node.create_subscription(F64MA, '/bench/ping', pong.publish, tp.RELIABLE)
    else:
        Twist, V3 = tp.msg('geometry_msgs/msg/Twist'), tp.msg('geometry_msgs/msg/Vector3')
        cmd = node.create_publisher('geometry_msgs/msg/Twist', '/uav/cmd_move', tp.RELIABLE)
        seen = {}
        for ros_type, topic, qos in (('std_msgs/msg/Float64', '/uav/reward', tp.RELIABLE),
                                     ('geometry_msgs/msg/PointStamped', '/uav/pose',
                                      tp.RELIABLE),
                                     ('nav_msgs/msg/Path', '/uav/path', tp.LATCHED)):
            node.create_subscription(ros_type, topic,
                                     lambda m, t=topic: seen.__setitem__(t, m), qos)

        def on_rss(m):
            # policy output: step and heading; stamp (episode, slot) goes back in x/y
            cmd.publish(Twist(linear=V3(x=m.data[1], y=m.data[0]), angular=V3(z=0.5)))

        node.create_subscription(F64MA, '/uav/rss', on_rss, tp.RELIABLE)
    print('READY', flush=True)
    node.spin()


def percentile(sorted_values, q):
    i = min(len(sorted_values) - 1, max(0, int(round(q * (len(sorted_values) - 1)))))
    return sorted_values[i]


def _wait_match(node, endpoints):
    deadline = time.monotonic() + 30
    while not all(count() >= 1 for count in endpoints):
        node.spin_once(0.05)
        if time.monotonic() > deadline:
            raise SystemExit('child process never matched')


class _Ping:
    def __init__(self, node):
        self.replies = []
        self.pub = node.create_publisher(F64MA, '/bench/ping', tp.RELIABLE)
        sub = node.create_subscription(F64MA, '/bench/pong', self.replies.append,
                                       tp.RELIABLE)
        self.endpoints = [self.pub.get_subscription_count, sub.get_publisher_count]
        self.msg = tp.msg(F64MA)
        self.messages_per_round = 2

    def send(self, i):
        self.pub.publish(self.msg(data=[float(i)] + [-80.0 - 0.5 * k for k in range(16)]))

    def answered(self, i):
        return len(self.replies) > i and self.replies[i].data[0] == float(i)


class _Slot:
    def __init__(self, node, horizon):
        self.horizon = horizon
        self.replies = []
        m = tp.msg
        self.F64, self.PointStamped, self.Path = (m('std_msgs/msg/Float64'),
                                                  m('geometry_msgs/msg/PointStamped'),
                                                  m('nav_msgs/msg/Path'))
        self.PoseStamped, self.Header = m('geometry_msgs/msg/PoseStamped'), m('std_msgs/Header')
        self.Point, self.Pose = m('geometry_msgs/msg/Point'), m('geometry_msgs/msg/Pose')
        self.F64MA, self.Layout, self.Dim = (m(F64MA), m('std_msgs/msg/MultiArrayLayout'),
                                             m('std_msgs/msg/MultiArrayDimension'))
        self.reward = node.create_publisher('std_msgs/msg/Float64', '/uav/reward', tp.RELIABLE)
        self.pose = node.create_publisher('geometry_msgs/msg/PointStamped', '/uav/pose',
                                          tp.RELIABLE)
        self.path = node.create_publisher('nav_msgs/msg/Path', '/uav/path', tp.LATCHED)
        self.rss = node.create_publisher(F64MA, '/uav/rss', tp.RELIABLE)
        sub = node.create_subscription('geometry_msgs/msg/Twist', '/uav/cmd_move',
                                       self.replies.append, tp.RELIABLE)
        self.endpoints = [p.get_subscription_count
                          for p in (self.reward, self.pose, self.path, self.rss)]
        self.endpoints.append(sub.get_publisher_count)
        self.poses = []
        self.messages_per_round = 5

    def send(self, i):
        episode, slot = divmod(i, self.horizon)
        if slot == 0:
            self.poses = []
        header = self.Header(stamp=tp.stamp(slot * 100_000_000), frame_id='map')
        q = self.Point(x=float(slot), y=2.0 * slot, z=20.0)
        self.poses.append(self.PoseStamped(header=header, pose=self.Pose(position=q)))
        self.reward.publish(self.F64(data=1.5))
        self.pose.publish(self.PointStamped(header=header, point=q))
        self.path.publish(self.Path(header=header, poses=self.poses))
        layout = self.Layout(dim=[self.Dim(label='users', size=USERS, stride=USERS)],
                             data_offset=2)
        self.rss.publish(self.F64MA(layout=layout, data=[float(episode), float(slot)]
                                    + [-90.0 + k for k in range(USERS)]))

    def answered(self, i):
        episode, slot = divmod(i, self.horizon)
        return (len(self.replies) > i and self.replies[i].linear.x == slot
                and self.replies[i].linear.y == episode)


def run(mode: str, count: int, warmup: int, horizon: int):
    env = loopback_env()
    for key in ('CYCLONEDDS_URI', 'ROS_DOMAIN_ID', 'UAV_RL_TRANSPORT'):
        os.environ[key] = env[key]
    proc = subprocess.Popen([sys.executable, __file__, '--child', mode], env=env,
                            stdout=subprocess.PIPE, text=True)
    try:
        if not proc.stdout.readline().startswith('READY'):
            raise SystemExit('child process failed to start')
        node = tp.create_node('bench_main', [])
        bench = _Ping(node) if mode == 'ping' else _Slot(node, horizon)
        _wait_match(node, bench.endpoints)
        rtts = []
        start = None
        for i in range(warmup + count):
            if i == warmup:
                start = time.perf_counter_ns()
            t0 = time.perf_counter_ns()
            bench.send(i)
            while len(bench.replies) <= i:
                node.spin_once(1.0)
                if time.perf_counter_ns() - t0 > 5e9:
                    raise SystemExit(f'no reply to round {i}')
            if not bench.answered(i):
                raise SystemExit(f'wrong or out-of-order reply at round {i}')
            if i >= warmup:
                rtts.append(time.perf_counter_ns() - t0)
        elapsed_s = (time.perf_counter_ns() - start) / 1e9
        node.shutdown()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    rtts.sort()
    us = [r / 1e3 for r in rtts]
    what = ('Float64MultiArray(17 doubles) ping-pong' if mode == 'ping' else
            f'closed-loop slots (reward, pose, path of <= {horizon} poses, rss -> Twist)')
    print(f'{what} over Cyclone DDS loopback, {count} rounds after {warmup} warm-up')
    print(f'round trip  p50 {percentile(us, 0.50):8.1f} us   p90 {percentile(us, 0.90):8.1f} us'
          f'   p99 {percentile(us, 0.99):8.1f} us   max {us[-1]:8.1f} us')
    print(f'throughput  {count / elapsed_s:8.0f} rounds/s   '
          f'{bench.messages_per_round * count / elapsed_s:8.0f} messages/s')


def main():
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument('--mode', choices=('ping', 'slot'), default='ping')
    parser.add_argument('--count', type=int, default=5000)
    parser.add_argument('--warmup', type=int, default=300)
    parser.add_argument('--horizon', type=int, default=100,
                        help='slots per episode in slot mode (path length cap)')
    parser.add_argument('--child', choices=('ping', 'slot'), help=argparse.SUPPRESS)
    opts = parser.parse_args()
    if opts.child:
        child(opts.child)
    else:
        run(opts.mode, opts.count, opts.warmup, opts.horizon)


if __name__ == '__main__':
    main()
