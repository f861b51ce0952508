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

"""The DPG learner: buffer, targets, action scaling, checkpoints, determinism, CLI smoke run."""
import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from uav_rl_ros.features import DifferenceWindow, state_dim
from uav_rl_ros.learner.buffer import ReplayBuffer
from uav_rl_ros.learner.checkpoint import (CheckpointError, read_checkpoint, save_checkpoint)
from uav_rl_ros.learner.config import ConfigError, TrainConfig
from uav_rl_ros.learner.dpg import DPGAgent
from uav_rl_ros.learner.agent import DpgPolicy, load_agent, load_dpg_policy
from uav_rl_ros.learner.networks import to_move
from uav_rl_ros.learner.train import Trainer
from uav_rl_ros.scenarios import load_scenario

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(episodes=64, num_envs=16, learning_starts=200, batch_size=32, hidden=[16, 16],
            val_episodes=4, val_every_s=1e9, updates_per_step=1.0, buffer_size=5000)


def test_buffer_ring_overwrites_oldest_and_samples_shapes():
    buf = ReplayBuffer(5, 3, seed=0)
    for i in range(3):
        buf.add(np.full((2, 3), i), np.zeros((2, 2)), np.full(2, i), np.zeros((2, 3)), np.zeros(2))
    assert len(buf) == 5 and buf.pos == 1
    # Slot 0 was overwritten by the third add; the first add's second row survives at 1? no: 0,1 -> 2,0
    assert sorted(buf.reward.tolist()) == [0.0, 1.0, 1.0, 2.0, 2.0]
    b = buf.sample(7)
    assert b.state.shape == (7, 3) and b.action.shape == (7, 2) and b.reward.shape == (7,)
    assert b.state.dtype == torch.float32


def test_hard_target_update_copies_and_soft_moves_by_tau():
    cfg = TrainConfig(hidden=[8], target_update="hard")
    a = DPGAgent(cfg, 10)
    with torch.no_grad():
        for p in a.actor.parameters():
            p.add_(1.0)
    a.soft_update(0.25)
    p, pt = next(a.actor.parameters()), next(a.actor_targ.parameters())
    assert not torch.allclose(p, pt)
    a.hard_update()
    for net, targ in ((a.actor, a.actor_targ), (a.critics, a.critics_targ), (a.feature, a.feature_targ)):
        for p, pt in zip(net.parameters(), targ.parameters()):
            assert torch.equal(p, pt)


def test_soft_update_is_polyak():
    a = DPGAgent(TrainConfig(hidden=[8]), 10)
    before = [p.clone() for p in a.actor_targ.parameters()]
    with torch.no_grad():
        for p in a.actor.parameters():
            p.fill_(1.0)
    a.soft_update(0.1)
    for b, pt in zip(before, a.actor_targ.parameters()):
        assert torch.allclose(pt, 0.9 * b + 0.1)


@pytest.mark.parametrize("penalty", [0.0, 1.0])
def test_disc_penalty_brings_a_saturated_actor_back_to_the_full_step_edge(penalty):
    """Beyond |u| = DISC_FULL every output is the same full step, so a flat critic leaves the
    actor there for ever; the penalty pulls it back to the edge, where slowing down is learnable."""
    torch.manual_seed(0)
    cfg = TrainConfig(hidden=[8], actor_init="random", critic_warmup=0, policy_delay=1, target_noise=0.0,
                      disc_penalty=penalty, actor_lr=1e-2)
    a = DPGAgent(cfg, 6)
    with torch.no_grad():
        a.actor.net[-2].weight.zero_()
        a.actor.net[-2].bias.fill_(math.atanh(0.99))            # |u| = 1.4: deep in the corner
        for p in a.critics.parameters():
            p.zero_()                                           # Q = 0 everywhere: no pull either way
    n = 32
    batch = (torch.randn(n, 6), torch.zeros(n, 2), torch.zeros(n), torch.randn(n, 6), torch.zeros(n))
    for _ in range(300):
        a.update(batch)
    with torch.no_grad():
        r = a.actor(a.feature(batch[0])).norm(dim=-1)
    if penalty:
        assert float(r.max()) < 0.85
    else:
        assert float(r.min()) > 1.39


def test_action_scaling_paper_and_disc():
    u = np.array([[0.5, 0.25], [1.0, 1.0], [0.0, 0.0]])
    z, th = to_move(u, "polar_sigmoid", 2.0)
    assert np.allclose(z, [1.0, 2.0, 0.0]) and np.allclose(th, [math.pi / 2, 2 * math.pi, 0.0])
    z, th = to_move(np.array([[1.0, 1.0], [0.0, -0.5], [0.3, 0.4]]), "disc", 2.0)
    assert np.allclose(z, [2.0, 1.25, 1.25])           # |u| >= 0.8 is a full step V
    assert np.allclose(th, [math.pi / 4, -math.pi / 2, math.atan2(0.4, 0.3)])
    zt, _ = to_move(torch.tensor([[3.0, 4.0]]), "disc", 2.0)
    assert float(zt) == pytest.approx(2.0)
    # 'disc_log': full step at |u| >= 0.8 as 'disc'; below it each 0.2 of |u| is a factor e.
    u = np.array([[0.8, 0.0], [0.0, 0.6], [0.4, 0.0], [0.0, 0.0], [1.0, 1.0]])
    z, th = to_move(u, "disc_log", 2.0)
    assert np.allclose(z, 2.0 * np.exp([0.0, -1.0, -2.0, -4.0, 0.0]))
    assert np.allclose(th, [0.0, math.pi / 2, 0.0, 0.0, math.pi / 4])
    zt, _ = to_move(torch.tensor(u), "disc_log", 2.0)
    assert np.allclose(zt.numpy(), z)


def test_difference_window_zero_padded_and_ordered():
    w = DifferenceWindow(3)
    w.reset(np.array([[-60.0, -61.0]]))
    assert np.all(w.paper_state("db") == 0)
    w.push(np.array([[-59.0, -61.5]]), np.array([[2.0, 0.0]]))
    w.push(np.array([[-58.5, -61.0]]), np.array([[0.0, 2.0]]))
    s = w.paper_state("db").reshape(3, 2)
    assert np.allclose(s, [[0.5, 0.5], [1.0, -0.5], [0.0, 0.0]])   # newest first, zero padding last
    st, phi = w.pooled_state(75, 2.0)
    assert st.shape == (1, state_dim("pooled", 3, 2)) and np.all(np.isfinite(st))
    # Order of users does not change the pooled state (it is a set function).
    w2 = DifferenceWindow(3)
    w2.reset(np.array([[-61.0, -60.0]]))
    w2.push(np.array([[-61.5, -59.0]]), np.array([[2.0, 0.0]]))
    w2.push(np.array([[-61.0, -58.5]]), np.array([[0.0, 2.0]]))
    assert np.allclose(w2.pooled_state(75, 2.0)[0], st)


def _unrotate(v, st):
    """World-frame vector from a pooled state's frame-rotated one (cos, sin of the frame at 4L+6)."""
    c, s = st[0, 4 * 3 + 6], st[0, 4 * 3 + 7]
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def test_pooled_best_remembers_the_peak_and_forgets_it_when_users_jump():
    w = DifferenceWindow(3)
    w.reset(np.array([[-60.0, -61.0]]))
    # Climb for two slots (+1 dB, +1 dB), then overshoot (-0.5 dB): the peak was at (4, 0).
    for d_db in (1.0, 1.0, -0.5):
        w.push(w.rss + d_db, np.array([[2.0, 0.0]]))
    st, _ = w.state("pooled_best", 75, 2.0)
    assert st.shape == (1, state_dim("pooled_best", 3, 2)) == (1, 4 * 3 + 11)
    assert np.allclose(st[0, :-3], w.pooled_state(75, 2.0)[0][0])        # 'pooled' plus three
    assert st[0, -3] == pytest.approx(-0.5 * 4.0)                          # the gap, in DB_SCALE units
    assert np.allclose(_unrotate(st[0, -2:], st), [-1.0, 0.0])            # one V back along -x
    # A change no move can cause (the users jumped): the peak heard before is meaningless.
    w.push(w.rss - 10.0, np.array([[2.0, 0.0]]))
    st, _ = w.state("pooled_best", 75, 2.0)
    assert st[0, -3] == 0.0 and np.allclose(st[0, -2:], 0.0)
    # Far from the peak, the gap and the way back are clipped so inputs stay O(1).
    for _ in range(8):
        w.push(w.rss - 1.0, np.array([[0.0, 2.0]]))
    st, _ = w.state("pooled_best", 75, 2.0)
    assert st[0, -3] == pytest.approx(-3.0 * 4.0) and np.abs(st[0, -2:]).max() == pytest.approx(5.0)


def test_config_rejects_bad_values_with_field_name(tmp_path):
    with pytest.raises(ConfigError, match="'gamma'"):
        TrainConfig(gamma=1.5).validate()
    with pytest.raises(ConfigError, match="'batch_size'"):
        TrainConfig(batch_size=0).validate()
    with pytest.raises(ConfigError, match="'episodes'"):   # as --episodes 0 is refused
        TrainConfig(episodes=0).validate()
    # Found by a user: buffer_size 10 with batch_size 64 trained on.
    with pytest.raises(ConfigError, match=r"'buffer_size': must be at least batch_size \(64\)"):
        TrainConfig(buffer_size=10, batch_size=64).validate()
    # Found by a researcher: the message named actor_base's value, not the state that broke it.
    with pytest.raises(ConfigError, match="not state 'pooled' and action 'disc'"):
        TrainConfig(actor_base="es", state="pooled", action="disc").validate()
    p = tmp_path / "c.yaml"
    p.write_text("nonsense_key: 1\n")
    with pytest.raises(ConfigError, match="nonsense_key"):
        TrainConfig.from_yaml(p)
    for f in ("train_default.yaml", "train_paper.yaml", "train_two_stage.yaml"):
        TrainConfig.from_yaml(ROOT / "config" / f)
    for v in ([], "", ["heterogeneous", 3]):
        with pytest.raises(ConfigError, match="'val_scenario'"):
            TrainConfig(val_scenario=v).validate()


def test_validation_over_several_scenarios(tmp_path):
    """The ratio of a list is the mean of the scenarios' means, the p05 their lowest."""
    base = dict(hidden=[8, 8], val_episodes=3, num_envs=2)
    names = ["heterogeneous", "spread"]
    torch.manual_seed(0)
    both = Trainer(TrainConfig(val_scenario=names, **base), tmp_path / "b", show_progress=False)
    alone = []
    for n in names:
        one = Trainer(TrainConfig(val_scenario=n, **base), tmp_path / n, show_progress=False)
        one.agent.load_state_dict(both.agent.state_dict())
        alone.append(one.validate())
    mean, p05 = both.validate()
    assert mean == pytest.approx(np.mean([m for m, _ in alone]))
    assert p05 == pytest.approx(min(p for _, p in alone))
    assert alone[0][0] != pytest.approx(alone[1][0])
    assert both.val_score == pytest.approx(mean)
    # margin_es: the worst paired margin over the es baseline on the same users, plus its
    # standard error (a tie within one s.e. is a tie), decides.
    from uav_rl_ros.baselines import make_baseline
    from uav_rl_ros.evaluate import eval_users, optimal_returns, rollout
    from uav_rl_ros.learner.train import VAL_SEED

    margin = Trainer(TrainConfig(val_scenario=names, val_select="margin_es", **base), tmp_path / "m",
                     show_progress=False)
    margin.agent.load_state_dict(both.agent.state_dict())
    assert margin.validate() == pytest.approx((mean, p05))
    want = []
    for n, (m, _) in zip(names, alone):
        scn = load_scenario(n)
        users = eval_users(scn, 3, VAL_SEED)
        opt = optimal_returns(scn, users)[0]
        es = rollout(make_baseline("es", scn), scn, users, VAL_SEED).returns / opt
        pol = DpgPolicy(margin.agent, scn.horizon, scn.max_step, start=scn.start, area=scn.area)
        d = rollout(pol, scn, users, VAL_SEED).returns / opt - es
        assert d.mean() == pytest.approx(m - es.mean())
        want.append(d.mean() + d.std(ddof=1) / np.sqrt(d.size))
    assert margin.val_score == pytest.approx(min(want))


def test_the_initial_policy_is_kept_until_a_learned_one_scores_higher(tmp_path, monkeypatch):
    """policy.safetensors is the best policy validated, the initialisation included: a run
    whose first updates took validation from 0.99 to 0.20 shipped the 0.20 one."""
    cfg = TrainConfig(hidden=[8], val_episodes=2, num_envs=2, critic_warmup=10)
    t = Trainer(cfg, tmp_path, show_progress=False)
    scores = iter([0.99, 0.20, 0.50, 0.995])

    def validate():
        t.val_score = next(scores)
        return t.val_score, t.val_score

    monkeypatch.setattr(t, "validate", validate)
    for updates in (0, 100, 200, 300):
        t.agent.updates = updates
        t.checkpoint(0.0)
        kept = json.loads(read_checkpoint(tmp_path / "policy.safetensors")[1]["progress"])
        assert kept["updates"] == (0 if updates < 300 else 300), updates
    assert t.best_at == {"episodes": 0, "updates": 300} and t.best_val == 0.995


def test_the_untrained_start_is_scored_before_the_first_batch_updates_it(tmp_path, monkeypatch):
    """A walkthrough's config (learning_starts below one batch) updated the actor within the
    first batch, so the start was never validated and a worse learned policy was kept."""
    cfg = TrainConfig(**dict(TINY, episodes=32, val_every_episodes=16, val_every_s=0.0))
    t = Trainer(cfg, tmp_path, log=lambda m: None, show_progress=False)
    seen = []

    def validate():
        seen.append(t.agent.updates)
        t.val_score = 0.9 if t.agent.updates == 0 else 0.5     # learning only made it worse
        return t.val_score, t.val_score

    monkeypatch.setattr(t, "validate", validate)
    t.train()
    assert seen[0] == 0 and max(seen) > 0
    kept = json.loads(read_checkpoint(tmp_path / "policy.safetensors")[1]["progress"])
    assert kept["updates"] == 0 and t.best_at == {"episodes": 0, "updates": 0}
    assert t.best_val == 0.9


def _agent():
    torch.manual_seed(0)
    return DPGAgent(TrainConfig(hidden=[8, 8]), state_dim("pooled", 4, 15))


def test_checkpoint_round_trip(tmp_path):
    a = _agent()
    save_checkpoint(tmp_path / "c.safetensors", a, {"episodes": 7}, full=True)
    b, progress = load_agent(tmp_path / "c.safetensors")
    assert progress["episodes"] == 7
    for (k, v), (k2, v2) in zip(a.actor.state_dict().items(), b.actor.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    s = np.random.default_rng(0).normal(size=(3, a.state_dim))
    assert np.array_equal(a.act(s), b.act(s))
    # The file is safetensors, not a pickle.
    assert not (tmp_path / "c.safetensors").read_bytes().startswith(b"\x80")


@pytest.mark.parametrize("damage", ["truncated", "zero", "garbage", "foreign", "version", "shape", "nan", "pickle"])
def test_bad_checkpoints_are_one_line_errors(tmp_path, damage):
    from safetensors.torch import save_file
    good = tmp_path / "good.safetensors"
    save_checkpoint(good, _agent(), {}, full=False)
    bad = tmp_path / "bad.safetensors"
    data = good.read_bytes()
    if damage == "truncated":
        bad.write_bytes(data[: len(data) // 2])
    elif damage == "zero":
        bad.write_bytes(b"")
    elif damage == "garbage":
        bad.write_bytes(os.urandom(4096))
    elif damage == "foreign":
        save_file({"w": torch.zeros(3)}, str(bad), metadata={"format": "something.else"})
    elif damage == "pickle":
        torch.save({"w": torch.zeros(3)}, bad)
    else:
        tensors, meta = read_checkpoint(good)
        if damage == "version":
            meta["format_version"] = "99"
        elif damage == "shape":
            k = next(k for k in tensors if k.startswith("agent.actor."))
            tensors[k] = torch.zeros(1, 1)
        elif damage == "nan":
            k = next(k for k in tensors if k.startswith("agent.actor."))
            tensors[k] = torch.full_like(tensors[k], float("nan"))
        save_file(tensors, str(bad), metadata=meta)
    with pytest.raises(CheckpointError) as e:
        load_agent(bad)
    assert "\n" not in str(e.value) and str(bad) in str(e.value)


def test_mismatched_checkpoint_for_scenario(tmp_path):
    cfg = TrainConfig(state="paper", window=3, hidden=[8], action="polar_sigmoid", actor_init="random")
    a = DPGAgent(cfg, state_dim("paper", 3, 15))
    save_checkpoint(tmp_path / "p.safetensors", a, {}, full=False)
    scn = replace(load_scenario("heterogeneous"), num_users=5)
    with pytest.raises(CheckpointError, match="state size"):
        load_dpg_policy(str(tmp_path / "p.safetensors"), scn)


def _params_after(cfg, out):
    t = Trainer(cfg, out, log=lambda m: None, show_progress=False)
    while t.agent.updates < 150:
        t.run_batch()
    return [p.detach().clone() for p in t.agent.parameters()], t.agent.updates


@pytest.mark.parametrize("name", ["default", "paper"])
def test_same_seed_same_parameters(tmp_path, name):
    base = TrainConfig.from_yaml(ROOT / "config" / f"train_{name}.yaml")
    cfg = replace(base, **TINY, seed=3)
    p1, n1 = _params_after(cfg, tmp_path / "a")
    p2, n2 = _params_after(cfg, tmp_path / "b")
    assert n1 == n2 >= 150
    assert all(torch.equal(a, b) for a, b in zip(p1, p2))
    p3, _ = _params_after(replace(cfg, seed=4), tmp_path / "c")
    assert not all(torch.equal(a, b) for a, b in zip(p1, p3))


def test_train_cli_smoke_resume_and_eval(tmp_path):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(json.dumps({**TINY, "episodes": 32}))
    out = tmp_path / "run"
    env = {**os.environ, "UAV_RL_CACHE": str(tmp_path / "cache")}
    cmd = [sys.executable, "-m", "uav_rl_ros.cli", "train", "--config", str(cfg), "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (out / "policy.safetensors").is_file() and (out / "checkpoint.safetensors").is_file()
    rows = (out / "curve.csv").read_text().splitlines()
    assert rows[0].startswith("wall_s,episodes") and len(rows) >= 2
    # Re-running with a larger budget resumes instead of starting over.
    r = subprocess.run(cmd + ["--episodes", "64"], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "resumed from" in r.stderr and "s this run)" in r.stdout
    curve = json.loads((out / "curve.json").read_text())["curve"]
    assert curve[-1]["episodes"] == 64
    # the earlier rows come back whole and typed: counts stay integers in both files
    assert all(isinstance(row["episodes"], int) and isinstance(row["updates"], int) for row in curve)
    assert all(".0," not in line.split(",", 3)[1] + "," for line in
               (out / "curve.csv").read_text().splitlines()[1:])
    # Once more with the same budget: nothing is left to train, and it says so.
    r = subprocess.run(cmd + ["--episodes", "64"], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0 and "already complete" in r.stdout and "-0 s" not in r.stdout
    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "eval", "--policy", f"dpg:{out / 'policy.safetensors'}",
                        "--scenario", "heterogeneous", "--episodes", "2", "--seed", "1", "--json"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["policy"].startswith("dpg")


SEVEN = ("area: [[0, 100], [0, 100]]\nstart: [10, 10]\n"
         "users: {count: 7, region: [[60, 90], [30, 60]], powers: %s}\n")


@pytest.mark.parametrize("powers", ["[1, 0.5, 0.2, 1, 1, 0.1, 2]", "1.0"])
def test_a_users_own_scenario_trains_with_its_own_k(tmp_path, powers):
    """Left out, num_users_range keeps each scenario's K (a copied config once forced 15)."""
    scn = tmp_path / "seven.yaml"
    scn.write_text(SEVEN % powers)
    t = Trainer(TrainConfig(train_scenarios=[str(scn)], val_scenario=str(scn), **TINY),
                tmp_path / "a", show_progress=False)
    s, users = t._batch_scenario()
    assert s.num_users == 7 and users.powers.shape == (TINY["num_envs"], 7) and not t.notices
    if powers != "1.0":
        assert users.powers[0].tolist() == [1, 0.5, 0.2, 1, 1, 0.1, 2]


def test_a_range_that_excludes_a_fixed_k_is_refused_and_a_redrawn_k_is_announced(tmp_path):
    scn = tmp_path / "seven.yaml"
    scn.write_text(SEVEN % "[1, 0.5, 0.2, 1, 1, 0.1, 2]")
    cfg = TrainConfig(train_scenarios=[str(scn)], num_users_range=[15, 15], **TINY)
    with pytest.raises(ConfigError, match=r"'num_users_range'.*K = 7.*one power per user"):
        Trainer(cfg, tmp_path / "a", show_progress=False)
    # K inside the range: the listed powers are kept, K is not redrawn.
    t = Trainer(replace(cfg, num_users_range=[5, 9]), tmp_path / "b", show_progress=False)
    assert all(t._batch_scenario()[0].num_users == 7 for _ in range(4)) and not t.notices
    scn.write_text(SEVEN % "1.0")
    t = Trainer(cfg, tmp_path / "c", show_progress=False)
    assert t._batch_scenario()[0].num_users == 15
    assert len(t.notices) == 1 and "K = 7" in t.notices[0] and "[15, 15]" in t.notices[0]
    # From the command line: one line, exit 2.
    scn.write_text(SEVEN % "[1, 0.5, 0.2, 1, 1, 0.1, 2]")
    c = tmp_path / "c.yaml"
    c.write_text(json.dumps({**TINY, "train_scenarios": [str(scn)], "num_users_range": [15, 15]}))
    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "train", "--config", str(c), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "num_users_range" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_train_cli_bad_config_is_one_line(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("gamma: 7\n")
    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "train", "--config", str(cfg), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "gamma" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_batched_eval_equals_one_episode_at_a_time():
    """policy_node flies one episode at a time; eval batches them: J must not depend on that."""
    from uav_rl_ros.evaluate import eval_users, rollout
    from uav_rl_ros.scenarios import UserDraw
    scn = load_scenario("heterogeneous")
    users = eval_users(scn, 6, 1)
    batched = rollout(load_dpg_policy(None, scn), scn, users, 1).returns
    for i in range(6):
        one = UserDraw(users.tracks[i:i + 1], users.powers[i:i + 1])
        j = rollout(load_dpg_policy(None, scn), scn, one, 1).returns[0]
        assert j == pytest.approx(batched[i], rel=1e-6)


def test_a_kill_between_validations_loses_at_most_checkpoint_every_s(tmp_path, monkeypatch):
    """Between validations the resumable checkpoint is rewritten every checkpoint_every_s;
    what a kill -9 finds on disk is the last batch's, and a new run resumes from it."""
    from uav_rl_ros.learner.checkpoint import read_checkpoint

    cfg = replace(TrainConfig(), **{**TINY, "episodes": 64, "val_every_episodes": 1000,
                                    "checkpoint_every_s": 1e-9})
    t = Trainer(cfg, tmp_path, log=lambda m: None, show_progress=False)
    seen = []
    real = t.save_between

    def spy():
        real()
        progress = json.loads(read_checkpoint(tmp_path / "checkpoint.safetensors")[1]["progress"])
        seen.append((progress["episodes"], t.episodes, progress["best_val_score"]))

    monkeypatch.setattr(t, "save_between", spy)
    t.train()
    # validated after the first batch (16 episodes) and at the end only; every batch between
    # was saved as it finished
    assert [e for e, _, _ in seen] == [32, 48, 64] and all(e == now for e, now, _ in seen)
    assert math.isfinite(seen[0][2])
    again = Trainer(cfg, tmp_path, log=lambda m: None, show_progress=False)
    assert again.try_resume() and again.episodes == 64


def test_a_damaged_curve_does_not_stop_a_resume(tmp_path):
    cfg = replace(TrainConfig(), **TINY)
    t = Trainer(cfg, tmp_path, log=lambda m: None, show_progress=False)
    (tmp_path / "curve.csv").write_text("wall_s,episodes\n1.0,x\n")
    said = []
    t.log = said.append
    assert t._read_curve() == [] and "unreadable learning curve" in said[0]
    (tmp_path / "curve.json").write_text(json.dumps({"curve": [{"episodes": 1}]}))   # rows lack fields
    assert t._read_curve() == []


def test_a_random_warmup_policy_is_seeded_in_eval_and_validation(tmp_path):
    # The paper's config draws its first L moves at random: from the policy's own rng,
    # which eval seeds from --seed and validation from VAL_SEED.
    from uav_rl_ros.evaluate import eval_users, rollout
    from uav_rl_ros.policy_registry import make_policy
    cfg = TrainConfig(state="paper", window=3, hidden=[8], action="polar_sigmoid",
                      actor_init="random", random_warmup=True)
    a = DPGAgent(cfg, state_dim("paper", 3, 15))
    path = tmp_path / "p.safetensors"
    save_checkpoint(path, a, {}, full=False)
    scn = load_scenario("heterogeneous")
    users = eval_users(scn, 3, 5)
    runs = [rollout(make_policy(f"dpg:{path}", scn, seed), scn, users, 5).returns
            for seed in (5, 5, 6)]
    assert np.array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])
    base = TrainConfig.from_yaml(ROOT / "config" / "train_paper.yaml")
    t = Trainer(replace(base, **TINY), tmp_path / "v", log=lambda m: None,
                show_progress=False)
    assert t.validate() == t.validate()


def test_a_budget_that_is_not_a_multiple_of_num_envs_is_announced_as_flown(tmp_path):
    """--episodes 300 with num_envs 32 trained 320 episodes and said so only at the end."""
    cfg = TrainConfig(**{**TINY, "episodes": 20})
    t = Trainer(cfg, tmp_path / "a", show_progress=False)
    assert t.notices == ["episodes 20 is flown as 32: num_envs 16 episodes at a time"]
    assert t.train()["episodes"] == 32
    assert not Trainer(TrainConfig(**TINY), tmp_path / "b", show_progress=False).notices


def test_torch_threads_beyond_the_cores_are_capped_and_the_trainer_says_so(tmp_path):
    """A walkthrough's: torch_threads 64 on 2 cores made a 9 s run take 81 s."""
    from uav_rl_ros.learner.config import usable_threads
    from uav_rl_ros.learner.train import Trainer
    from uav_rl_ros.scenarios import config_dir
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert usable_threads(1) == 1
    assert usable_threads(1000) == cores
    cfg = TrainConfig.from_yaml(config_dir() / "train_paper.yaml")
    before = torch.get_num_threads()
    try:
        t = Trainer(replace(cfg, torch_threads=cores + 7, episodes=1), tmp_path / "run")
        assert torch.get_num_threads() == cores
    finally:
        torch.set_num_threads(before)
    assert any(f"torch_threads {cores + 7}" in m and f"{cores} threads" in m for m in t.notices)
