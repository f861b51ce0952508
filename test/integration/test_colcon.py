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

"""The package in a colcon workspace, as a ROS developer builds it: `colcon build`, the
executables where `ros2 run` looks, `colcon test` and `colcon test-result`.

colcon and colcon-ros come from PyPI (no ROS install is needed for an ament_python
package: colcon-ros builds it with setuptools and installs the ament index marker).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
EXECUTABLES = ("sim_node", "policy_node", "trainer_node")
FAST_SUBSET = "sim_core or policy_core"
FAST_FILES = ["test/test_nodes_sim_core.py", "test/test_nodes_policy_core.py"]

pytestmark = pytest.mark.skipif(shutil.which("colcon", path=str(BIN)) is None,
                                reason="colcon is not installed next to this interpreter")


def _copy_ignore(directory, names):
    skip = {".venv", ".git", "runs", "build", "install", "log", "__pycache__",
            ".pytest_cache", ".hypothesis"}
    return [n for n in names if n in skip or n.endswith((".pyc", ".egg-info"))]


def _env():
    env = dict(os.environ)
    env["PATH"] = str(BIN) + os.pathsep + env.get("PATH", "")
    for var in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "PYTHONPATH"):
        env.pop(var, None)
    env["UAV_RL_PROGRESS"] = "0"
    return env


def _run(cmd, cwd, env, timeout=300):
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


def test_colcon_build_test_and_test_result(tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(REPO, ws / "src" / "uav_rl_ros", ignore=_copy_ignore, symlinks=True)
    env = _env()
    listed = _run(["colcon", "list"], ws, env).stdout
    assert re.search(r"uav_rl_ros\s+src/uav_rl_ros\s+\(ros\.ament_python\)", listed), listed
    _run(["colcon", "build"], ws, env)

    prefix = ws / "install" / "uav_rl_ros"
    for name in EXECUTABLES:
        exe = prefix / "lib" / "uav_rl_ros" / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe
    share = prefix / "share" / "uav_rl_ros"
    for rel in ("package.xml", "launch/tracking.launch.py", "config/sim_node.yaml",
                "config/policy_node.yaml", "config/trainer_node.yaml", "msg_docs/topics.md"):
        assert (share / rel).is_file(), rel
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages"
            / "uav_rl_ros").is_file()

    # The installed executable runs from the install space (what `ros2 run` would start).
    site = next(prefix.glob("lib/python3*/site-packages"))
    run_env = dict(env, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    where = _run([sys.executable, "-c", "import uav_rl_ros; print(uav_rl_ros.__file__)"],
                 tmp_path, run_env).stdout.strip()
    assert where.startswith(str(prefix)), where
    proc = subprocess.run([str(prefix / "lib" / "uav_rl_ros" / "sim_node"), "--ros-args",
                           "-p", "clock:=sideways"], cwd=tmp_path, env=run_env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "parameter 'clock' = 'sideways'" in proc.stderr, proc.stderr

    # Naming the files as well as -k spares pytest importing every other test module.
    _run(["colcon", "test", "--pytest-args", "-k", FAST_SUBSET, *FAST_FILES], ws, env,
         timeout=600)
    result = _run(["colcon", "test-result", "--all"], ws, env).stdout
    m = re.search(r"Summary: (\d+) tests, (\d+) errors, (\d+) failures, (\d+) skipped", result)
    assert m, result
    tests, errors, failures, _ = map(int, m.groups())
    assert tests >= 30 and errors == 0 and failures == 0, result
