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

"""`uav-rl replay` of runs on channels the SCA cannot model (correlated shadowing,
realised LoS, fading): J optimal is `uav-rl eval`'s yardstick on the episode's own channel,
rebuilt from the truth's ``draw`` record; a truth without it (older bags) still replays.

The bags are SimCore's episodes as recorder_node records them (truth as metadata, with
/uav/pose) and as ``ros2 bag record`` does (truth as a /sim/truth topic, no pose).
"""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import yaml

from helpers.nodes import write_tracking_bag

from uav_rl_ros.bag import cdr
from uav_rl_ros.evaluate import eval_users, optimal_episode, optimal_returns
from uav_rl_ros.nodes.recorder_node import TrackingRecorder
from uav_rl_ros.nodes.sim_core import BLOCK, SimCore, block_seed
from uav_rl_ros.scenarios import config_dir, scenario_from_dict

SHADOWED = {"shadowing": {"model": "correlated", "std_db": 4, "decorrelation_m": 20}}
NOISY = {"los": {"model": "realised", "environment": "dense_urban"}, "fading": "rayleigh",
         "fading_samples": 4, "rss_noise_std_db": 1.0}
SEED, EPISODES = 3, 2
# Toward the users' region, then along it: the path crosses the shadowing field.
MOVES = [(2.0, 0.45)] * 25 + [(1.5, 1.6)] * 15


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("UAV_RL_CACHE", str(tmp_path / "cache"))


def _scenario(channel: dict, start=None):
    data = yaml.safe_load((config_dir() / "scenario_heterogeneous.yaml").read_text())
    data.update(horizon=20, channel=channel)
    data["users"]["count"] = 4
    if start is not None:
        data["start"] = start
    return scenario_from_dict(data)


def _record(path, scn, seed=SEED, episodes=EPISODES, strip=(), edit=None, count=EPISODES):
    """SimCore flying MOVES, recorded by recorder_node's TrackingRecorder: the first
    ``count`` episodes of ``SimCore(scn, seed, episodes)``; returns J and the readings.

    ``strip``: truth keys left out (an older sim_node); ``edit``: changes the truth dict.
    """
    topics = {"/uav/rss": ("std_msgs/msg/Float64MultiArray", "reliable"),
              "/uav/reward": ("std_msgs/msg/Float64", "reliable"),
              "/uav/pose": ("geometry_msgs/msg/PointStamped", "reliable"),
              "/uav/cmd_move": ("geometry_msgs/msg/Twist", "reliable"),
              "/uav/episode": ("std_msgs/msg/String", "latched")}
    rec = TrackingRecorder(path, topics, flush_interval_s=None)
    core = SimCore(scn, seed, episodes)
    rewards = []

    def put(events):
        for e in events:
            if e.kind == "episode":
                rec.message("/uav/episode", cdr.encode_string(json.dumps(e.payload)))
            elif e.kind == "truth":
                truth = json.loads(e.payload)
                for key in strip:
                    truth.pop(key, None)
                if edit is not None:
                    edit(truth)
                rec.truth(cdr.encode_string(json.dumps(truth)))
            elif e.kind == "slot":
                s = e.payload
                rec.message("/uav/reward", cdr.encode_float64(s.reward))
                rec.message("/uav/pose", cdr.encode_point_stamped(*s.position, 30.0))
                rec.message("/uav/rss", cdr.encode_rss(s.episode, s.slot, np.array(s.rss_dbw)))
                if s.slot:
                    rewards.append(s.reward)

    put(core.begin_episode())
    while core.completed < count:
        z, th = MOVES[core.slot % len(MOVES)]
        last = core.slot == scn.horizon - 1 and core.completed + 1 == count
        rec.message("/uav/cmd_move", cdr.encode_twist(z, th))
        put(core.step(z, th, next_episode=not last))
    rec.close()
    return np.array(core.returns), np.array(rewards).reshape(core.completed, -1)


def _replay(run_cli, path, *args):
    r = run_cli("replay", path, "--json", *args)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _path_loss_sca(scn, users, i):
    plain = replace(scn, channel=replace(scn.channel, shadowing_std_db=0.0, los_model="none"))
    return optimal_episode(plain, users.tracks[i], users.powers[i], start=users.start_points(scn)[i])[0]


@pytest.mark.parametrize("channel, start", [(SHADOWED, None), ({**SHADOWED, **NOISY}, "uniform")],
                         ids=["correlated", "correlated+realised-los+fading"])
def test_replay_scores_on_the_channel_eval_scores_on(run_cli, tmp_path, channel, start):
    scn = _scenario(channel, start)
    path = tmp_path / "run.mcap"
    returns, rewards = _record(path, scn)
    users = eval_users(scn, EPISODES, SEED)
    eval_opt, _ = optimal_returns(scn, users)
    out = _replay(run_cli, path)
    assert out["notes"] == [] and out["complete_episodes"] == EPISODES
    for i, row in enumerate(out["per_episode"]):
        assert row["yardstick"] == "true_channel"
        assert row["optimal_return"] == pytest.approx(eval_opt[i], abs=1e-6)
        # ... which is not the SCA optimum on path loss: the channel counts.
        assert abs(row["optimal_return"] - _path_loss_sca(scn, users, i)) > 1e-3
        # J is the sim's large-scale J (not the sum of noisy readings), and the recorded
        # path flown through the rebuilt channel earns it.
        assert row["return"] == pytest.approx(returns[i], rel=1e-12)
        assert row["flown_return"] == pytest.approx(returns[i], rel=1e-9)
        assert row["ratio"] == pytest.approx(returns[i] / eval_opt[i], rel=1e-6)
        if not scn.channel.is_deterministic:
            assert abs(rewards[i].sum() - returns[i]) > 1e-6


def test_ros2_bag_record_form_without_pose_is_scored_the_same(run_cli, tmp_path):
    scn = _scenario(SHADOWED)
    # Too long (z > V) and into the area's edge first: the sim clips both.
    moves = ([(5.0, 3.5)] * 8 + MOVES)[:20] * EPISODES
    path = write_tracking_bag(tmp_path / "ros2.mcap", scn, SEED, EPISODES, moves, truth_topic=True)
    eval_opt, _ = optimal_returns(scn, eval_users(scn, EPISODES, SEED))
    out = _replay(run_cli, path)
    assert [r["optimal_return"] for r in out["per_episode"]] == pytest.approx(eval_opt, abs=1e-6)
    for row in out["per_episode"]:
        # Dead reckoning of the moves, flown as the sim flies them, is the flown path.
        assert row["flown_return"] == pytest.approx(row["return"], rel=1e-9)


def test_endless_run_names_its_block(run_cli, tmp_path):
    scn = _scenario(SHADOWED)
    truths = [json.loads(e.payload) for e in SimCore(scn, SEED, 0).begin_episode() if e.kind == "truth"]
    assert truths[0]["draw"] == {"seed": block_seed(SEED, 0), "episodes": BLOCK, "index": 0}
    path = tmp_path / "endless.mcap"
    returns, _ = _record(path, scn, episodes=0, count=2)
    block = eval_users(scn, BLOCK, block_seed(SEED, 0)).select(slice(0, 2))
    eval_opt, _ = optimal_returns(scn, block)
    out = _replay(run_cli, path)
    assert [r["optimal_return"] for r in out["per_episode"]] == pytest.approx(eval_opt, abs=1e-6)
    assert [r["return"] for r in out["per_episode"]] == pytest.approx(returns, rel=1e-12)


def test_old_truth_without_the_seed_replays_on_path_loss_with_a_note(run_cli, tmp_path):
    scn = _scenario(SHADOWED)
    path = tmp_path / "old.mcap"
    returns, _ = _record(path, scn, strip=("draw",))
    users = eval_users(scn, EPISODES, SEED)
    out = _replay(run_cli, path)
    (note,) = out["notes"]
    assert "SCA optimum on path loss only" in note and "lacks the seed" in note
    for i, row in enumerate(out["per_episode"]):
        assert row["yardstick"] == "no seed" and row["flown_return"] is None
        assert row["optimal_return"] == pytest.approx(_path_loss_sca(scn, users, i), rel=1e-9)
        assert row["return"] == pytest.approx(returns[i], rel=1e-12)
    text = run_cli("replay", path)
    assert text.returncode == 0, text.stderr
    assert text.stdout.count("lacks the seed") == 1 and text.stdout.splitlines()[-1].startswith("note:")


def test_a_seed_that_does_not_give_the_recorded_users_is_not_trusted(run_cli, tmp_path):
    scn = _scenario(SHADOWED)
    path = tmp_path / "bad.mcap"

    def wrong_seed(truth):
        truth["draw"]["seed"] += 1

    _record(path, scn, edit=wrong_seed)
    out = _replay(run_cli, path)
    (note,) = out["notes"]
    assert "does not reproduce the recorded users" in note
    assert {r["yardstick"] for r in out["per_episode"]} == {"bad seed"}


def test_paper_channel_replay_is_unchanged(run_cli, tmp_path):
    scn = _scenario({})
    path = tmp_path / "paper.mcap"
    returns, rewards = _record(path, scn)
    users = eval_users(scn, EPISODES, SEED)
    truth = json.loads(SimCore(scn, SEED, EPISODES).begin_episode()[1].payload)
    assert "draw" not in truth      # nothing drawn per episode: the truth is as it was
    out = _replay(run_cli, path)
    assert out["notes"] == []
    for i, row in enumerate(out["per_episode"]):
        assert row["yardstick"] == "sca"
        assert row["optimal_return"] == pytest.approx(
            optimal_episode(scn, users.tracks[i], users.powers[i])[0], rel=1e-9)
        assert row["return"] == pytest.approx(rewards[i].sum(), rel=1e-12)
        assert row["flown_return"] == pytest.approx(returns[i], rel=1e-9)


def test_simulated_logs_name_the_draw_as_sim_node_does(run_cli, tmp_path):
    # `uav-rl logs` / simulate_to_bag writes the truth itself: a shadowed run from it is
    # scored on its own channel too, not on path loss with a note.
    from uav_rl_ros.baselines import make_baseline
    from uav_rl_ros.learner.logs import simulate_to_bag

    scn = _scenario(SHADOWED)
    path = tmp_path / "sim.mcap"
    simulate_to_bag(path, scn, EPISODES, make_baseline("es_filtered", scn), seed=SEED)
    eval_opt, _ = optimal_returns(scn, eval_users(scn, EPISODES, SEED))
    out = _replay(run_cli, path)
    assert out["notes"] == []
    for i, row in enumerate(out["per_episode"]):
        assert row["yardstick"] == "true_channel"
        assert row["optimal_return"] == pytest.approx(eval_opt[i], abs=1e-6)
        assert row["flown_return"] == pytest.approx(row["return"], rel=1e-9)
