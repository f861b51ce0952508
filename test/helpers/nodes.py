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

"""Shared pieces of the node tests (this module holds no tests).

- ``make_checkpoint``: a small, real DPG policy file (forward-initialised actor), so the
  tests do not depend on the shipped policy;
- ``fly``: the closed loop SimCore -> PolicyCore in one process, no middleware;
- ``NodeProc``: a node as a real OS process whose stderr is drained by a thread (so a
  chatty node never blocks on a full pipe) and can be waited on for a line;
- ``LoggedNodes``: the node processes of one test, each logging to a file;
- ``Wire``: a plain cyclonedds participant (the package's IDL types, not its transport),
  for reading and writing the suite's topics from outside.
"""

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
V = 2.0


def make_checkpoint(path, seed: int = 1, hidden=(32, 32)) -> Path:
    """A policy-only DPG checkpoint of a fresh agent (pooled state, disc action)."""
    import torch

    from uav_rl_ros.features import state_dim
    from uav_rl_ros.learner.checkpoint import save_checkpoint
    from uav_rl_ros.learner.config import TrainConfig
    from uav_rl_ros.learner.dpg import DPGAgent

    torch.manual_seed(seed)
    cfg = TrainConfig(hidden=list(hidden))
    agent = DPGAgent(cfg, state_dim(cfg.state, cfg.window, 15))
    with torch.no_grad():   # make two seeds fly visibly different policies
        agent.actor.net[-2].weight.mul_(20.0)
    save_checkpoint(path, agent, {'episodes': seed, 'updates': 0}, full=False)
    return Path(path)


def fly(sim_core, policy_core, max_slots: int = 100_000):
    """Run both cores in one loop until the sim is finished; return (returns, moves)."""
    from uav_rl_ros.nodes.common import RSS_MOVE_OFFSET, rss_data

    returns, moves = [], []
    events = sim_core.begin_episode()
    for _ in range(max_slots):
        move = None
        for e in events:
            if e.kind == 'episode':
                policy_core.on_episode(e.payload)
                if e.payload['event'] == 'end':
                    returns.append(e.payload['return'])
            elif e.kind == 'slot':
                s = e.payload
                assert policy_core.on_reward(s.reward) is None
                # as sim_node publishes it: with the move flown into the slot
                got = policy_core.on_rss(rss_data(s.episode, s.slot, s.rss_dbw, s.move),
                                         RSS_MOVE_OFFSET)
                if got is not None:
                    move = got
        if move is None:
            break
        moves.append((move.z, move.theta))
        events = sim_core.step(move.z, move.theta)
    return returns, moves


def write_tracking_bag(path, scenario, seed: int, episodes: int, moves,
                       truth_topic: bool = False, flown: bool = False, lost=()) -> Path:
    """A rosbag2 MCAP of a lockstep run as sim_node and policy_node put it on the topics:
    SimCore's slots with ``moves`` (z, theta) flown in order. ``truth_topic``: record
    /sim/truth as a topic too, as ``ros2 bag record -a`` does (no metadata records).
    ``flown``: the rss carry the move flown (sim_node's layout; else the older one);
    ``lost``: indices of moves whose Twist is not recorded."""
    import json

    from uav_rl_ros.bag import writer as bag
    from uav_rl_ros.nodes.sim_core import SimCore

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sim = SimCore(scenario, seed, episodes)
    clock = [0]
    with bag.BagWriter(path) as w:
        for name, ros_type, q in (('/uav/rss', 'std_msgs/msg/Float64MultiArray', 'reliable'),
                                  ('/uav/reward', 'std_msgs/msg/Float64', 'reliable'),
                                  ('/uav/cmd_move', 'geometry_msgs/msg/Twist', 'reliable'),
                                  ('/uav/episode', 'std_msgs/msg/String', 'latched')):
            w.add_topic(name, ros_type, q)
        if truth_topic:
            w.add_topic('/sim/truth', 'std_msgs/msg/String', 'latched')

        def put(topic, data):
            clock[0] += 1000
            w.write(topic, data, clock[0], clock[0])

        def record(events):
            for e in events:
                if e.kind == 'episode':
                    put('/uav/episode', bag.encode_string(json.dumps(e.payload)))
                elif e.kind == 'slot':
                    s = e.payload
                    put('/uav/reward', bag.encode_float64(s.reward))
                    put('/uav/rss', bag.encode_rss(s.episode, s.slot, np.array(s.rss_dbw),
                                                   s.move if flown else None))
                elif e.kind == 'truth' and truth_topic:
                    put('/sim/truth', bag.encode_string(e.payload))

        record(sim.begin_episode())
        for i, (z, th) in enumerate(moves):
            if i not in lost:
                put('/uav/cmd_move', bag.encode_twist(z, th))
            record(sim.step(z, th))
    return path


def node_env(domain: int | None = None) -> dict:
    """Environment for a node process: loopback Cyclone, own domain, this repo first."""
    from uav_rl_ros.transport.testing import loopback_env

    env = loopback_env(domain)
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    env['PYTHONUNBUFFERED'] = '1'
    env['UAV_RL_PROGRESS'] = '0'
    return env


def no_cyclone_rmw(package: str = 'rmw_cyclonedds_cpp') -> str | None:
    """Why a test that needs ``package`` in the sourced ROS 2 must skip, or None.

    The tests' own participant speaks Cyclone DDS, and a ROS 2 service's request format is
    the RMW's (rmw_fastrtps_cpp's does not cross to Cyclone): the rclpy and ros2 CLI tests run
    their nodes on rmw_cyclonedds_cpp, which a Jazzy on its default Fast DDS may not have.
    Without an ament index there is no ROS 2 at all, and the rclpy checks skip those tests.
    """
    try:
        from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    except ImportError:
        return None
    try:
        get_package_prefix(package)
    except PackageNotFoundError:
        return (f'needs {package} in the sourced ROS 2 (the test speaks Cyclone DDS; '
                'services do not cross between RMW vendors)')
    return None


class NodeProc:
    """``python -m uav_rl_ros.nodes.<node> ARGS`` with its stderr collected line by line."""

    def __init__(self, node: str, args, env, cwd=REPO):
        self.node = node
        self.proc = subprocess.Popen([sys.executable, '-m', f'uav_rl_ros.nodes.{node}']
                                     + [str(a) for a in args],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     text=True, env=env, cwd=cwd)
        self.lines: list[str] = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self):
        for line in self.proc.stderr:
            with self._lock:
                self.lines.append(line.rstrip('\n'))

    @property
    def stderr(self) -> str:
        with self._lock:
            return '\n'.join(self.lines)

    def wait_line(self, pattern: str, timeout: float = 30.0) -> str:
        """The first stderr line matching the regex ``pattern`` (waits for it)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            with self._lock:
                new = self.lines[seen:]
                seen = len(self.lines)
            for line in new:
                if rx.search(line):
                    return line
            if self.proc.poll() is not None and not self._reader.is_alive():
                with self._lock:
                    if len(self.lines) == seen:
                        break
            time.sleep(0.02)
        raise AssertionError(f'{self.node}: no line matching {pattern!r}; stderr:\n'
                             f'{self.stderr}')

    def wait(self, timeout: float = 30.0) -> int:
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f'{self.node} did not exit; stderr:\n{self.stderr}') from None
        self._reader.join(5)
        return rc

    def stop(self, sig=signal.SIGINT, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.wait(timeout)

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


class LoggedNodes:
    """Node processes of one test, on one private ROS domain, each logging to a file in
    ``folder`` (also their working directory); ``close`` kills what is still running."""

    def __init__(self, folder: Path):
        self.dir = Path(folder)
        self.env = node_env()
        self.procs = []

    def start(self, module: str, *ros_args: str, name: str | None = None) -> subprocess.Popen:
        """``python -m uav_rl_ros.nodes.<module> --ros-args ROS_ARGS``; its ``.log``: the file."""
        log = self.dir / f"{name or module}.log"
        cmd = [sys.executable, '-m', f'uav_rl_ros.nodes.{module}', '--ros-args', *ros_args]
        with open(log, 'w') as out:
            p = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=self.env,
                                 cwd=self.dir)
        p.log = log
        self.procs.append(p)
        return p

    @staticmethod
    def wait_for(p: subprocess.Popen, text: str, timeout: float = 60, count: int = 1) -> str:
        """Wait until ``text`` stands ``count`` times in the log of ``p``; return the log."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            out = p.log.read_text()
            if out.count(text) >= count:
                return out
            if p.poll() is not None:
                raise AssertionError(f'{p.args[2]} exited ({p.returncode}) before {text!r}:\n'
                                     f'{out}')
            time.sleep(0.05)
        raise AssertionError(f'no {text!r} from {p.args[2]} in {timeout} s:\n'
                             f'{p.log.read_text()}')

    @staticmethod
    def stop(p: subprocess.Popen, sig=signal.SIGINT, timeout: float = 20) -> int:
        if p.poll() is None:
            p.send_signal(sig)
        return p.wait(timeout)

    def close(self):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)


# --- the wire, seen from a plain cyclonedds participant ----------------------------------

def wire_types() -> dict:
    """The wire classes a plain participant reads and writes, by short name.

    These are the package's IDL types (uav_rl_ros.wire.msgs): test_transport_msgs checks
    them against rosbags' Jazzy typestore field by field and byte by byte, so a second
    copy here would test nothing more. What the node tests check is the rest: that the
    nodes put these types on the topics, with ROS 2's names and QoS, read from a
    participant that does not go through the project's transport. The short aliases
    (F64Array, Layout, Dim, NodeInfo, ParticipantInfo) are the names the tests use.
    """
    from uav_rl_ros.wire import msgs

    types = {name.rsplit('/', 1)[1]: cls for name, cls in msgs.TYPES.items()}
    types.update(F64Array=msgs.Float64MultiArray, Layout=msgs.MultiArrayLayout,
                 Dim=msgs.MultiArrayDimension, NodeInfo=msgs.NodeEntitiesInfo,
                 ParticipantInfo=msgs.ParticipantEntitiesInfo)
    return types


class Wire:
    """A plain cyclonedds participant on ``domain`` (CYCLONEDDS_URI must be set)."""

    def __init__(self, domain: int):
        from cyclonedds.domain import DomainParticipant

        self.dp = DomainParticipant(domain)
        self.t = wire_types()
        self._topics = {}

    def _topic(self, name, cls):
        from cyclonedds.topic import Topic

        if name not in self._topics:
            self._topics[name] = Topic(self.dp, name, cls)
        return self._topics[name]

    @staticmethod
    def qos(latched: bool = False, depth: int = 1000):
        from cyclonedds.qos import Policy, Qos

        policies = [Policy.Reliability.Reliable(max_blocking_time=10**9),
                    Policy.History.KeepLast(depth),
                    Policy.DataRepresentation(use_cdrv0_representation=True)]
        if latched:
            policies.append(Policy.Durability.TransientLocal)
        return Qos(*policies)

    def reader(self, topic: str, type_name: str, latched: bool = False, depth: int = 1000):
        from cyclonedds.sub import DataReader

        return DataReader(self.dp, self._topic(topic, self.t[type_name]),
                          qos=self.qos(latched, depth))

    def writer(self, topic: str, type_name: str, latched: bool = False, depth: int = 1000):
        from cyclonedds.pub import DataWriter

        return DataWriter(self.dp, self._topic(topic, self.t[type_name]),
                          qos=self.qos(latched, 1 if latched else depth))

    def rss(self, episode, slot, values, data_offset: int = 2, users=None):
        """A /uav/rss; ``users``: the size its layout claims (default: the true one)."""
        t = self.t
        values = [float(v) for v in values]
        # values hold (z, theta) before the RSS where data_offset is 4: not users
        k = len(values) - (data_offset - 2) if users is None else users
        layout = t['Layout'](dim=[t['Dim'](label='users', size=k, stride=k)],
                             data_offset=data_offset)
        return t['F64Array'](layout=layout, data=[float(episode), float(slot)] + values)

    def twist(self, z, theta):
        t = self.t
        return t['Twist'](linear=t['Vector3'](x=float(z)), angular=t['Vector3'](z=float(theta)))

    def close(self):
        del self.dp


def take(reader, n: int = 1000) -> list:
    """The valid samples a raw reader holds (dispose/unregister notices dropped)."""
    return [s for s in reader.take(N=n) if type(s).__name__ != 'InvalidSample']


def wait_for(fn, timeout: float = 20.0, what='condition'):
    """Poll ``fn`` until it returns something truthy; return that.

    ``what`` names what is awaited in the failure, or is a function that says it then
    (to report what was seen by the timeout).
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = fn()
        if got:
            return got
        time.sleep(0.02)
    raise AssertionError(f'timed out waiting for {what() if callable(what) else what}')


def matched(endpoint) -> bool:
    """A raw reader or writer has at least one match."""
    try:
        return len(endpoint.get_matched_publications()) > 0
    except AttributeError:
        return len(endpoint.get_matched_subscriptions()) > 0


def finite_moves(samples):
    """(n, 2) array of (z, theta) from Twist samples; asserts the other fields are 0."""
    out = []
    for s in samples:
        assert (s.linear.y, s.linear.z, s.angular.x, s.angular.y) == (0.0, 0.0, 0.0, 0.0)
        out.append((s.linear.x, s.angular.z))
    return np.array(out, float).reshape(-1, 2)
