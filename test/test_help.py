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
