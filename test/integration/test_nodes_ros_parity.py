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

"""What a ROS 2 engineer expects of every node, the same on both backends (the DDS one
always, rclpy over rmw_cyclonedds_cpp where a Jazzy is sourced), across processes:
the rcl_interfaces parameter services (as ``ros2 param`` calls them, in rmw_cyclonedds'
request/reply format), read-only and live parameters, /rosout, /parameter_events,
/clock from sim_node, use_sim_time refused where it cannot work, a quiet exit when
interrupted at any moment. The test's client is a plain cyclonedds participant."""
from __future__ import annotations

import importlib.util
import itertools
import re
import signal
import time

import pytest

from uav_rl_ros.nodes import sim_node
from uav_rl_ros.wire import cdr, msgs
from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI

from helpers.nodes import NodeProc, Wire, no_cyclone_rmw, node_env, take, wait_for

FAST = ["-p", "slot_rate:=0.0", "-p", "exit_when_done:=true"]


def _rclpy_available() -> bool:
    return importlib.util.find_spec("rclpy") is not None


@pytest.fixture(params=["dds", pytest.param("rclpy", marks=[pytest.mark.skipif(
    not _rclpy_available(), reason="rclpy is not importable (source a ROS 2 Jazzy)"),
    pytest.mark.skipif(no_cyclone_rmw() is not None, reason=str(no_cyclone_rmw()))])])
def wire(monkeypatch, request):
    """The test's raw participant and the environment of node processes on the
    ``dds`` or (with a sourced Jazzy) the ``rclpy`` backend over rmw_cyclonedds_cpp."""
    env = node_env()
    env["UAV_RL_TRANSPORT"] = request.param
    env["RMW_IMPLEMENTATION"] = "rmw_cyclonedds_cpp"
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CYCLONEDDS_URI)
    w = Wire(int(env["ROS_DOMAIN_ID"]))
    # The rcl_interfaces types are the transport's (checked against rosbags' Jazzy types
    # in test_transport_msgs).
    w.t = {**w.t, "Log": msgs.Log, "ParameterEvent": msgs.ParameterEvent,
           "Clock": msgs.Clock}
    procs = []
    yield w, env, procs
    for p in procs:
        p.kill()
    w.close()


class ParamClient:
    """A parameter client as rmw_cyclonedds makes one: a request writer and a reply
    reader sharing a ``clientid`` in USER_DATA; requests carry (client id, sequence)."""

    _ids = itertools.count(1)

    def __init__(self, w: Wire, node: str):
        from cyclonedds.pub import DataWriter
        from cyclonedds.qos import Policy, Qos
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.node = node
        self.guid = 0x5EED0000 + next(self._ids)
        self.seq = 0
        qos = Qos(Policy.Reliability.Reliable(max_blocking_time=10**9),
                  Policy.History.KeepLast(10),
                  Policy.DataRepresentation(use_cdrv0_representation=True),
                  Policy.Userdata(f"clientid=test.{self.guid:x};".encode()))
        self.ends = {}
        for service in ("ListParameters", "GetParameters", "SetParameters",
                        "DescribeParameters", "GetParameterTypes"):
            name = "".join("_" + c.lower() if c.isupper() else c for c in service)[1:]
            req, rep = msgs.service_class(service, "Request"), msgs.service_class(
                service, "Response")
            writer = DataWriter(w.dp, Topic(w.dp, f"rq{node}/{name}Request", req), qos=qos)
            reader = DataReader(w.dp, Topic(w.dp, f"rr{node}/{name}Reply", rep), qos=qos)
            self.ends[service] = (req, writer, reader)
        wait_for(lambda: all(len(wr.get_matched_subscriptions()) and
                             len(rd.get_matched_publications())
                             for _, wr, rd in self.ends.values()),
                 what=f"the parameter services of {node}")

    def call(self, service: str, **fields):
        req, writer, reader = self.ends[service]
        self.seq += 1
        writer.write(req(client_guid=self.guid, sequence_number=self.seq, **fields))

        def reply():
            for sample in take(reader, 50):
                if sample.client_guid == self.guid and sample.sequence_number == self.seq:
                    return sample
            return None
        return wait_for(reply, what=f"a {service} reply from {self.node}")

    def set(self, name: str, value):
        kind = {bool: 1, int: 2, float: 3, str: 4}[type(value)]
        field_name = {1: "bool_value", 2: "integer_value", 3: "double_value",
                      4: "string_value"}[kind]
        param = msgs.Parameter(name=name, value=msgs.ParameterValue(
            type=kind, **{field_name: value}))
        return self.call("SetParameters", parameters=[param]).results[0]

    def get(self, name: str):
        value = self.call("GetParameters", names=[name]).values[0]
        return value.type, {1: value.bool_value, 2: value.integer_value,
                            3: value.double_value, 4: value.string_value}.get(value.type)


def _sim(wire, *params):
    w, env, procs = wire
    sim = NodeProc("sim_node", ["--ros-args", "-p", "episodes:=1", *params], env)
    procs.append(sim)
    return sim


def test_parameter_services_read_only_live_and_typed(wire):
    """ros2 param list/get/describe/set against a DDS-backend sim_node: slot_rate is a
    read-only double (the set is refused with the reason), retransmit_s is live (the set
    takes effect, an int is promoted), a bad value or type is refused, use_sim_time too."""
    w, _, _ = wire
    events = w.reader("rt/parameter_events", "ParameterEvent")
    sim = _sim(wire, "-p", "slot_rate:=10")
    sim.wait_line("waiting for a subscriber")
    client = ParamClient(w, "/sim_node")
    names = client.call("ListParameters").result.names
    assert {"scenario", "seed", "slot_rate", "retransmit_s", "frame_id", "use_sim_time"} \
        <= set(names)
    assert client.get("slot_rate") == (3, 10.0)       # -p slot_rate:=10 is a double
    described = {d.name: d for d in client.call(
        "DescribeParameters", names=["slot_rate", "retransmit_s", "scenario"]).descriptors}
    assert (described["slot_rate"].type, described["slot_rate"].read_only) == (3, True)
    assert (described["retransmit_s"].type, described["retransmit_s"].read_only) == (3, False)
    assert described["scenario"].type == 4
    assert described["slot_rate"].description == sim_node.DESCRIPTIONS["slot_rate"]
    assert list(client.call("GetParameterTypes", names=["seed", "frame_id"]).types) == [2, 4]

    refused = client.set("slot_rate", 2.0)
    assert not refused.successful
    assert refused.reason == "Trying to set a read-only parameter: slot_rate."   # rclpy's text
    assert client.get("slot_rate") == (3, 10.0)
    # after a refused set the type is still double (not dynamic)
    assert client.call("DescribeParameters", names=["slot_rate"]).descriptors[0].type == 3

    accepted = client.set("retransmit_s", 2)
    assert accepted.successful, accepted.reason
    assert client.get("retransmit_s") == (3, 2.0)
    sim.wait_line(r"parameters set: retransmit_s = 2\.0")
    bad = client.set("retransmit_s", -1.0)
    assert not bad.successful and "retransmit_s" in bad.reason
    wrong = client.set("frame_id", 3)
    assert not wrong.successful and wrong.reason   # rclpy: "Wrong parameter type ..."
    clock = client.set("use_sim_time", True)
    assert not clock.successful and "publishes /clock" in clock.reason
    assert client.get("retransmit_s") == (3, 2.0)

    changed = wait_for(lambda: [c for e in take(events) for c in e.changed_parameters],
                       what="a parameter event")
    assert [(c.name, c.value.double_value) for c in changed] == [("retransmit_s", 2.0)]
    assert sim.stop() == 0 and "Traceback" not in sim.stderr, sim.stderr


def test_a_live_frame_id_reaches_the_latched_path_and_markers(wire):
    """Found on the real Jazzy: `ros2 param set /sim_node frame_id odom` on a sim that
    had finished its episode left /uav/path and /users/markers latched in the old frame
    (RViz kept drawing them in map). The latched topics are re-published in the new one."""
    w, env, procs = wire
    policy = NodeProc("policy_node", ["--ros-args", "-p", "policy:=hover"], env)
    procs.append(policy)
    sim = _sim(wire, "-p", "slot_rate:=0.0")
    sim.wait_line("all 1 episodes done", timeout=120)
    assert ParamClient(w, "/sim_node").set("frame_id", "odom").successful
    sim.wait_line(r"parameters set: frame_id = 'odom'")
    # readers that join now get what is latched: the last path and markers
    path = w.reader("rt/uav/path", "Path", latched=True)
    markers = w.reader("rt/users/markers", "MarkerArray", latched=True)
    got = wait_for(lambda: [p for p in take(path) if p.header.frame_id == "odom"],
                   what="/uav/path in frame odom")[-1]
    assert len(got.poses) == 76 and {p.header.frame_id for p in got.poses} == {"odom"}
    wait_for(lambda: [m for m in take(markers)
                      if [x.header.frame_id for x in m.markers] == ["odom"]],
             what="/users/markers in frame odom")
    assert sim.stop() == 0 and "Traceback" not in sim.stderr, sim.stderr


def test_exit_when_done_set_after_the_episodes_exits_at_once(wire):
    """Found on the real Jazzy: `ros2 param set /sim_node exit_when_done true` once the
    episodes were flown said it was set, and the node idled on."""
    w, env, procs = wire
    policy = NodeProc("policy_node", ["--ros-args", "-p", "policy:=hover"], env)
    procs.append(policy)
    sim = _sim(wire, "-p", "slot_rate:=0.0")
    sim.wait_line("all 1 episodes done", timeout=120)
    assert ParamClient(w, "/sim_node").set("exit_when_done", True).successful
    sim.wait_line("episodes were done: exiting")
    assert sim.proc.wait(timeout=30) == 0, sim.stderr
    assert "Traceback" not in sim.stderr, sim.stderr


def test_rosout_carries_the_log_lines(wire):
    """/rosout (transient local, as rcl's) holds the node's log lines with level, logger
    name and the call site."""
    w, _, _ = wire
    sim = _sim(wire)
    sim.wait_line("waiting for a subscriber")
    rosout = w.reader("rt/rosout", "Log", latched=True)
    logs = wait_for(lambda: [s for s in take(rosout) if s.name == "sim_node"
                             and "waiting for a subscriber" in s.msg], what="/rosout")
    assert logs[0].level == 20
    assert logs[0].file.endswith("sim_node.py") and logs[0].function == "on_service"
    assert sim.stop() == 0


def test_sim_node_publishes_clock_and_refuses_use_sim_time(wire):
    """sim_node is the clock: /clock carries each slot's stamp; use_sim_time:=true on
    sim_node itself (it would wait for itself forever) is one line and exit 2."""
    w, env, procs = wire
    clock = w.reader("rt/clock", "Clock")
    pose = w.reader("rt/uav/pose", "PointStamped")
    policy = NodeProc("policy_node", ["--ros-args", "-p", "policy:=hover"], env)
    procs.append(policy)
    sim = _sim(wire, *FAST)
    assert sim.wait(60) == 0, sim.stderr
    ticks = [s.clock.sec * 10**9 + s.clock.nanosec for s in take(clock)]
    stamps = [s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in take(pose)]
    assert len(ticks) == 76 and ticks == sorted(ticks) and ticks == stamps  # slots 0..T
    refused = NodeProc("sim_node", ["--ros-args", "-p", "use_sim_time:=true"], env)
    procs.append(refused)
    assert refused.wait(30) == 2
    lines = [ln for ln in refused.stderr.splitlines() if "error" in ln]
    assert len(lines) == 1 and "use_sim_time" in lines[0] and "publishes /clock" in lines[0]
    assert "Traceback" not in refused.stderr


@pytest.mark.parametrize("node", ["policy_node", "trainer_node"])
def test_use_sim_time_runs_on_sim_nodes_clock_or_is_refused(wire, tmp_path, node):
    """use_sim_time:=true on policy_node / trainer_node: on rclpy the node runs on
    sim_node's /clock (the parameter reads true; the lockstep episode is flown, the
    trainer takes its transitions); on the DDS backend it is one line and exit 2."""
    w, env, procs = wire
    args = ["--ros-args", "-p", "use_sim_time:=true"]
    args += (["-p", f"out_dir:={tmp_path}", "-p", "flying_policy:=''"]
             if node == "trainer_node" else ["-p", "policy:=hover"])
    proc = NodeProc(node, args, env)
    procs.append(proc)
    if env["UAV_RL_TRANSPORT"] == "dds":
        assert proc.wait(60) == 2
        lines = [ln for ln in proc.stderr.splitlines() if "error" in ln]
        assert len(lines) == 1 and "use_sim_time" in lines[0] and "rclpy" in lines[0], \
            proc.stderr
        assert "Traceback" not in proc.stderr
        return
    proc.wait_line("answering /uav/rss" if node == "policy_node" else "training config",
                   timeout=120)
    assert ParamClient(w, f"/{node}").get("use_sim_time") == (1, True)
    if node == "trainer_node":
        policy = NodeProc("policy_node", ["--ros-args", "-p", "policy:=hover"], env)
        procs.append(policy)
        policy.wait_line("answering /uav/rss", timeout=120)
    sim = _sim(wire, *FAST)
    assert sim.wait(120) == 0, sim.stderr
    sim.wait_line(r"episode 0: J = ")
    time.sleep(1.0)   # let the trainer take the last slots still queued before it stops
    assert proc.stop() == 0 and "Traceback" not in proc.stderr, proc.stderr
    if node == "trainer_node":   # saved at exit if not before: the episode's transitions
        taken = [int(n) for n in re.findall(r"checkpoint: (\d+) live transitions",
                                            proc.stderr)]
        assert taken and max(taken) > 0, proc.stderr


@pytest.mark.parametrize("node,after", [("policy_node", "transport: "),
                                        ("sim_node", "waiting for a subscriber"),
                                        ("trainer_node", "transport: ")])
def test_interrupted_at_start_or_running_exits_quietly(wire, tmp_path, node, after):
    """SIGINT while the node is still being built, or while it runs: exit 0, no
    traceback."""
    _, env, procs = wire
    args = ["--ros-args", "-p", f"out_dir:={tmp_path}"] if node == "trainer_node" else []
    proc = NodeProc(node, args, env)
    procs.append(proc)
    proc.wait_line(after)
    assert proc.stop(signal.SIGINT) == 0, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("value", ["abc", "300", "010", "0x10", "1_0"])
def test_a_bad_ros_domain_id_is_one_line_and_exit_2(wire, value):
    """Found on the real Jazzy: 'abc' made every node exit 0 without a word (rcl's init
    failure read as a Ctrl-C), 300 gave rcl's traceback; the DDS backend named it. Only
    plain decimal is taken: rcl reads '010' as 8 where int() reads 10."""
    import subprocess
    import sys
    _, env, _ = wire
    proc = subprocess.run([sys.executable, "-m", "uav_rl_ros.nodes.sim_node"],
                          env=dict(env, ROS_DOMAIN_ID=value), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip()
    assert "\n" not in line and line.endswith(
        f": error: ROS_DOMAIN_ID={value!r}: must be a whole number 0..232 (plain decimal)"
    ), proc.stderr


def test_a_node_survives_warnings_of_every_kind(wire, tmp_path):
    """Info, then warnings (bad moves), then more info: the node keeps flying (rclpy
    used to raise on the second severity from one logging line)."""
    w, env, procs = wire
    cmd = w.writer("rt/uav/cmd_move", "Twist")
    rss = w.reader("rt/uav/rss", "F64Array")
    sim = _sim(wire, "-p", "retransmit_s:=0.2", "-p", "slot_rate:=0.0")
    wait_for(lambda: take(rss), what="the first rss")
    cmd.write(w.twist(1e308, float("nan")))
    sim.wait_line("non-finite")
    sim.wait_line("re-published")
    assert sim.proc.poll() is None
    time.sleep(0.3)
    assert sim.stop() == 0 and "Traceback" not in sim.stderr, sim.stderr


def test_request_header_round_trip():
    """The reply echoes the request header: (client id, sequence number) first, then
    the fields, as rmw_cyclonedds' cdds_request_header_t."""
    req = msgs.service_class("GetParameters", "Request")(
        client_guid=0x0102030405060708, sequence_number=9, names=["a"])
    data = cdr.encode(req)
    assert data[4:12] == bytes.fromhex("0807060504030201")
    assert data[12:20] == (9).to_bytes(8, "little")
    assert data[20:24] == (1).to_bytes(4, "little")
