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

"""Every command's --help says what it does and shows an example (and starts nothing)."""
import subprocess
import sys

import pytest

NODES = ["sim_node", "policy_node", "trainer_node", "recorder_node", "replay_node"]


@pytest.mark.parametrize("node", NODES)
def test_node_help(node):
    r = subprocess.run([sys.executable, "-m", f"uav_rl_ros.nodes.{node}", "--help"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert out.startswith("usage:") and node in out
    assert f"{node} --ros-args" in out            # an example invocation
    assert "parameters (name: default):" in out
    assert "transport:" not in out + r.stderr     # --help must not start a node


def test_uav_rl_help_lists_every_subcommand():
    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "--help"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0
    for sub in ("optimal", "eval", "train", "replay", "demo", "figures", "launch"):
        assert sub in r.stdout
        h = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", sub, "--help"], capture_output=True,
                           text=True, timeout=60)
        assert h.returncode == 0 and "example:" in h.stdout and f"uav-rl {sub}" in h.stdout
