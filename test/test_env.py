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

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from uav_rl_ros import channel
from uav_rl_ros.env import UavTrackingEnv, UavTrackingVectorEnv
from uav_rl_ros.features import DifferenceWindow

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
    env = UavTrackingEnv("anywhere", window=L)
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
    env = UavTrackingVectorEnv(n, "anywhere", state=state, window=L)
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
    # Same-step autoreset: the final observation is in info, the returned one starts a new episode.
    assert info["_final_obs"].all()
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
    env = UavTrackingVectorEnv(1, scenario, state=state, window=L)
    obs, _ = env.reset(seed=0)
    seen, rewards = [obs.copy()], []
    for _ in range(env.core.scenario.horizon):
        a = np.pi / 4 - env.core.frame
        obs, reward, term, _, info = env.step(np.stack([np.cos(a), np.sin(a)], -1).astype(np.float32))
        seen.append(info["final_obs"].copy() if term.all() else obs.copy())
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
    import torch

    torch.set_num_threads(1)
    env = UavTrackingEnv("anywhere", window=L)
    model = sb3.TD3("MlpPolicy", env, learning_starts=100, batch_size=32, seed=0, device="cpu",
                    policy_kwargs={"net_arch": [32, 32]})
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
