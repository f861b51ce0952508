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

"""The gymnasium environments: API conformance, autoreset, what the observation may contain,
the reward, termination at T and a short Stable-Baselines3 TD3 run on them."""
from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers.vector import RecordEpisodeStatistics

from uav_rl_ros import channel
from uav_rl_ros.env import ENV_ID, UavTrackingEnv, UavTrackingVectorEnv, to_sb3
from uav_rl_ros.features import DifferenceWindow
from uav_rl_ros.scenarios import load_scenario

L = 4
TIME_LEFT = 4 * L + 3          # index of 1 - t/T in the pooled state (features.pooled_state)

# Users off the diagonal y = x, so mirroring them about it moves every one of them.
USERS = [[60.0, 35.0], [72.0, 48.0], [55.0, 20.0], [80.0, 62.0], [40.0, 15.0]]


def explicit(users, powers=(1.0, 2.0, 0.5, 1.5, 1.0)) -> dict:
    return {"name": "explicit", "start": [10.0, 10.0], "horizon": 75, "max_step": 2.0, "altitude": 30.0,
            "users": {"positions": users, "powers": list(powers)}}


@pytest.mark.parametrize("state", ["pooled", "paper"])
def test_check_env_passes(state):
    env = UavTrackingEnv("heterogeneous", state=state)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Differences and positions have no natural bound; that is the only warning allowed.
        warnings.filterwarnings("ignore", message=r".*Box observation space (minimum|maximum) value is -?infinity")
        check_env(env, skip_render_check=True)


def test_single_env_terminates_at_horizon_and_never_truncates():
    env = UavTrackingEnv("anywhere", state="pooled", window=L)   # TIME_LEFT: pooled's layout
    obs, _ = env.reset(seed=3)
    assert obs[TIME_LEFT] == 1.0
    rng = np.random.default_rng(0)
    T = env.core.scenario.horizon
    for t in range(1, T + 1):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        assert truncated is False
        assert terminated is (t == T)
        assert np.isfinite(obs).all() and reward > 0
    assert obs[TIME_LEFT] == 0.0
    assert info["position"].shape == (2,)
    obs, _ = env.reset()
    assert obs[TIME_LEFT] == 1.0 and env.core.sim.t == 0


@pytest.mark.parametrize("state", ["pooled", "paper"])
def test_vector_env_steps_and_autoresets(state):
    n = 5
    env = UavTrackingVectorEnv(n, "anywhere", state=state, window=L, autoreset_mode="SameStep")
    obs, _ = env.reset(seed=7)
    assert obs.shape == (n,) + env.single_observation_space.shape
    assert env.observation_space.contains(obs)
    T = env.core.scenario.horizon
    rng = np.random.default_rng(1)
    first_users = env.core.sim.users.tracks.copy()
    for t in range(1, T + 1):
        obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, (n, 2)).astype(np.float32))
        assert obs.shape == (n,) + env.single_observation_space.shape and reward.shape == (n,)
        assert not trunc.any()
        assert term.all() == (t == T) and term.any() == (t == T)
    # Same-step autoreset: the final observation is in info (one per env, as SyncVectorEnv gives it),
    # the returned one starts a new episode.
    assert info["_final_obs"].all() and info["_final_info"].all()
    info["final_obs"] = np.stack(info["final_obs"])
    assert env.core.sim.t == 0
    assert not np.array_equal(env.core.sim.users.tracks, first_users)
    if state == "pooled":
        assert np.all(info["final_obs"][:, TIME_LEFT] == 0.0)
        assert np.all(obs[:, TIME_LEFT] == 1.0)
        assert np.all(obs[:, : 4 * L] == 0.0)      # nothing measured yet in the new episode
    else:
        assert np.all(obs == 0.0) and np.any(info["final_obs"] != 0.0)
    obs, reward, term, trunc, _ = env.step(np.zeros((n, 2), np.float32))
    assert env.core.sim.t == 1 and not term.any() and not trunc.any()


def fly_diagonal(scenario: dict, state: str):
    """Fly along y = x at full step (world heading 45 degrees, whatever the egocentric frame)."""
    env = UavTrackingVectorEnv(1, scenario, state=state, window=L, autoreset_mode="SameStep")
    obs, _ = env.reset(seed=0)
    seen, rewards = [obs.copy()], []
    for _ in range(env.core.scenario.horizon):
        a = np.pi / 4 - env.core.frame
        obs, reward, term, _, info = env.step(np.stack([np.cos(a), np.sin(a)], -1).astype(np.float32))
        seen.append(np.stack(info["final_obs"]) if term.all() else obs.copy())
        rewards.append(reward.copy())
    return np.stack(seen), np.stack(rewards)


@pytest.mark.parametrize("state", ["pooled", "paper"])
def test_observation_sees_rss_not_user_positions(state):
    # Mirroring the users about the UAV's path leaves every distance, so every RSS, unchanged:
    # an observation built from RSS alone cannot tell the two apart, one using positions could.
    mirrored = [[y, x] for x, y in USERS]
    obs_a, rew_a = fly_diagonal(explicit(USERS), state)
    obs_b, rew_b = fly_diagonal(explicit(mirrored), state)
    assert np.abs(obs_a).max() > 0.1                         # the observation does carry information
    np.testing.assert_allclose(obs_b, obs_a, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(rew_b, rew_a, rtol=1e-9)
    # ... while users that change the RSS do change it.
    shifted = [[x + 10.0, y] for x, y in USERS]
    obs_c, _ = fly_diagonal(explicit(shifted), state)
    assert np.abs(obs_c - obs_a).max() > 1e-3


@pytest.mark.parametrize("state", ["pooled", "pooled_best"])
def test_vector_observation_equals_features_of_measured_rss(state):
    n = 3
    env = UavTrackingVectorEnv(n, "anywhere", state=state, window=L)
    measured = []
    step, reset = env.core.sim.step, env.core.sim.reset

    def record(fn):
        def wrapped(*a, **kw):
            o = fn(*a, **kw)
            measured.append((o.rss_dbw.copy(), o.last_move.copy()))
            return o
        return wrapped

    env.core.sim.step, env.core.sim.reset = record(step), record(reset)
    obs, _ = env.reset(seed=11)
    win = DifferenceWindow(L)
    win.reset(measured[0][0])
    scn = env.core.scenario
    rng = np.random.default_rng(2)
    for _ in range(30):
        obs, *_ = env.step(rng.uniform(-1, 1, (n, 2)))
        rss, move = measured[-1]
        win.push(rss, move)
        expect, _ = win.state(state, scn.horizon, scn.max_step)
        np.testing.assert_array_equal(obs, expect.astype(np.float32))


def test_reward_is_channel_sum_rate():
    env = UavTrackingVectorEnv(4, "anywhere", window=L)
    env.reset(seed=5)
    sim, ch = env.core.sim, env.core.scenario.channel
    rng = np.random.default_rng(3)
    for _ in range(env.core.scenario.horizon - 1):
        _, reward, *_ = env.step(rng.uniform(-1, 1, (4, 2)))
        expect = channel.sum_rate(sim.q, sim.user_positions(), sim.users.powers, ch)
        np.testing.assert_allclose(reward, expect, rtol=1e-12)
    single = UavTrackingEnv("heterogeneous")
    single.reset(seed=1)
    _, r, *_ = single.step(np.array([0.5, 0.5], np.float32))
    s = single.core.sim
    assert r == pytest.approx(float(channel.sum_rate(s.q, s.user_positions(), s.users.powers, ch)[0]), rel=1e-12)


def test_sb3_td3_learns_on_env():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.logger import Logger
    import torch

    torch.set_num_threads(1)
    env = UavTrackingEnv("anywhere", window=L)
    model = sb3.TD3("MlpPolicy", env, learning_starts=100, batch_size=32, seed=0, device="cpu",
                    policy_kwargs={"net_arch": [32, 32]})
    model.set_logger(Logger(None, []))   # SB3's default logger leaves an SB3-<time> folder in /tmp
    model.learn(200)
    assert model.num_timesteps == 200
    buf = model.replay_buffer
    assert buf.size() == 200
    # The horizon reaches SB3 as a true termination (no bootstrap), not as a time-limit truncation.
    done_at = np.flatnonzero(buf.dones[:200, 0]) + 1
    assert done_at.tolist() == [75, 150]
    assert not buf.timeouts[:200].any()
    a, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert a.shape == (2,) and np.all(np.abs(a) <= 1.0)


def test_unknown_state_is_refused_by_name():
    with pytest.raises(ValueError, match="'pooled_worst'"):
        UavTrackingEnv("heterogeneous", state="pooled_worst")


# ---------------------------------------------------------------------------- gymnasium conformance

def test_make_and_make_vec_need_no_manual_import(tmp_path):
    """`module:id` as gymnasium documents it, in a fresh interpreter that never imported uav_rl_ros."""
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('uav_rl_ros.env:uav_rl_ros/Tracking-v0', scenario='homogeneous')\n"
        "vec = gym.make_vec('uav_rl_ros.env:uav_rl_ros/Tracking-v0', num_envs=16,\n"
        "                   vectorization_mode='vector_entry_point', scenario='homogeneous')\n"
        "print(type(env.unwrapped).__name__, type(vec).__name__, vec.num_envs, vec.reset(seed=1)[0].shape)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[:3] == ["UavTrackingEnv", "UavTrackingVectorEnv", "16"]


def _run(env, actions):
    out = [env.reset(seed=3)]
    for a in actions:
        out.append(env.step(a))
    return out


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_autoreset_is_what_sync_vector_env_does(mode):
    """Step for step against gymnasium's own SyncVectorEnv over the single env, across an episode end."""
    n, scn = 3, "homogeneous"
    ours = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", scenario=scn,
                        window=L, autoreset_mode=mode)
    sync = SyncVectorEnv([lambda: UavTrackingEnv(scn, window=L)] * n, autoreset_mode=mode)
    assert ours.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == mode
    assert ours.observation_space == sync.observation_space and ours.action_space == sync.action_space
    T = load_scenario(scn).horizon
    actions = np.random.default_rng(0).uniform(-1, 1, (T + 3, n, 2)).astype(np.float32)
    a, b = _run(ours, actions), _run(sync, actions)
    for t, (x, y) in enumerate(zip(a[1:], b[1:]), start=1):
        obs_x, rew_x, term_x, trunc_x, info_x = x
        obs_y, rew_y, term_y, trunc_y, info_y = y
        assert obs_x.shape == obs_y.shape and obs_x.dtype == obs_y.dtype
        assert rew_x.dtype == rew_y.dtype
        assert np.array_equal(term_x, term_y) and np.array_equal(trunc_x, trunc_y), t
        assert np.array_equal(rew_x == 0, rew_y == 0), t       # the NEXT_STEP reset step pays nothing
        assert sorted(info_x) == sorted(info_y), t
        if "final_info" in info_x:
            assert sorted(info_x["final_info"]) == sorted(info_y["final_info"])
            assert info_x["final_obs"].dtype == info_y["final_obs"].dtype == object
        assert np.array_equal(obs_x[:, TIME_LEFT], obs_y[:, TIME_LEFT]), t
    assert a[T][2].all() and (mode == AutoresetMode.SAME_STEP or not a[T + 1][2].any())


def test_gymnasium_episode_statistics_see_whole_episodes():
    """gymnasium's own RecordEpisodeStatistics relies on the autoreset mode: returns and lengths add up."""
    n = 4
    env = RecordEpisodeStatistics(UavTrackingVectorEnv(n, "homogeneous"))
    T = env.unwrapped.core.scenario.horizon
    env.reset(seed=5)
    total = np.zeros(n)
    for _ in range(T):
        _, reward, term, _, info = env.step(np.ones((n, 2), np.float32))
        total += reward
    assert term.all() and np.allclose(info["episode"]["r"], total) and np.all(info["episode"]["l"] == T)
    env.step(np.ones((n, 2), np.float32))
    assert env.unwrapped.core.sim.t == 0


def test_all_episodes_restart_together_or_not_at_all():
    env = UavTrackingVectorEnv(3, "homogeneous", autoreset_mode="Disabled")
    env.reset(seed=1, options={"reset_mask": np.ones(3, bool)})
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([True, False, True])})
    for _ in range(env.core.scenario.horizon):
        env.step(np.zeros((3, 2), np.float32))
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros((3, 2), np.float32))


@pytest.mark.parametrize("window", [0, -2, 2.5, "3", True, 10**8])
def test_invalid_window_is_refused_by_name(window):
    # (10**8 made the first reset ask for 24 GB of observations)
    with pytest.raises(ValueError, match=r"^window .*: must be an integer in \[1, 1000\]$"):
        gym.make(ENV_ID, window=window)
    with pytest.raises(ValueError, match=r"^window "):
        UavTrackingVectorEnv(2, window=window)


def test_invalid_arguments_are_named():
    for kwargs, name in (({"num_envs": 0}, "num_envs"), ({"rss_unit": "dbm"}, "rss_unit"),
                         ({"render_mode": "ansi"}, "render_mode"), ({"autoreset_mode": "often"}, "autoreset_mode")):
        with pytest.raises(ValueError, match=f"^{name} "):
            UavTrackingVectorEnv(**{"num_envs": 2, **kwargs})
    # Found by a researcher: rss_unit was accepted and ignored by every state but 'paper'.
    with pytest.raises(ValueError, match="rss_unit 'linear': only state 'paper' reads it"):
        UavTrackingEnv("heterogeneous", state="robust", rss_unit="linear")
    lin, db = (UavTrackingEnv("heterogeneous", state="paper", rss_unit=u) for u in ("linear", "db"))
    for env in (lin, db):
        env.reset(seed=1)
    move = np.array([0.8, 0.0], np.float32)
    assert not np.allclose(lin.step(move)[0], db.step(move)[0])     # 'paper' reads it


def test_rgb_array_render_is_the_trajectory_plot():
    env = gym.make(ENV_ID, scenario="two-stage", render_mode="rgb_array")
    env.reset(seed=2)
    first = env.render()
    for _ in range(10):
        env.step(np.array([1.0, 0.0], np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and frame.shape == first.shape
    assert frame.std() > 10                   # a drawing, not a blank canvas
    assert not np.array_equal(frame, first)   # the flown path shows
    vec = UavTrackingVectorEnv(4, "two-stage", render_mode="rgb_array")
    vec.reset(seed=2)
    assert vec.render().shape == first.shape
    plain = gym.make(ENV_ID)
    plain.reset(seed=0)
    assert plain.render() is None


def test_human_render_without_a_display_warns_and_check_env_passes(monkeypatch):
    """gymnasium's check_env makes the env in every mode of metadata['render_modes']; a
    'human' env that refused to exist headless failed it on any server."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = gym.make(ENV_ID, render_mode="human")
    env.reset(seed=0)
    with pytest.warns(RuntimeWarning, match="no display"):
        assert env.render() is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert env.render() is None                 # said once
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*Box observation space")
        warnings.filterwarnings("ignore", message=r".*no display")
        check_env(gym.make(ENV_ID, state="robust").unwrapped)     # the render check too


def test_sb3_trains_on_the_batched_env():
    """Stable-Baselines3 TD3, a few hundred steps on 8 batched episodes through to_sb3, and on the single env."""
    sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is in the test extra")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.logger import Logger

    vec = UavTrackingVectorEnv(8, "homogeneous")
    venv = to_sb3(vec)
    venv.seed(4)
    model = sb3.TD3("MlpPolicy", venv, learning_starts=64, train_freq=1, gradient_steps=1, batch_size=32,
                    policy_kwargs={"net_arch": [16, 16]}, seed=0, device="cpu")
    model.set_logger(Logger(None, []))
    T = vec.core.scenario.horizon
    model.learn(total_timesteps=8 * (T + 5))
    assert model.num_timesteps >= 8 * (T + 5)
    buf = model.replay_buffer
    assert buf.size() * 8 >= 8 * T and buf.dones[:buf.size()].any()   # whole episodes, ends marked
    assert model.logger.name_to_value["train/n_updates"] > 0 or model._n_updates > 0
    single = UavTrackingEnv("homogeneous")
    sb3_check_env(single, warn=True)


def test_an_action_of_the_wrong_shape_is_refused_in_one_line():
    """env.step(np.array([1, 2, 3])) ended in numpy's 'cannot reshape array of size 3'."""
    env = UavTrackingEnv("heterogeneous")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"^action of shape \(3,\): expected \(2,\), one \(step, heading\)"):
        env.step(np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match=r"^action 'up': expected numbers"):
        env.step("up")
    vec = UavTrackingVectorEnv(3, "homogeneous")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"^action of shape \(2,\): expected \(3, 2\)"):
        vec.step(np.zeros(2))
    with pytest.raises(ValueError, match=r"^action of shape \(2, 3\): expected \(3, 2\)"):
        vec.step(np.zeros((2, 3)))              # as many numbers, but not one pair per episode
    # Found by a user: a NaN action flew as a hover, with no error.
    with pytest.raises(ValueError, match=r"^action \[nan, 0\.0\]: not finite"):
        env.step(np.array([np.nan, 0.0], np.float32))
    with pytest.raises(ValueError, match=r"not finite"):
        vec.step(np.array([[0.0, 0.0], [np.inf, 0.0], [0.0, 0.0]]))
    env.step(np.zeros(2))            # still flies after a refused action
    vec.step(np.zeros((3, 2)))


@pytest.mark.parametrize("name", [None, "two-stage"], ids=["default", "two-stage"])
def test_a_shipped_policy_flies_the_env_as_eval_flies_it(name):
    """GymPolicy on the env's observations: the J eval reports for the same users and seed
    (to float32 observations), one episode or a batch of them."""
    from uav_rl_ros.env import GymPolicy
    from uav_rl_ros.evaluate import eval_users, rollout
    from uav_rl_ros.learner.agent import load_dpg_policy

    policy = GymPolicy(name)
    scn = load_scenario("heterogeneous")
    want = rollout(load_dpg_policy(policy.path, scn, seed=0), scn, eval_users(scn, 1, 3), 3)
    env = UavTrackingEnv("heterogeneous", **policy.env_kwargs)
    obs, _ = env.reset(seed=3)
    j, done = 0.0, False
    while not done:
        obs, r, done, _, _ = env.step(policy(obs))
        j += r
    assert j == pytest.approx(want.returns[0], rel=1e-7)
    venv = UavTrackingVectorEnv(4, "heterogeneous", **policy.env_kwargs)
    obs, _ = venv.reset(seed=3)
    a = policy(obs)
    assert a.shape == (4, 2) and np.isfinite(a).all() and (np.abs(a) <= 1).all()


def test_a_policy_shown_the_wrong_state_says_how_to_make_the_env():
    from uav_rl_ros.env import GymPolicy

    policy = GymPolicy()
    env = UavTrackingEnv("heterogeneous", state="robust", window=3)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match=r"window 4, 27 numbers .*env_kwargs"):
        policy(obs)


def test_the_default_state_is_the_shipped_defaults():
    from uav_rl_ros.features import state_dim

    env = UavTrackingEnv("heterogeneous")
    assert env.core.state == "robust" and UavTrackingVectorEnv(2).core.state == "robust"
    assert env.observation_space.shape == (state_dim("robust", env.core.window, 15),)


def test_reset_options_it_does_not_take_are_refused_by_name():
    with pytest.raises(ValueError, match="reset options .*scenario.*takes none"):
        UavTrackingEnv("heterogeneous").reset(seed=0, options={"scenario": "homogeneous"})
    UavTrackingEnv("heterogeneous").reset(seed=0, options={})
    vec = UavTrackingVectorEnv(2, "heterogeneous")
    with pytest.raises(ValueError, match=r"reset options \['start'\]"):
        vec.reset(seed=0, options={"start": (1, 1)})
    vec.reset(seed=0, options={"reset_mask": np.ones(2, bool)})


def test_the_readmes_python_snippet_runs(tmp_path):
    """What a researcher pastes first: the README's gymnasium block, as written."""
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme.split("**From Python**", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    code = block + "assert env.observation_space.contains(obs) and reward > 0\nprint('ok')\n"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-1] == "ok"


def test_a_seeded_episode_on_a_noisy_channel_is_evals_episode():
    """Found by a researcher: the env drew the channel's noise from the users' generator, so
    reset(seed=s) flew other readings than eval --seed s (the users were the same)."""
    import dataclasses

    from uav_rl_ros.env import GymPolicy
    from uav_rl_ros.evaluate import eval_users, rollout
    from uav_rl_ros.learner.agent import load_dpg_policy

    base = load_scenario("heterogeneous")
    scn = dataclasses.replace(base, channel=dataclasses.replace(
        base.channel, rss_noise_std_db=1.0, rate_noise_std_rel=0.02))
    policy = GymPolicy()
    want = rollout(load_dpg_policy(None, scn, seed=0), scn, eval_users(scn, 1, 4), 4)
    env = UavTrackingEnv(scn, **policy.env_kwargs)
    obs, _ = env.reset(seed=4)
    heard, j, done = [], 0.0, False
    while not done:
        obs, r, done, _, info = env.step(policy(obs))
        heard.append(r)
        j += info["large_scale_rate"]
    np.testing.assert_allclose(heard, want.observed[0], rtol=1e-6)
    # The reward is the noisy reading; J, what eval reports, was nowhere in the env.
    assert j == pytest.approx(want.returns[0], rel=1e-7)
    assert sum(heard) != pytest.approx(j, rel=1e-4)
    venv = UavTrackingVectorEnv(2, scn, **policy.env_kwargs)
    _, _, _, _, info = venv.step(policy(venv.reset(seed=4)[0]))
    assert info["large_scale_rate"].shape == (2,) and info["_large_scale_rate"].all()
    again, _ = env.reset(seed=4)
    assert np.array_equal(again, env.reset(seed=4)[0])
