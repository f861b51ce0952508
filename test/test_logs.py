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

"""Training from logs: transitions rebuilt from a recorded run are the learner's own."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from uav_rl_ros.bag import BagWriter, cdr, read_tracking_run
from uav_rl_ros.baselines import make_baseline
from uav_rl_ros.evaluate import eval_users
from uav_rl_ros.features import DifferenceWindow
from uav_rl_ros.learner import networks
from uav_rl_ros.learner.agent import build_state
from uav_rl_ros.learner.config import ConfigError, TrainConfig
from uav_rl_ros.learner.dpg import learning_reward
from uav_rl_ros.learner.logs import (
    LogsError, fill_buffer_from_logs, log_files, move_to_action, simulate_to_bag)
from uav_rl_ros.learner.networks import to_move
from uav_rl_ros.learner.train import Trainer
from uav_rl_ros.scenarios import load_scenario
from uav_rl_ros.sim import BatchedSim

ROOT = Path(__file__).resolve().parents[1]
K, T, N = 5, 12, 6
SMALL = dict(num_users_range=[K, K], hidden=[8, 8], feature_dim=8, buffer_size=4000, num_envs=4,
             val_episodes=2)


def _config(name: str, **over) -> TrainConfig:
    return replace(TrainConfig.from_yaml(ROOT / "config" / f"train_{name}.yaml"), **SMALL, **over)


def _scenario():
    return replace(load_scenario("heterogeneous"), num_users=K, horizon=T)


def _actions(rng, action, n):
    """Normalised actions inside the range where to_move is one-to-one."""
    if action == "polar_sigmoid":
        return rng.uniform(0.05, 0.95, (n, 2))
    full = getattr(networks, "DISC_FULL", 1.0)
    r = rng.uniform(0.05, 0.9, n) * full
    a = rng.uniform(-np.pi, np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)


def _fly_and_record(cfg, path, seed=0):
    """Fly N episodes the way Trainer.run_batch does, writing what recorder_node records.

    Returns the transitions the live learner would store: (S, A, R, S2, D), slot-major.
    """
    scn = _scenario()
    V = scn.max_step
    users = eval_users(scn, N, seed)
    sim = BatchedSim(scn, N, seed=seed + 1, users=users)
    obs = sim.reset()
    reward0 = obs.reward.copy()
    win = DifferenceWindow(cfg.window)
    win.reset(obs.rss_dbw, obs.reward)

    def state():
        return build_state(win, cfg, T, V, scn.start, scn.area)

    s, frame = state()
    rng = np.random.default_rng(seed)
    live = []
    rss, moves, rewards, poses = [obs.rss_dbw], [], [], [sim.q.copy()]
    for t in range(T):
        u = _actions(rng, cfg.action, N)
        z, th = to_move(u, cfg.action, V)
        heading = th + frame
        prev_reward = obs.reward
        obs = sim.step(z, heading)
        win.push(obs.rss_dbw, obs.last_move, obs.reward)
        s2, frame = state()
        if not (cfg.random_warmup and t < cfg.window):
            live.append((s, u, learning_reward(cfg, obs.reward, prev_reward), s2, np.full(N, float(t == T - 1))))
        # policy_node sends the heading in [0, 2 pi).
        moves.append(np.stack([z, np.mod(heading, 2 * np.pi)], -1))
        rss.append(obs.rss_dbw)
        rewards.append(obs.reward)
        poses.append(sim.q.copy())
        s = s2
    rss, moves, rewards, poses = (np.stack(x, 1) for x in (rss, moves, rewards, poses))
    clock = 1_800_000_000_000_000_000
    with BagWriter(path, bag_dir=True, chunk_size=4096) as w:
        w.add_topic("/uav/episode", "std_msgs/msg/String", "latched")
        w.add_topic("/uav/reward", "std_msgs/msg/Float64")
        w.add_topic("/uav/pose", "geometry_msgs/msg/PointStamped")
        w.add_topic("/uav/rss", "std_msgs/msg/Float64MultiArray")
        w.add_topic("/uav/cmd_move", "geometry_msgs/msg/Twist")

        def put(topic, raw):
            nonlocal clock
            clock += 1_000_000
            w.write(topic, raw, clock)

        for i in range(N):
            head = {"episode": i, "slot": 0, "horizon": T, "num_users": K, "max_step": V}
            put("/uav/episode", cdr.encode_string(json.dumps({"event": "start", **head})))
            for t in range(T + 1):
                # sim_node publishes R_0 at q_0 too; it is the previous reward of slot 1.
                put("/uav/reward", cdr.encode_float64(rewards[i, t - 1] if t else reward0[i]))
                put("/uav/pose", cdr.encode_point_stamped(*poses[i, t], 30.0))
                put("/uav/rss", cdr.encode_rss(i, t, rss[i, t]))
                if t < T:
                    put("/uav/cmd_move", cdr.encode_twist(*moves[i, t]))
            end = {**head, "event": "end", "slot": T, "return": float(rewards[i].sum())}
            put("/uav/episode", cdr.encode_string(json.dumps(end)))
    return tuple(np.concatenate([x[j] for x in live]) for j in range(5))


def _buffer(trainer, n):
    b = trainer.buffer
    return b.state[:n], b.action[:n], b.reward[:n], b.next_state[:n], b.terminal[:n]


@pytest.mark.parametrize("name, over", [("default", {}), ("paper", {}),
                                        ("default", {"reward_transform": "log_diff"})])
def test_logged_transitions_equal_the_learners_own(tmp_path, name, over):
    cfg = _config(name, **over)
    log = tmp_path / "logs" / "run1"
    live = _fly_and_record(cfg, log)
    trainer = Trainer(cfg, tmp_path / "out", log=lambda m: None, show_progress=False)
    n = fill_buffer_from_logs(trainer, tmp_path / "logs")
    warm = cfg.window if cfg.random_warmup else 0
    assert n == len(live[2]) == N * (T - warm)
    got = _buffer(trainer, n)
    live = [np.asarray(x, np.float32) for x in live]

    def order(s, a, r, s2, d):   # a fixed order, not whichever order the loader batches in
        return np.lexsort(np.column_stack([s2, s, a, r]).T)

    if cfg.reward_transform == "log_diff" and not hasattr(read_tracking_run(log)[0], "reward0"):
        # A tracking reader that does not pass R_0 on: the log's first shaped reward of an
        # episode is 0, not log R_1 - log R_0; compare the others.
        first = np.zeros(len(live[2]), bool)
        first[:N] = True     # the live transitions are slot-major: slot 1 comes first
        live[2][first] = 0.0
    order_live, order_got = order(*live), order(*got)
    for what, a, b in zip(("state", "action", "reward", "next state", "terminal"), live, got):
        np.testing.assert_allclose(b[order_got], a[order_live], rtol=1e-5, atol=1e-5, err_msg=what)
    assert got[4].sum() == N   # one terminal transition per complete episode


def test_move_to_action_inverts_to_move():
    rng = np.random.default_rng(1)
    for action in ("disc", "disc_log", "polar_sigmoid"):
        u = _actions(rng, action, 200)
        frame = rng.uniform(-np.pi, np.pi, 200) if action != "polar_sigmoid" else np.zeros(200)
        z, th = to_move(u, action, 2.0)
        back = move_to_action(z, np.mod(th + frame, 2 * np.pi), frame, action, 2.0)
        np.testing.assert_allclose(back, u, atol=1e-12)


def test_damaged_foreign_and_partial_logs(tmp_path):
    cfg = _config("default")
    logs = tmp_path / "logs"
    logs.mkdir()
    scn = _scenario()
    simulate_to_bag(logs / "good.mcap", scn, 3, make_baseline("es", scn), seed=2)
    simulate_to_bag(tmp_path / "long.mcap", scn, 6, make_baseline("random", scn, seed=1), seed=3,
                    chunk_size=2048, truth=False)
    data = (tmp_path / "long.mcap").read_bytes()
    (logs / "sub").mkdir()
    (logs / "sub" / "cut.mcap").write_bytes(data[:len(data) * 2 // 3])
    with BagWriter(logs / "chatter.mcap") as w:
        w.add_topic("/chatter", "std_msgs/msg/String")
        w.write("/chatter", cdr.encode_string("hello"), 1)
    (logs / "broken.mcap").write_text("not a bag")
    (logs / "notes.txt").write_text("ignored: not .mcap")
    assert [p.name for p in log_files(logs)] == ["broken.mcap", "chatter.mcap", "good.mcap", "cut.mcap"]

    cut = read_tracking_run(logs / "sub" / "cut.mcap")
    assert not cut[-1].complete and all(e.complete for e in cut[:-1])
    messages = []
    trainer = Trainer(cfg, tmp_path / "out", log=messages.append, show_progress=False)
    n = fill_buffer_from_logs(trainer, logs)
    assert n == 3 * T + sum(len(e.slot) - 1 for e in cut)
    assert trainer.buffer.terminal[:n].sum() == 3 + len(cut) - 1
    assert any("broken.mcap" in m and "not an MCAP file" in m for m in messages)
    assert any("2 file(s)" in m for m in messages)
    assert np.isfinite(trainer.buffer.state[:n]).all() and np.isfinite(trainer.buffer.next_state[:n]).all()


def test_missing_logs_path_is_a_config_error(tmp_path):
    with pytest.raises(LogsError, match="no such file") as info:
        log_files(tmp_path / "nowhere")
    assert isinstance(info.value, ConfigError)


def test_logs_with_nothing_to_learn_from_are_refused_naming_why(tmp_path):
    """Found on the real Jazzy: trainer_node logs_dir:= of a sqlite3 bag (or of /etc) said
    "replay buffer: 0 transitions" at INFO and trained on."""
    trainer = Trainer(_config("default"), tmp_path / "run", log=lambda *_: None,
                      show_progress=False)
    sq = tmp_path / "sq"
    sq.mkdir()
    (sq / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: "
                                      "sqlite3\n  relative_file_paths: [x_0.db3]\n")
    with pytest.raises(LogsError, match=r"no \.mcap file under it \(storage 'sqlite3' is not"):
        fill_buffer_from_logs(trainer, sq)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(LogsError, match=r"no \.mcap file under it$"):
        fill_buffer_from_logs(trainer, empty)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    with BagWriter(foreign / "other.mcap") as w:
        w.add_topic("/chatter", "std_msgs/msg/String")
        w.write("/chatter", cdr.encode_string("hello"), 1)
    with pytest.raises(LogsError, match=r"no usable transition in its 1 \.mcap file\(s\) "
                                        r"\(1 not tracking runs"):
        fill_buffer_from_logs(trainer, foreign)


def test_train_from_logs_cli(tmp_path, run_cli):
    logs = tmp_path / "logs"
    logs.mkdir()
    scn = load_scenario("heterogeneous")
    simulate_to_bag(logs / "es.mcap", scn, 4, make_baseline("es", scn), seed=4)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(json.dumps({"episodes": 16, "num_envs": 16, "learning_starts": 200, "batch_size": 32,
                               "hidden": [16, 16], "val_episodes": 2, "val_every_s": 1e9,
                               "updates_per_step": 0.25, "buffer_size": 5000}))
    r = run_cli("train", "--config", cfg, "--out", tmp_path / "run", "--from-logs", logs)
    assert r.returncode == 0, r.stderr
    assert f"replay buffer: {4 * scn.horizon} transitions from {logs}" in r.stderr
    assert (tmp_path / "run" / "policy.safetensors").is_file()
    r = run_cli("train", "--config", cfg, "--out", tmp_path / "run2", "--from-logs", tmp_path / "nope")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "nope" in r.stderr


def test_a_recorded_rss_beyond_any_receiver_ends_the_clean_prefix():
    from types import SimpleNamespace
    from uav_rl_ros.learner.logs import episode_arrays
    rss = np.full((6, 3), -90.0)
    rss[4, 1] = 1e308                      # finite, but no reading: the prefix stops before it
    ep = SimpleNamespace(rss_db=rss, moves=np.ones((5, 2)), reward=np.ones(5) * 0.1,
                         slot=np.arange(6), start_event=None)
    got = episode_arrays(ep)
    assert got[0].shape == (4, 3) and got[1].shape == (3, 2)
    rss[4, 1] = np.nan
    assert episode_arrays(ep)[0].shape == (4, 3)


def test_a_recorded_negative_reward_ends_the_clean_prefix():
    """No sum rate is negative; stored under log_diff it would be a -270 reward."""
    from types import SimpleNamespace
    from uav_rl_ros.learner.logs import episode_arrays
    reward = np.ones(5) * 0.1
    reward[3] = -5.0                        # the reward of slot 4's transition
    ep = SimpleNamespace(rss_db=np.full((6, 3), -90.0), moves=np.ones((5, 2)), reward=reward,
                         slot=np.arange(6), start_event=None)
    got = episode_arrays(ep)
    assert got[0].shape == (4, 3) and got[2].tolist() == [0.1, 0.1, 0.1]
    reward[3] = 0.0                         # zero is a rate (nothing heard above the noise)
    assert episode_arrays(ep)[0].shape == (6, 3)
