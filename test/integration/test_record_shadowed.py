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

"""A shadowed run over real DDS: sim_node + policy_node + recorder_node as processes, then
`uav-rl replay` scores each episode as `uav-rl eval` does, on the episode's own channel."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from dataclasses import replace

import pytest
import yaml

from helpers.nodes import LoggedNodes

from uav_rl_ros.evaluate import eval_users, optimal_episode, optimal_returns
from uav_rl_ros.scenarios import config_dir, load_scenario

EPISODES, SEED = 2, 4


def test_replay_of_a_shadowed_recording_scores_as_eval(tmp_path, monkeypatch):
    monkeypatch.setenv("UAV_RL_CACHE", str(tmp_path / "cache"))
    data = yaml.safe_load((config_dir() / "scenario_heterogeneous.yaml").read_text())
    data.update(name="shadowed", horizon=20,
                channel={"shadowing": {"model": "correlated", "std_db": 4, "decorrelation_m": 20}})
    data["users"]["count"] = 6
    scenario = tmp_path / "shadowed.yaml"
    scenario.write_text(yaml.safe_dump(data))
    bag = tmp_path / "run.mcap"

    nodes = LoggedNodes(tmp_path)
    try:
        rec = nodes.start("recorder_node", "-p", f"output:={bag}")
        nodes.wait_for(rec, "recording")
        sim = nodes.start("sim_node", "-p", f"scenario:={scenario}", "-p", f"episodes:={EPISODES}",
                          "-p", f"seed:={SEED}", "-p", "slot_rate:=0.0", "-p", "exit_when_done:=true")
        pol = nodes.start("policy_node", "-p", "policy:=es")
        assert sim.wait(90) == 0, sim.log.read_text()
        assert nodes.stop(rec) == 0, rec.log.read_text()
        nodes.stop(pol)
    finally:
        nodes.close()
    sim_j = {int(m.group(1)): float(m.group(2)) for m in
             re.finditer(r"episode (\d+): J = ([0-9.eE+-]+) bit/s/Hz", sim.log.read_text())}

    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "replay", str(bag), "--json"],
                       capture_output=True, text=True, timeout=240,
                       env={**os.environ, "UAV_RL_PROGRESS": "0"})
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    scn = load_scenario(scenario)
    users = eval_users(scn, EPISODES, SEED)
    eval_opt, _ = optimal_returns(scn, users)
    assert out["complete_episodes"] == EPISODES and out["notes"] == []
    for row in out["per_episode"]:
        i = row["episode"]
        assert row["yardstick"] == "true_channel"
        assert row["optimal_return"] == pytest.approx(eval_opt[i], abs=1e-6)
        plain = replace(scn, channel=replace(scn.channel, shadowing_std_db=0.0))
        assert abs(row["optimal_return"] - optimal_episode(plain, users.tracks[i], users.powers[i])[0]) > 1e-3
        assert row["return"] == pytest.approx(sim_j[i], abs=1e-6)
        assert row["flown_return"] == pytest.approx(row["return"], rel=1e-9)   # the /uav/pose path
