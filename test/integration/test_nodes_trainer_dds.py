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

"""trainer_node live: it learns from the topics of a flying sim_node/policy_node pair,
writes checkpoints that policy_node hot-reloads, and resumes from them."""
from __future__ import annotations

import importlib.util
import re
import time

import pytest
import yaml

from uav_rl_ros.learner.agent import load_agent

from helpers.nodes import NodeProc, make_checkpoint, no_cyclone_rmw, node_env


@pytest.mark.slow
def test_trainer_learns_live_announces_and_resumes(tmp_path):
    env = node_env()
    config = tmp_path / "train.yaml"
    config.write_text(yaml.safe_dump(dict(
        name="live", hidden=[32, 32], learning_starts=64, batch_size=32, buffer_size=10000,
        num_envs=1, updates_per_step=1.0, critic_warmup=0, train_scenarios=["heterogeneous"],
        val_episodes=2)))
    out = tmp_path / "run"
    trainer_args = ["--ros-args", "-p", f"config:={config}", "-p", f"out_dir:={out}",
                    "-p", "checkpoint_every_s:=0.5",
                    # no bar: this short run is not meant to beat a trained policy
                    "-p", "flying_policy:=''"]
    procs = []
    try:
        trainer = NodeProc("trainer_node", trainer_args, env)
        policy = NodeProc("policy_node", ["--ros-args", "-p",
                                          f"checkpoint:={make_checkpoint(tmp_path / 'a.st')}"],
                          env)
        procs += [trainer, policy]
        trainer.wait_line("training config")
        policy.wait_line("answering")
        sim = NodeProc("sim_node", ["--ros-args", "-p", "episodes:=3", "-p", "slot_rate:=0.0",
                                    "-p", "exit_when_done:=true"], env)
        procs.append(sim)
        assert sim.wait(60) == 0, sim.stderr
        policy.wait_line(rf"loaded checkpoint {out.resolve()}/policy.safetensors", 30)
        # The trainer may lag behind the lockstep loop (an update per slot here); wait
        # until its checkpoints stop growing.
        counts = []
        while len(counts) < 3 or counts[-1] != counts[-3]:
            time.sleep(0.5)
            counts.append(len(re.findall("checkpoint: ", trainer.stderr)))
        assert trainer.stop() == 0, trainer.stderr
        assert policy.stop() == 0, policy.stderr
        # The last checkpoint (at the stop) holds all that was heard; policy.safetensors the
        # last policy announced, which policy_node loaded.
        _, progress = load_agent(out / "checkpoint.safetensors")
        # Every whole episode heard is 75 transitions (the first may start before the
        # trainer's subscription matched, and is then skipped).
        assert progress["transitions"] in (150, 225), trainer.stderr
        assert progress["source"] == "trainer_node"
        assert progress["episodes"] == progress["transitions"] // 75
        assert progress["updates"] == progress["transitions"] - 64 + 1
        assert (out / "checkpoint.safetensors").is_file()
        for p in (trainer, policy, sim):
            assert "Traceback" not in p.stderr, p.stderr
        again = NodeProc("trainer_node", trainer_args, env)
        procs.append(again)
        again.wait_line(rf"resumed from .*checkpoint.safetensors at episode "
                        rf"{progress['episodes']} \({progress['updates']} updates\)")
        assert again.stop() == 0, again.stderr
    finally:
        for p in procs:
            p.kill()


def test_trainer_node_assembles_the_wire_stream_and_announces(tmp_path, monkeypatch):
    """The test itself plays sim_node and policy_node on the wire (one short episode, then
    a poisoned one): trainer_node stores the whole episode, drops the poisoned one's rest, and
    announces its checkpoint on /trainer/checkpoint."""
    import json

    from uav_rl_ros.nodes.sim_core import SimCore
    from uav_rl_ros.scenarios import load_scenario
    from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI

    from helpers.nodes import Wire, matched, take, wait_for

    env = node_env()
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CYCLONEDDS_URI)
    w = Wire(int(env["ROS_DOMAIN_ID"]))
    config = tmp_path / "train.yaml"
    config.write_text(yaml.safe_dump(dict(hidden=[16], learning_starts=2, batch_size=2,
                                          buffer_size=100, num_envs=1, updates_per_step=1.0,
                                          train_scenarios=["heterogeneous"], val_episodes=2)))
    announced = w.reader("rt/trainer/checkpoint", "String", latched=True)
    writers = {"episode": w.writer("rt/uav/episode", "String", latched=True),
               "rss": w.writer("rt/uav/rss", "F64Array"),
               "reward": w.writer("rt/uav/reward", "Float64"),
               "cmd": w.writer("rt/uav/cmd_move", "Twist")}
    trainer = NodeProc("trainer_node", ["--ros-args", "-p", f"config:={config}",
                                        "-p", f"out_dir:={tmp_path / 'run'}",
                                        "-p", "checkpoint_every_s:=0.3",
                                        "-p", "flying_policy:=''"], env)
    try:
        trainer.wait_line("training config")
        wait_for(lambda: all(matched(x) for x in [announced, *writers.values()]),
                 what="trainer_node endpoints")
        scn = load_scenario("heterogeneous")
        core = SimCore(scn.__class__(**{**scn.__dict__, "horizon": 5}), 0, 2)

        def publish(events, poison_slot=None):
            for e in events:
                if e.kind == "episode":
                    writers["episode"].write(w.t["String"](data=json.dumps(e.payload)))
                elif e.kind == "slot":
                    s = e.payload
                    r = float("nan") if s.slot == poison_slot else s.reward
                    writers["reward"].write(w.t["Float64"](data=r))
                    writers["rss"].write(w.rss(s.episode, s.slot, s.rss_dbw))
            time.sleep(0.02)

        publish(core.begin_episode())
        for t in range(10):
            writers["cmd"].write(w.twist(1.5, 0.4))
            publish(core.step(1.5, 0.4), poison_slot=2 if t >= 5 else None)
        # the first announcement waits for a validation (optimal returns of the val set)
        got = wait_for(lambda: take(announced, 10), timeout=120, what="an announcement")
        path = got[-1].data
        assert path == str((tmp_path / "run" / "policy.safetensors").resolve())
        trainer.wait_line(f"announced {path} on /trainer/checkpoint")   # said, not only sent
        trainer.wait_line("non-finite /uav/reward nan")
        assert trainer.stop() == 0 and "Traceback" not in trainer.stderr
        _, progress = load_agent(tmp_path / "run" / "checkpoint.safetensors")
        # Episode 0 whole (5), episode 1 up to the poisoned reward of slot 2 (1).
        assert progress["transitions"] == 5 + 1 and progress["episodes"] == 1
    finally:
        trainer.kill()
        w.close()


def test_trainer_node_prefills_replay_from_recorded_runs(tmp_path):
    import dataclasses

    import numpy as np

    from uav_rl_ros.scenarios import load_scenario

    from helpers.nodes import write_tracking_bag

    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6)
    rng = np.random.default_rng(0)
    moves = list(zip(rng.uniform(0, 2, 18).tolist(), rng.uniform(0, 6, 18).tolist()))
    write_tracking_bag(tmp_path / "logs" / "a.mcap", scn, 1, 3, moves)
    (tmp_path / "logs" / "notes.mcap").write_bytes(b"not a bag")
    config = tmp_path / "train.yaml"
    config.write_text(yaml.safe_dump(dict(hidden=[16], buffer_size=100, batch_size=32, val_episodes=2,
                                          train_scenarios=["heterogeneous"])))
    trainer = NodeProc("trainer_node", ["--ros-args", "-p", f"config:={config}",
                                        "-p", f"out_dir:={tmp_path / 'run'}",
                                        "-p", f"logs_dir:={tmp_path / 'logs'}"], node_env())
    try:
        trainer.wait_line(rf"replay buffer: 18 transitions from {tmp_path / 'logs'}")
        trainer.wait_line("replay 18 transitions")
        assert trainer.stop() == 0 and "Traceback" not in trainer.stderr
        # A walkthrough's: nothing live heard, nothing written, and no word of it
        assert "no live transitions since the last checkpoint: nothing written to " \
               f"{tmp_path / 'run'}" in trainer.stderr, trainer.stderr
        assert not (tmp_path / "run" / "checkpoint.safetensors").exists()
    finally:
        trainer.kill()


@pytest.mark.parametrize("backend", ["dds", pytest.param("rclpy", marks=[pytest.mark.skipif(
    importlib.util.find_spec("rclpy") is None, reason="rclpy is not importable (source a "
    "ROS 2 Jazzy)"), pytest.mark.skipif(no_cyclone_rmw() is not None,
                                        reason=str(no_cyclone_rmw()))])])
def test_a_stop_takes_what_was_already_heard(tmp_path, monkeypatch, backend):
    """A lockstep sim flies on while trainer_node updates (or validates at a checkpoint),
    so a SIGINT can find slots in its queues: they go into the buffer and the last
    checkpoint, not away with the process."""
    import json

    from uav_rl_ros.nodes.sim_core import SimCore
    from uav_rl_ros.scenarios import load_scenario
    from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI

    from helpers.nodes import Wire, matched, wait_for

    env = dict(node_env(), UAV_RL_TRANSPORT=backend, RMW_IMPLEMENTATION="rmw_cyclonedds_cpp")
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CYCLONEDDS_URI)
    w = Wire(int(env["ROS_DOMAIN_ID"]))
    config = tmp_path / "train.yaml"
    # Many updates per transition: the trainer is far slower than the burst below.
    config.write_text(yaml.safe_dump(dict(hidden=[64, 64], learning_starts=2, batch_size=64,
                                          buffer_size=1000, num_envs=1, updates_per_step=15.0,
                                          critic_warmup=0, train_scenarios=["heterogeneous"],
                                          val_episodes=2)))
    writers = {"episode": w.writer("rt/uav/episode", "String", latched=True),
               "rss": w.writer("rt/uav/rss", "F64Array"),
               "reward": w.writer("rt/uav/reward", "Float64")}
    out = tmp_path / "run"
    trainer = NodeProc("trainer_node", ["--ros-args", "-p", f"config:={config}",
                                        "-p", f"out_dir:={out}", "-p", "checkpoint_every_s:=600.0",
                                        "-p", "flying_policy:=''"], env)
    try:
        trainer.wait_line("training config")
        wait_for(lambda: all(matched(x) for x in writers.values()), what="trainer_node endpoints")
        scn = load_scenario("heterogeneous")
        sim = SimCore(scn.__class__(**{**scn.__dict__, "horizon": 10}), 0, 3)
        events = sim.begin_episode()
        while events:                     # three episodes at once, as fast as DDS takes them
            for e in events:
                if e.kind == "episode":
                    writers["episode"].write(w.t["String"](data=json.dumps(e.payload)))
                elif e.kind == "slot":
                    s = e.payload
                    writers["reward"].write(w.t["Float64"](data=s.reward))
                    writers["rss"].write(w.rss(s.episode, s.slot, list(s.move) + s.rss_dbw, 4))
            events = sim.step(1.5, 0.4) if sim.in_episode else []
        time.sleep(0.1)
        # (Without the drain at the stop this kept 11 of the 30 here.)
        assert trainer.stop() == 0 and "Traceback" not in trainer.stderr
        assert "disagrees" not in trainer.stderr      # the layout sent is the true one
        _, progress = load_agent(out / "checkpoint.safetensors")
        assert progress["transitions"] == 30 and progress["episodes"] == 3, trainer.stderr
        assert f"transport: {'rclpy' if backend == 'rclpy' else 'cyclonedds'}" in trainer.stderr
    finally:
        trainer.kill()
        w.close()


def test_the_default_out_dir_is_per_namespace(tmp_path):
    """Found on the real Jazzy: two UAVs' trainer_nodes (-r __ns:=/uav1, /uav2) both wrote
    and resumed runs/trainer_node. The default takes the namespace; an explicit one stays."""
    env = node_env()
    trainer = NodeProc("trainer_node", ["--ros-args", "-r", "__ns:=/uav2",
                                        "-p", "flying_policy:=''"], env, cwd=tmp_path)
    try:
        trainer.wait_line(r"out_dir runs/trainer_node/uav2 \(the default, under namespace "
                          r"/uav2\)", timeout=120)
        trainer.wait_line(r"training config .* into runs/trainer_node/uav2 ", timeout=120)
        assert trainer.stop() == 0 and "Traceback" not in trainer.stderr, trainer.stderr
    finally:
        trainer.kill()
