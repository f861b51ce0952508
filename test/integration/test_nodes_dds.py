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

"""The nodes as separate OS processes over real Cyclone DDS on loopback.

The test process joins the domain as a plain cyclonedds participant with its own type
definitions (not the project's): it reads the wire as a ROS 2 tool would and, for the
injection tests, writes hostile samples itself.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from uav_rl_ros.policy_registry import make_policy
from uav_rl_ros.evaluate import eval_users, rollout
from uav_rl_ros.nodes.common import rss_data
from uav_rl_ros.nodes.policy_core import PolicyCore, PolicyFactory
from uav_rl_ros.nodes.sim_core import SimCore
from uav_rl_ros.scenarios import UserDraw, load_scenario
from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI

from helpers.nodes import (
    NodeProc, Wire, finite_moves, make_checkpoint, matched, node_env, take, wait_for)

FAST = ["-p", "slot_rate:=0.0", "-p", "exit_when_done:=true"]


@pytest.fixture
def wire(monkeypatch):
    env = node_env()
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CYCLONEDDS_URI)
    w = Wire(int(env["ROS_DOMAIN_ID"]))
    procs = []
    yield w, env, procs
    for p in procs:
        p.kill()
    w.close()


def _run_until_sim_exits(w, sim, readers, timeout=40.0):
    """Collect samples from the raw readers until sim_node exits; {name: [samples]}."""
    got = {name: [] for name in readers}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for name, r in readers.items():
            got[name] += take(r, 1000)
        if sim.proc.poll() is not None:
            time.sleep(0.2)
            for name, r in readers.items():
                got[name] += take(r, 1000)
            return got
        time.sleep(0.02)
    raise AssertionError(f"sim_node did not finish; stderr:\n{sim.stderr}")


def _ends(samples):
    events = [json.loads(s.data) for s in samples]
    return [e for e in events if e["event"] == "end"]


def _node_names(samples):
    return {(n.node_namespace.rstrip("/") + "/" + n.node_name)
            for s in samples for n in s.node_entities_info_seq}


def test_lockstep_es_matches_eval_and_the_wire_speaks_ros(wire):
    """Two processes fly two lockstep episodes: J equals `uav-rl eval`'s (evaluate.rollout);
    a plain DDS reader decodes every move on rt/uav/cmd_move as a Twist; both nodes are
    listed on ros_discovery_info."""
    w, env, procs = wire
    readers = {"episode": w.reader("rt/uav/episode", "String", latched=True),
               "cmd": w.reader("rt/uav/cmd_move", "Twist"),
               "info": w.reader("ros_discovery_info", "ParticipantInfo", latched=True)}
    procs.append(NodeProc("policy_node", ["--ros-args", "-p", "policy:=es", "-p", "seed:=3"],
                          env))
    sim = NodeProc("sim_node", ["--ros-args", "-p", "episodes:=2", "-p", "seed:=3"] + FAST,
                   env)
    procs.append(sim)
    got = _run_until_sim_exits(w, sim, readers)
    assert sim.wait() == 0, sim.stderr
    scn = load_scenario("heterogeneous")
    ref = rollout(make_policy("es", scn, 3), scn, eval_users(scn, 2, 3), 3).returns
    js = [e["return"] for e in _ends(got["episode"])]
    np.testing.assert_allclose(js, ref, rtol=1e-6)
    moves = finite_moves(got["cmd"])
    assert len(moves) >= 2 * scn.horizon and np.isfinite(moves).all()
    assert (moves[:, 0] >= 0).all() and (moves[:, 0] <= scn.max_step).all()
    assert {"/sim_node", "/policy_node"} <= _node_names(got["info"])
    assert sim.stderr.count(": J = ") == 2 and "Traceback" not in sim.stderr
    policy = procs[0]
    assert policy.stop() == 0 and "Traceback" not in policy.stderr


def test_lockstep_dpg_matches_in_process_rollouts(wire, tmp_path):
    w, env, procs = wire
    ckpt = make_checkpoint(tmp_path / "p.safetensors", seed=3)
    episodes = w.reader("rt/uav/episode", "String", latched=True)
    procs.append(NodeProc("policy_node", ["--ros-args", "-p", f"checkpoint:={ckpt}"], env))
    sim = NodeProc("sim_node", ["--ros-args", "-p", "episodes:=2", "-p", "seed:=1",
                                "-p", "scenario:=two-stage"] + FAST, env)
    procs.append(sim)
    got = _run_until_sim_exits(w, sim, {"episode": episodes})
    assert sim.wait() == 0, sim.stderr
    js = [e["return"] for e in _ends(got["episode"])]
    scn = load_scenario("two-stage")
    users = eval_users(scn, 2, 1)
    for i, j in enumerate(js):
        # rollout of that one episode: the same N = 1 inference as the node's (see
        # test_nodes_policy_core for why a batched eval can differ at ~1e-5).
        one = UserDraw(users.tracks[i:i + 1], users.powers[i:i + 1])
        ref = rollout(make_policy(f"dpg:{ckpt}", scn, 1), scn, one, 1).returns[0]
        assert j == pytest.approx(ref, rel=1e-6)
    assert len(js) == 2


@pytest.mark.parametrize("args, cmd_topic, ns", [
    (["-r", "__ns:=/uav2", "-r", "uav/cmd_move:=/x"], "rt/x", "/uav2"),
    (["-r", "/uav/cmd_move:=/x"], "rt/x", ""),
])
def test_remap_and_namespace_move_both_nodes_and_they_still_fly(wire, args, cmd_topic, ns):
    w, env, procs = wire
    cmd = w.reader(cmd_topic, "Twist")
    stray = w.reader("rt/uav/cmd_move", "Twist")
    episodes = w.reader(f"rt{ns}/uav/episode", "String", latched=True)
    info = w.reader("ros_discovery_info", "ParticipantInfo", latched=True)
    procs.append(NodeProc("policy_node", ["--ros-args", "-p", "policy:=es"] + args, env))
    sim = NodeProc("sim_node", ["--ros-args", "-p", "episodes:=1"] + FAST + args, env)
    procs.append(sim)
    got = _run_until_sim_exits(w, sim, {"cmd": cmd, "episode": episodes, "info": info,
                                        "stray": stray})
    assert sim.wait() == 0, sim.stderr
    assert len(_ends(got["episode"])) == 1
    assert len(finite_moves(got["cmd"])) >= 75 and got["stray"] == []
    assert "moves on /x" in sim.stderr
    assert {f"{ns}/sim_node", f"{ns}/policy_node"} <= _node_names(got["info"])


def test_hostile_rss_never_gets_a_bad_move_out_of_policy_node(wire, tmp_path):
    w, env, procs = wire
    ckpt = make_checkpoint(tmp_path / "p.safetensors")
    cmd = w.reader("rt/uav/cmd_move", "Twist")
    rss = w.writer("rt/uav/rss", "F64Array")
    policy = NodeProc("policy_node", ["--ros-args", "-p", f"checkpoint:={ckpt}"], env)
    procs.append(policy)
    policy.wait_line("answering")
    wait_for(lambda: matched(cmd) and matched(rss), what="policy_node endpoints")
    good = [-80.0 - i for i in range(15)]
    nan = list(good)
    nan[3] = math.nan
    inf = list(good)
    inf[0] = math.inf
    script = [
        (0, 0, good, 2, "move"), (0, 1, good, 2, "move"), (0, 2, nan, 2, "hover"),
        (0, 3, inf, 2, "hover"), (0, 4, good[:7], 2, "move"),            # K changed
        (0, 4, good[:7], 2, "repeat"),        # a copy: the cached move
        (0, 4, good[:7], 2, "repeat"),        # and again
        (0, 1, good, 2, None),                # out of order
        (0, 6, good[:7], 2, "move"),          # dropped slot
        (-1, 7, good, 2, None), (0, 7.5, good, 2, None), (0, 7, good, 0, None),
        (0, 7, [], 2, None), (0, 7, [1e300] * 15, 2, "hover"),   # finite, but no reading
        (1, 0, good, 2, "move"),              # new episode (its layout claims 14 users)
    ]
    expected = [e for *_, e in script if e is not None]
    got = []
    for episode, slot, values, offset, _ in script:
        rss.write(w.rss(episode, slot, values, offset, 14 if (episode, slot) == (1, 0) else None))
        time.sleep(0.05)
    got = wait_for(lambda: got.extend(take(cmd, 100)) or (len(got) >= len(expected) and got),
                   what="the moves")
    time.sleep(0.3)
    got += take(cmd, 100)
    moves = finite_moves(got)
    assert len(moves) == len(expected)
    assert np.isfinite(moves).all() and (moves[:, 0] >= 0).all() and (moves[:, 0] <= 2).all()
    for (z, th), kind, prev in zip(moves, expected, [None] + list(moves[:-1])):
        if kind == "hover":
            assert (z, th) == (0.0, 0.0)
        if kind == "repeat":
            assert (z, th) == tuple(prev)
    assert policy.proc.poll() is None
    for fragment in ("NaN or inf", "users", "older", "jumped", "data_offset", "stamp",
                     "1e+300 dBW", "layout.dim ('users': 14) disagrees"):
        assert fragment in policy.stderr, fragment
    assert policy.stop() == 0 and "Traceback" not in policy.stderr


def test_a_namespaced_policy_node_names_its_own_topics_in_warnings(wire):
    """A namespaced UAV's warning about a bad reading names the topic it came on, the one
    the user can `ros2 topic echo`, not the contract's /uav/rss."""
    w, env, procs = wire
    cmd = w.reader("rt/uav2/uav/cmd_move", "Twist")
    rss = w.writer("rt/uav2/uav/rss", "F64Array")
    policy = NodeProc("policy_node", ["--ros-args", "-p", "policy:=es", "-r", "__ns:=/uav2"], env)
    procs.append(policy)
    policy.wait_line("answering")
    wait_for(lambda: matched(cmd) and matched(rss), what="policy_node endpoints")
    bad = [-80.0 - i for i in range(5)]
    bad[2] = math.nan
    rss.write(w.rss(0, 0, bad, 2))
    wait_for(lambda: "holds NaN or inf" in policy.stderr, what="the warning")
    line = next(x for x in policy.stderr.splitlines() if "holds NaN or inf" in x)
    assert "/uav2/uav/rss (0, 0) holds NaN or inf" in line, line
    assert "K = None" not in policy.stderr       # it hovered before it knew K
    assert policy.stop() == 0 and "Traceback" not in policy.stderr


def test_uav_rl_launch_moves_the_clock_of_a_second_uav(wire):
    """Two launches in two namespaces both drove the absolute /clock; --clock-topic gives the
    second its own (ros2 launch: clock_topic:=), and nothing of it is left on /clock."""
    import subprocess
    import sys
    w, env, procs = wire
    own = w.reader("rt/uav3/clock", "Clock")
    shared = w.reader("rt/clock", "Clock")
    pose = w.reader("rt/uav3/uav/pose", "PointStamped")
    proc = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "launch", "--namespace", "/uav3",
                           "--clock-topic", "/uav3/clock", "-p", "sim_node:episodes:=1",
                           "-p", "sim_node:exit_when_done:=true", "-p", "sim_node:slot_rate:=0.0",
                           "-p", "policy_node:policy:=es"], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    stamps = take(own, 1000)
    assert len(stamps) >= 10 and take(pose, 1000)
    assert take(shared, 1000) == []
    bad = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "launch", "--clock-topic", "clock"],
                         env=env, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0, bad.stderr
    assert "'clock' is not an absolute ROS topic name" in bad.stderr


def _sim_on_raw_wire(wire, tmp_path, *params):
    """sim_node flying one 8-slot episode of 4 users, with the raw rss and pose readers and a
    cmd_move writer of the test standing in for policy_node: (rss, pose, cmd, sim)."""
    w, env, procs = wire
    scenario = tmp_path / "short.yaml"
    scenario.write_text("name: short\nhorizon: 8\nstart: [50, 50]\n"
                        "users: {count: 4, region: [[70, 90], [30, 50]]}\n")
    rss = w.reader("rt/uav/rss", "F64Array")
    pose = w.reader("rt/uav/pose", "PointStamped")
    cmd = w.writer("rt/uav/cmd_move", "Twist")
    sim = NodeProc("sim_node", ["--ros-args", "-p", f"scenario:={scenario}", "-p", "episodes:=1",
                                *params] + FAST, env)
    procs.append(sim)
    return rss, pose, cmd, sim


def test_hostile_moves_are_clipped_or_hover_in_sim_node(wire, tmp_path):
    w = wire[0]
    rss, pose, cmd, sim = _sim_on_raw_wire(wire, tmp_path)
    hostile = [(math.nan, 0.0, 0.0), (1.0, math.inf, 0.0), (-1.0, 0.3, 0.0), (1e9, 0.0, 2.0),
               (1.0, 1.0, 1.0), (2.0, math.nan, 0.0), (3.0, 1.0, 2.0), (0.5, 1e300, 0.5)]
    answered, poses = set(), []
    deadline = time.monotonic() + 30
    while sim.proc.poll() is None and time.monotonic() < deadline:
        for s in take(rss, 50):
            key = (int(s.data[0]), int(s.data[1]))
            assert np.isfinite(s.data).all()
            if key[1] < len(hostile) and key not in answered:
                answered.add(key)
                z, th, _ = hostile[key[1]]
                cmd.write(w.twist(z, th))
        poses += take(pose, 50)
        time.sleep(0.01)
    poses += take(pose, 50)
    assert sim.wait() == 0, sim.stderr
    xy = np.array([(p.point.x, p.point.y) for p in poses])
    assert len(xy) == 9 and np.isfinite(xy).all()
    # Lockstep stamps count slots: 0.1 s apart when slot_rate is 0.
    ns = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in poses]
    assert set(np.diff(ns)) == {100_000_000} and {p.header.frame_id for p in poses} == {"map"}
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    np.testing.assert_allclose(steps, [h[2] for h in hostile], atol=1e-9)
    assert "non-finite move" in sim.stderr and "outside [0, 2]" in sim.stderr


def test_late_copies_of_a_move_are_not_flown_as_the_next_slot(wire, tmp_path):
    """A stand-in policy answers slot 2 only after three copies of its rss, then once per
    copy (as policy_node does after a link cut): sim_node flies one of them for slot 2
    and every later slot with its own move, including a slot-4 move equal to slot 3's."""
    w = wire[0]
    rss, pose, cmd, sim = _sim_on_raw_wire(wire, tmp_path, "-p", "retransmit_s:=0.2")
    steps = [0.2, 0.4, 0.6, 0.8, 0.8, 1.0, 1.2, 1.4]     # slot 4 repeats slot 3's move
    copies, poses = {}, []
    deadline = time.monotonic() + 30
    while sim.proc.poll() is None and time.monotonic() < deadline:
        for s in take(rss, 50):
            slot = int(s.data[1])
            copies[slot] = copies.get(slot, 0) + 1
            if slot >= len(steps):
                continue
            if slot == 2 and copies[slot] < 3:
                continue                                  # "lost": wait for copies
            for _ in range(3 if slot == 2 and copies[slot] == 3 else 1):
                cmd.write(w.twist(steps[slot], 0.25 * slot))
        poses += take(pose, 50)
        time.sleep(0.01)
    poses += take(pose, 50)
    assert sim.wait() == 0, sim.stderr
    assert copies[2] >= 3 and all(copies[t] == 1 for t in (0, 1, 3, 4, 5, 6, 7)), copies
    xy = np.array([(p.point.x, p.point.y) for p in poses])
    assert len(xy) == 9
    flown = np.diff(xy, axis=0)
    want = np.array([(z * math.cos(0.25 * t), z * math.sin(0.25 * t))
                     for t, z in enumerate(steps)])
    np.testing.assert_allclose(flown, want, atol=1e-9)


def test_hot_reload_switches_the_policy(wire, tmp_path):
    w, env, procs = wire
    a = make_checkpoint(tmp_path / "a.safetensors", seed=1)
    b = make_checkpoint(tmp_path / "b.safetensors", seed=2)
    cmd = w.reader("rt/uav/cmd_move", "Twist")
    rss = w.writer("rt/uav/rss", "F64Array")
    announce = w.writer("rt/trainer/checkpoint", "String", latched=True)
    policy = NodeProc("policy_node", ["--ros-args", "-p", f"checkpoint:={a}"], env)
    procs.append(policy)
    policy.wait_line("answering")
    wait_for(lambda: matched(cmd) and matched(rss) and matched(announce), what="endpoints")
    sim = SimCore(load_scenario("heterogeneous"), 0, 0)
    rows = [sim.begin_episode()[-1].payload.rss_dbw]
    for _ in range(5):
        rows.append([e for e in sim.step(1.0, 0.5) if e.kind == "slot"][0].payload.rss_dbw)

    def episode(ep):
        got = []
        for slot, row in enumerate(rows):
            rss.write(w.rss(ep, slot, row))
        wait_for(lambda: got.extend(take(cmd, 20)) or len(got) >= len(rows), what="moves")
        return finite_moves(got)

    with_a = episode(0)
    announce.write(w.t["String"](data=str(b)))
    policy.wait_line(f"loaded checkpoint {b}")
    with_b = episode(1)
    announce.write(w.t["String"](data=str(tmp_path / "missing.safetensors")))
    policy.wait_line("reload failed")
    still_b = episode(2)
    # In-process reference: the core fed the same samples with policy b.
    core = PolicyCore(PolicyFactory("dpg", str(b)))
    ref = np.array([(m.z, m.theta) for m in
                    (core.on_rss(rss_data(1, s, row)) for s, row in enumerate(rows))])
    assert not np.allclose(with_a, with_b)
    np.testing.assert_allclose(with_b, ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(still_b, ref, rtol=1e-12, atol=1e-12)
    assert policy.stop() == 0 and "Traceback" not in policy.stderr


def test_a_late_policy_node_is_waited_for_and_hears_r0(wire):
    """Something else reads /uav/rss first: lockstep sim_node publishes nothing until a
    /uav/cmd_move writer (the policy) is matched, so a policy_node that comes up late
    still hears slot 0 with its R_0 and flies the episode as the in-process rollout."""
    w, env, procs = wire
    early = w.reader("rt/uav/rss", "F64Array")
    episodes = w.reader("rt/uav/episode", "String", latched=True)
    sim = NodeProc("sim_node", ["--ros-args", "-p", "episodes:=1", "-p", "retransmit_s:=0.3"]
                   + FAST, env)
    procs.append(sim)
    sim.wait_line("waiting for a subscriber on /uav/rss and a publisher on /uav/cmd_move")
    time.sleep(1.0)
    assert not take(early, 10), "slot 0 went out before any policy"
    policy = NodeProc("policy_node", ["--ros-args", "-p", "policy:=es_filtered"], env)
    procs.append(policy)
    got = _run_until_sim_exits(w, sim, {"episode": episodes, "rss": early})
    assert sim.wait() == 0, sim.stderr
    scn = load_scenario("heterogeneous")
    ref = rollout(make_policy("es_filtered", scn, 0), scn, eval_users(scn, 1, 0), 0).returns
    np.testing.assert_allclose([e["return"] for e in _ends(got["episode"])], ref, rtol=1e-6)
    assert "R_0" not in policy.stderr, policy.stderr


def test_params_file_sets_the_run(wire, tmp_path):
    w, env, procs = wire
    import yaml

    from uav_rl_ros.scenarios import config_dir

    data = yaml.safe_load((config_dir() / "sim_node.yaml").read_text())
    data["/**/sim_node"]["ros__parameters"].update(
        scenario="two-stage", seed=2, episodes=1, slot_rate=0.0, exit_when_done=True)
    params = tmp_path / "sim.yaml"
    params.write_text(yaml.safe_dump(data))
    episodes = w.reader("rt/uav/episode", "String", latched=True)
    procs.append(NodeProc("policy_node", ["--ros-args", "-p", "policy:=es", "-p", "seed:=2"],
                          env))
    sim = NodeProc("sim_node", ["--ros-args", "--params-file", str(params)], env)
    procs.append(sim)
    got = _run_until_sim_exits(w, sim, {"episode": episodes})
    assert sim.wait() == 0, sim.stderr
    scn = load_scenario("two-stage")
    ref = rollout(make_policy("es", scn, 2), scn, eval_users(scn, 1, 2), 2).returns
    np.testing.assert_allclose([e["return"] for e in _ends(got["episode"])], ref, rtol=1e-6)
    assert "scenario two-stage" in sim.stderr


def test_realtime_hovers_without_moves_and_flies_with_them(wire):
    """realtime: slots tick on sim_node's timer whether or not a move came; with no
    policy_node the UAV hovers at q_0, once one runs it flies. Stamps are wall-clock."""
    w, env, procs = wire
    pose = w.reader("rt/uav/pose", "PointStamped")
    sim = NodeProc("sim_node", ["--ros-args", "-p", "clock:=realtime", "-p", "slot_rate:=40.0"],
                   env)
    procs.append(sim)
    alone = []
    wait_for(lambda: alone.extend(take(pose, 100)) or len(alone) >= 8, what="hover slots")
    assert {(p.point.x, p.point.y) for p in alone} == {(10.0, 10.0)}
    stamps = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in alone]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert abs(stamps[-1] - time.time()) < 60
    procs.append(NodeProc("policy_node", ["--ros-args", "-p", "policy:=es"], env))
    wait_for(lambda: any((p.point.x, p.point.y) != (10.0, 10.0) for p in take(pose, 100)),
             what="the UAV to leave q_0")
    assert sim.stop() == 0 and "Traceback" not in sim.stderr
