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

"""`uav-rl launch` (separate node processes, real DDS) and the ROS launch file."""
from __future__ import annotations

import ast
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from helpers.nodes import REPO, node_env

LAUNCH_FILE = REPO / "launch" / "tracking.launch.py"


def _launch(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "uav_rl_ros.cli", "launch", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=node_env(), cwd=REPO, **kw)


def _pids(stderr):
    return [int(p) for p in re.findall(r"started \w+ \(pid (\d+)\)", stderr)]


def _gone(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.parametrize("namespace", [[], ["--namespace", "/uav2"]])
def test_launch_flies_and_exits_with_sim_node(namespace):
    proc = _launch("-p", "sim_node:episodes:=1", "-p", "sim_node:exit_when_done:=true",
                   "-p", "sim_node:slot_rate:=0.0", "-p", "policy_node:policy:=es", *namespace)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert re.search(r"sim_node\]: episode 0: J = \d", err), err
    prefix = "/uav2" if namespace else ""
    assert f"moves on {prefix}/uav/cmd_move" in err
    pids = _pids(err)
    assert len(pids) == 2 and all(_gone(p) for p in pids)
    assert "Traceback" not in err


def test_ctrl_c_reaches_every_node():
    proc = _launch("-p", "policy_node:policy:=es", "-p", "sim_node:slot_rate:=50.0")
    err = ""
    deadline = time.monotonic() + 40
    while "flying" not in err and time.monotonic() < deadline:
        err += proc.stderr.readline()
    assert "flying" in err, err
    proc.send_signal(signal.SIGINT)
    rest_out, rest_err = proc.communicate(timeout=30)
    err += rest_err
    assert proc.returncode == 0, err
    pids = _pids(err)
    assert len(pids) == 2 and all(_gone(p) for p in pids)
    assert "Traceback" not in err


def test_a_failing_node_stops_the_launch():
    proc = _launch("-p", "policy_node:policy:=oracle")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert "policy_node exited with code 2" in err and "'oracle'" in err
    assert all(_gone(p) for p in _pids(err))


@pytest.mark.parametrize("bad, fragment", [
    ("sim_node:episodes", "NODE:NAME:=VALUE"),
    ("ghost_node:x:=1", "'ghost_node' is not launched"),
    ("trainer_node:out_dir:=x", "'trainer_node' is not launched"),
])
def test_bad_override_is_one_line(bad, fragment):
    proc = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "launch", "-p", bad],
                          capture_output=True, text=True, env=node_env(), cwd=REPO, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], proc.stderr


def test_launch_file_starts_the_three_executables_with_their_params():
    tree = ast.parse(LAUNCH_FILE.read_text())
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert {"LaunchDescription", "Node", "Shutdown", "OpaqueFunction", "OnProcessExit"} <= names
    consts = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)}
    assert {"sim_node", "policy_node", "trainer_node", "uav_rl_ros"} <= consts
    setup = (REPO / "setup.py").read_text()
    for node in ("sim_node", "policy_node", "trainer_node"):
        assert f"'{node} = uav_rl_ros.nodes.entry:{node}'" in setup
        assert (REPO / "config" / f"{node}.yaml").is_file()
    compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), "exec")


def _launch_module():
    pytest.importorskip("launch_ros", reason="ROS 2 launch is not installed here")
    pytest.importorskip("ament_index_python", reason="ROS 2 launch is not installed here")
    import importlib.util

    spec = importlib.util.spec_from_file_location("tracking_launch", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_launch_file_builds_under_ros():
    module = _launch_module()
    from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

    try:
        get_package_share_directory("uav_rl_ros")
    except PackageNotFoundError:
        pytest.skip("uav_rl_ros is not in the ament index: colcon build it and source the workspace")
    from launch import LaunchContext, LaunchDescription
    from launch_ros.actions import Node

    desc = module.generate_launch_description()
    assert isinstance(desc, LaunchDescription)
    context = LaunchContext()
    for entity in desc.entities[:-1]:
        entity.visit(context)
    nodes = [a for a in desc.entities[-1].execute(context) if isinstance(a, Node)]
    assert [n.node_executable for n in nodes] == ["sim_node", "policy_node"]


def test_launch_arguments_are_read_strictly():
    """with_trainer:=ture started no trainer without a word (anything not 'true' was false);
    clock_topic gives a second launch its own clock, and a bad one ends the launch."""
    module = _launch_module()
    assert [module.launch_bool("with_trainer", v) for v in ("true", "True", "1", "false", "0")] \
        == [True, True, True, False, False]
    for bad in ("ture", "maybe", "yes", ""):
        with pytest.raises(module.BadLaunchArgument, match=re.escape(f"with_trainer:={bad}: expected")):
            module.launch_bool("with_trainer", bad)
    from launch import LaunchContext

    context = LaunchContext()
    context.launch_configurations.update(namespace="/uav2", with_trainer="true",
                                         clock_topic="/uav2/clock")
    for name in module.NODES:
        context.launch_configurations[f"{name}_params"] = str(REPO / "config" / f"{name}.yaml")
    from launch_ros.actions import Node

    nodes = [a for a in module._nodes(context) if isinstance(a, Node)]
    assert [n.node_executable for n in nodes] == list(module.NODES)
    for n in nodes:
        rules = [(a[0].perform(context), b[0].perform(context)) for a, b in n._Node__remappings]
        assert rules == [("/clock", "/uav2/clock")], rules
    context.launch_configurations["clock_topic"] = "clock"
    with pytest.raises(module.BadLaunchArgument, match="clock_topic: clock topic 'clock' is not"):
        module._nodes(context)


def test_a_failing_sim_node_fails_the_ros_launch():
    """Issue 12 item 8: sim_node exiting 2 ends the launch with an error (ros2 launch
    exits 1); exiting 0 shuts it down cleanly."""
    module = _launch_module()
    from types import SimpleNamespace

    from launch.actions import Shutdown

    with pytest.raises(module.EssentialNodeFailed, match="sim_node exited with code 2"):
        module._sim_node_exited(SimpleNamespace(returncode=2), None)
    actions = module._sim_node_exited(SimpleNamespace(returncode=0), None)
    assert [type(a) for a in actions] == [Shutdown]


def test_a_failing_policy_or_trainer_node_fails_the_ros_launch():
    """policy_node exiting 2 (a bad parameter) left sim_node waiting for moves and the
    launch up; now any node's failure ends it with an error, unless it is stopping anyway."""
    module = _launch_module()
    from types import SimpleNamespace

    running, stopping = SimpleNamespace(is_shutdown=False), SimpleNamespace(is_shutdown=True)
    for name in ("policy_node", "trainer_node"):
        on_exit = module._node_exited(name)
        with pytest.raises(module.EssentialNodeFailed, match=f"{name} exited with code 2"):
            on_exit(SimpleNamespace(returncode=2), running)
        assert on_exit(SimpleNamespace(returncode=0), running) is None
        assert on_exit(SimpleNamespace(returncode=-9), stopping) is None
    assert module._sim_node_exited(SimpleNamespace(returncode=1), stopping) is None


def test_a_params_file_that_is_not_parameters_is_refused(tmp_path):
    """Found on the real Jazzy: a sim_node_params file holding a YAML list was taken as
    empty, and sim_node started on its defaults without a word."""
    module = _launch_module()
    listed = tmp_path / "list.yaml"
    listed.write_text("- scenario: anywhere\n")
    broken = tmp_path / "broken.yaml"
    broken.write_text("/sim_node: {ros__parameters: [\n")
    for path, needle in ((listed, "holds a list, not a mapping"), (broken, "not YAML (line"),
                         (tmp_path / "none.yaml", "cannot read it")):
        with pytest.raises(module.BadParamsFile, match=re.escape(needle)) as e:
            module.read_params_file("sim_node_params", str(path))
        assert str(e.value).startswith(f"sim_node_params:={path}: ")
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert module.read_params_file("sim_node_params", str(empty)) == {}

    # Found on the real Jazzy: a training config given as a params file said only "'name' is
    # neither a node name nor ros__parameters", without the argument or the file.
    from launch import LaunchContext
    config = tmp_path / "train.yaml"
    config.write_text("name: default\nepisodes: 10\n")
    context = LaunchContext()
    context.launch_configurations["policy_node_params"] = str(config)
    with pytest.raises(module.BadParamsFile, match="neither a node name") as e:
        module._parameters("policy_node", "", context)
    assert str(e.value).startswith(f"policy_node_params:={config}: ")


def _sourced_workspace():
    import shutil

    if shutil.which("ros2") is None:
        pytest.skip("the ros2 CLI is not on PATH (source a ROS 2 workspace)")
    _launch_module()
    from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

    try:
        get_package_share_directory("uav_rl_ros")
    except PackageNotFoundError:
        pytest.skip("uav_rl_ros is not in the ament index: colcon build it and source the workspace")


def test_ros2_launch_ends_when_policy_node_fails(tmp_path):
    _sourced_workspace()
    bad = tmp_path / "policy.yaml"
    bad.write_text("/policy_node:\n  ros__parameters:\n    policy: oracle\n")
    proc = subprocess.run(["ros2", "launch", "uav_rl_ros", "tracking.launch.py",
                           f"policy_node_params:={bad}"], capture_output=True, text=True,
                          env=node_env(), timeout=90)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0, out
    assert "policy_node exited with code 2" in out, out
    pids = [int(p) for p in re.findall(r"\[(?:sim|policy)_node-\d+\]: process started with pid "
                                       r"\[(\d+)\]", out)]
    assert len(pids) == 2 and all(_gone(p) for p in pids), out


def test_launch_with_trainer_starts_and_stops_all_three(tmp_path):
    config = tmp_path / "train.yaml"
    config.write_text("hidden: [16]\nbuffer_size: 1000\nval_episodes: 2\n"
                      "train_scenarios: [heterogeneous]\n")
    proc = _launch("--with-trainer", "-p", "sim_node:episodes:=2", "-p", "sim_node:slot_rate:=40.0",
                   "-p", "sim_node:exit_when_done:=true", "-p", "policy_node:policy:=es",
                   "-p", f"trainer_node:config:={config}",
                   "-p", f"trainer_node:out_dir:={tmp_path / 'run'}")
    out, err = proc.communicate(timeout=90)
    assert proc.returncode == 0, err
    pids = _pids(err)
    assert len(pids) == 3 and all(_gone(p) for p in pids)
    assert "trainer_node]: training config" in err and "Traceback" not in err
