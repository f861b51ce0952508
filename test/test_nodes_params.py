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

"""Node parameters: the shipped params files mirror the declared defaults, and a bad value
ends the node at start with exit code 2 and one line naming it."""
from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from uav_rl_ros.nodes import policy_node, recorder_node, replay_node, sim_node, trainer_node
from uav_rl_ros.scenarios import config_dir

from helpers.nodes import REPO, node_env

MODULES = {"sim_node": sim_node, "policy_node": policy_node, "trainer_node": trainer_node}


@pytest.mark.parametrize("node", sorted(MODULES))
def test_params_file_mirrors_the_declared_defaults(node):
    data = yaml.safe_load((config_dir() / f"{node}.yaml").read_text())
    assert list(data) == [f"/**/{node}"]          # the node in any namespace
    params = data[f"/**/{node}"]["ros__parameters"]
    assert params == MODULES[node].DEFAULTS
    assert MODULES[node].check_parameters(dict(MODULES[node].DEFAULTS)) is None


EVERY_NODE = {**MODULES, "recorder_node": recorder_node, "replay_node": replay_node}


def _documented(node: str) -> list[str]:
    """The parameter names of the node's table in msg_docs/nodes.md, in order."""
    text = (REPO / "msg_docs" / "nodes.md").read_text()
    section = text.split(f"\n## {node}\n", 1)[1].split("\n## ", 1)[0]
    return [line.split("`")[1] for line in section.splitlines() if line.startswith("| `")]


@pytest.mark.parametrize("node", sorted(EVERY_NODE))
def test_every_parameter_is_described_and_documented(node):
    # `ros2 param describe` shows DESCRIPTIONS; msg_docs/nodes.md lists the same names.
    mod = EVERY_NODE[node]
    assert list(mod.DESCRIPTIONS) == list(mod.DEFAULTS)
    for name, text in mod.DESCRIPTIONS.items():
        assert text.strip() and "\n" not in text and len(text) <= 100, name
    assert _documented(node) == list(mod.DEFAULTS)


@pytest.mark.parametrize("node, args, fragments", [
    ("sim_node", ["-p", "clock:=sideways"], ["'clock'", "'sideways'"]),
    ("sim_node", ["-p", "slot_rate:=-1"], ["'slot_rate' = -1.0", ">= 0"]),
    ("sim_node", ["-p", "clock:=realtime", "-p", "slot_rate:=0.0"], ["realtime"]),
    ("sim_node", ["-p", "scenario:=missing.yaml"], ["'scenario'", "missing.yaml"]),
    ("sim_node", ["-p", "episodes:=-3"], ["'episodes'", "-3"]),
    ("sim_node", ["-p", "retransmit_s:=nan"], ["'retransmit_s'"]),
    ("sim_node", ["-p", "start_delay_s:=-0.5"], ["'start_delay_s' = -0.5", "[0, 3600]"]),
    ("sim_node", ["-p", "start_delay_s:=2000000.0"], ["'start_delay_s' = 2000000.0"]),
    ("sim_node", ["-p", "seed:=zero"], ["'seed'", "'zero'"]),
    ("sim_node", ["-p", "frame_id:=/map"], ["'frame_id' = '/map'", "leading '/'"]),
    ("policy_node", ["-p", "checkpoint:=/nonexistent"], ["'checkpoint'", "/nonexistent"]),
    ("policy_node", ["-p", "policy:=oracle"], ["'oracle'", "truth"]),
    # a walkthrough's: uav-rl's dpg:PATH spelling got the list of policies, not the way
    ("policy_node", ["-p", "policy:=dpg:/x.safetensors"],
     ["'dpg:/x.safetensors'", "-p policy:=dpg -p checkpoint:=/x.safetensors"]),
    ("policy_node", ["-p", "exploration_noise:=-0.1"], ["'exploration_noise'"]),
    ("policy_node", ["-p", "area:=[0.0, 100.0, 50.0]"], ["'area'"]),
    ("policy_node", ["-p", "area:=[0.0, 0.0, 0.0, 0.0]"], ["'area'", "xmin < xmax"]),
    ("policy_node", ["-p", "altitude:=-30.0"], ["'altitude' = -30.0", "0 = not told"]),
    ("policy_node", ["-p", "altitude:=.nan"], ["'altitude' = nan"]),
    ("policy_node", ["-p", "policy:=es", "-p", "checkpoint:=x.safetensors"], ["only policy dpg"]),
    # Found on the real Jazzy: V = 1e308 m was flown where no start event bounded it.
    ("policy_node", ["-p", "max_step:=1.0e+308"], ["'max_step' = 1e+308", "(0, 10000]"]),
    ("policy_node", ["-p", "area:=[0.0, 1.0e+300, 0.0, 100.0]"], ["'area'", "within 1e+07"]),
    ("policy_node", ["-p", "start:=[1.0e+300, 0.0]"], ["'start'", "<= 1e+07"]),
    ("trainer_node", ["-p", "checkpoint_every_s:=0.0"], ["'checkpoint_every_s'"]),
    ("trainer_node", ["-p", "config:=/nonexistent.yaml"], ["'config'", "/nonexistent.yaml"]),
    ("trainer_node", ["-p", "logs_dir:=/nonexistent/logs"], ["'logs_dir'", "/nonexistent/logs"]),
    # Found on the real Jazzy: a missing file was accepted, and the validation bar was off.
    ("trainer_node", ["-p", "flying_policy:=dpg:/nonexistent.safetensors"],
     ["'flying_policy'", "/nonexistent.safetensors"]),
    ("trainer_node", ["-p", "out_dir:=README.md"], ["'out_dir'", "not a directory"]),
    ("trainer_node", ["-p", "out_dir:=/proc/uav_rl_ros_x"], ["'out_dir'", "cannot be created"]),
])
def test_bad_parameter_exits_2_with_one_line(node, args, fragments):
    proc = subprocess.run([sys.executable, "-m", f"uav_rl_ros.nodes.{node}", "--ros-args"] + args,
                          capture_output=True, text=True, env=node_env(), cwd=REPO, timeout=60)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and "[INFO]" not in ln]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith(f"{node}.py: error: parameter ")
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_a_parameter_the_node_does_not_have_is_named_in_a_warning():
    # realtime at 500 Hz with no policy: one 75-slot episode of hovering, then exit
    args = ["-p", "clock:=realtime", "-p", "slot_rate:=500.0", "-p", "episodes:=1",
            "-p", "exit_when_done:=true", "-p", "frobnicate:=1", "-p", "sim_node:seeed:=3"]
    proc = subprocess.run([sys.executable, "-m", "uav_rl_ros.nodes.sim_node", "--ros-args"] + args,
                          capture_output=True, text=True, env=node_env(), cwd=REPO, timeout=60)
    assert proc.returncode == 0, proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if "ignored parameter(s)" in ln]
    assert len(warned) == 1 and "'frobnicate', 'seeed'" in warned[0], proc.stderr
    assert "use_sim_time" not in warned[0]


def test_arguments_before_ros_args_are_named_in_a_warning():
    """Found on the real Jazzy: `ros2 run uav_rl_ros sim_node -p seed:=3` ran seed 0 without
    a word (rclpy ignores them too)."""
    args = ["-p", "seed:=3", "--ros-args", "-p", "clock:=realtime", "-p", "slot_rate:=500.0",
            "-p", "episodes:=1", "-p", "exit_when_done:=true"]
    proc = subprocess.run([sys.executable, "-m", "uav_rl_ros.nodes.sim_node"] + args,
                          capture_output=True, text=True, env=node_env(), cwd=REPO, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "seed 0" in proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if "ignored argument(s)" in ln]
    assert len(warned) == 1 and "'-p' 'seed:=3'" in warned[0] and "--ros-args" in warned[0]


def test_a_trainer_config_that_does_not_fit_the_checkpoint_is_refused(tmp_path):
    import torch  # noqa: F401 -- the trainer builds networks

    from uav_rl_ros.learner.config import TrainConfig
    from uav_rl_ros.nodes.trainer_core import TrainerCore

    cfg = dict(hidden=[8], buffer_size=100, batch_size=32, val_episodes=2, train_scenarios=["heterogeneous"])
    TrainerCore(TrainConfig(**cfg), tmp_path / "run", resume=False).checkpoint()
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump({**cfg, "hidden": [16]}))
    proc = subprocess.run([sys.executable, "-m", "uav_rl_ros.nodes.trainer_node", "--ros-args",
                           "-p", f"config:={other}", "-p", f"out_dir:={tmp_path / 'run'}"],
                          capture_output=True, text=True, env=node_env(), cwd=REPO, timeout=60)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and "[INFO]" not in ln]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "'out_dir'" in lines[0] and "hidden" in lines[0]


def test_a_shared_files_wildcard_entries_are_not_warned_about(tmp_path):
    shared = tmp_path / "fleet.yaml"
    shared.write_text("/**:\n  ros__parameters:\n    robot_id: 7\n"
                      "/**/sim_node:\n  ros__parameters:\n    episodes: 1\n    exit_when_done: true\n"
                      "    clock: realtime\n    slot_rate: 500.0\n"
                      "/sim_node:\n  ros__parameters:\n    typo_here: 1\n")
    proc = subprocess.run([sys.executable, "-m", "uav_rl_ros.nodes.sim_node", "--ros-args",
                           "--params-file", str(shared)],
                          capture_output=True, text=True, env=node_env(), cwd=REPO, timeout=60)
    assert proc.returncode == 0, proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if "ignored parameter(s)" in ln]
    # robot_id is for the fleet (a /** key), typo_here was addressed to sim_node by name
    assert len(warned) == 1 and "'typo_here'" in warned[0] and "robot_id" not in warned[0]
