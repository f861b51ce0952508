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

"""Gymnasium environments over the batched simulator.

The observation is the agent's view only -- the state vector of `features.py` built
from RSS differences, the observed sum rate and the UAV's own moves -- never user
positions. The action is a point u in [-1, 1]^2: step V * min(|u| / 0.8, 1), heading
atan2(u_y, u_x) (no 0/2pi seam), measured in the state's egocentric frame (features.py)
for the pooled and robust states. The reward is the slot's observed sum rate R_t. The
horizon T ends an episode with `terminated=True`, because time is part of the
observation: J is a finite-horizon return, so nothing should be bootstrapped past slot T.
`info["large_scale_rate"]` is the slot's sum rate on the large-scale channel (path loss,
shadowing, LoS; no fading or reading noise): J, what `uav-rl eval` reports, is its sum over
the episode, which the reward's is not on a noisy channel. On the last step
`info["position"]` is also there, the UAV's final position (metres, world frame): a
TimeLimit shorter than T truncates an episode without it.

    import gymnasium as gym
    env = gym.make("uav_rl_ros.env:uav_rl_ros/Tracking-v0", scenario="heterogeneous")
    envs = gym.make_vec("uav_rl_ros.env:uav_rl_ros/Tracking-v0", num_envs=256,
                        vectorization_mode="vector_entry_point")   # one numpy step for all 256

The state is 'robust' (the shipped default's) unless `state=` says otherwise. A trained
policy acts on these observations through `GymPolicy` (made with `**policy.env_kwargs`, so
the env shows it the state and window it was trained on).

(`module:id` makes gymnasium import this module, which registers the id; gymnasium 1.x
loads no plugins by entry point.) `render_mode="rgb_array"` returns the demo's trajectory
plot (the UAV so far, the users, the start) as an (H, W, 3) uint8 array; `"human"` shows
it in a window where a display exists (headless: a warning, and nothing is
drawn). `to_sb3(vector_env)` hands the batched env to
Stable-Baselines3 as its own VecEnv.
"""
from __future__ import annotations

import os
import tempfile
import warnings

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from .features import STATES, DifferenceWindow, state_dim
from .learner.networks import DISC_FULL, to_move
from .scenarios import MAX_WINDOW, Scenario, draw_users, load_scenario
from .sim import BatchedSim
from .evaluate import channel_seed

ENV_ID = "uav_rl_ros/Tracking-v0"
RENDER_MODES = ["rgb_array", "human"]
RSS_UNITS = ("db", "linear")


def _obs_space(state: str, window: int, k: int) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, (state_dim(state, window, k),), np.float32)


def _check_int(name: str, value, low: int, high: int | None = None) -> int:
    if (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low
            or (high is not None and value > high)):
        span = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} {value!r}: must be an integer {span}")
    return int(value)


def _check_render_mode(mode):
    if mode is not None and mode not in RENDER_MODES:
        raise ValueError(f"render_mode {mode!r}: must be one of {', '.join(RENDER_MODES)} or None")
    return mode


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class _Core:
    """Shared by both envs: sim + difference window + state builder (+ the drawing)."""

    def __init__(self, scenario, num_envs, state, window, rss_unit, render_mode=None):
        if state not in STATES:
            raise ValueError(f"state {state!r}: must be one of {', '.join(STATES)}")
        if rss_unit is None:
            rss_unit = "db"
        elif rss_unit not in RSS_UNITS:
            raise ValueError(f"rss_unit {rss_unit!r}: must be one of {', '.join(RSS_UNITS)}")
        elif state != "paper":
            # Accepted and ignored, 'linear' would look applied.
            raise ValueError(f"rss_unit {rss_unit!r}: only state 'paper' reads it (the "
                             f"{state!r} state is built from dB and the observed rate)")
        self.scenario: Scenario = (scenario if isinstance(scenario, Scenario)
                                   else load_scenario(scenario))
        self.num_envs = _check_int("num_envs", num_envs, 1)
        self.state, self.rss_unit = state, rss_unit
        self.window = (self.scenario.window if window is None
                       else _check_int("window", window, 1, MAX_WINDOW))
        self.render_mode = _check_render_mode(render_mode)
        self.sim = BatchedSim(self.scenario, self.num_envs)
        self.win = DifferenceWindow(self.window)
        self._figure = None
        self._warned_headless = False

    def reset(self, rng: np.random.Generator, seed: int | None = None) -> np.ndarray:
        users = draw_users(self.scenario, self.num_envs, rng)
        # The channel's draws (noise, fading, shadowing fields) from their own generator, as
        # `uav-rl eval` draws them: reset(seed=s) flies the episode eval --seed s flies, on a
        # noisy channel too; later resets take theirs from the env's generator.
        self.sim.rng = np.random.default_rng(
            channel_seed(seed) if seed is not None else int(rng.integers(2 ** 63)))
        obs = self.sim.reset(users)
        self.start = obs.start
        self.win.reset(obs.rss_dbw, obs.reward)
        self.last_reward = obs.reward    # R_t of the newest slot (R_0 here), for reward shaping
        self.flown = [self.sim.q[0].copy()]   # episode 0's positions, for render()
        return self.observe()

    def observe(self) -> np.ndarray:
        s, self.frame = self.win.state(self.state, self.scenario.horizon, self.scenario.max_step,
                                       self.rss_unit, start=self.start, area=self.scenario.area,
                                       altitude=self.scenario.channel.altitude)
        return s.astype(np.float32)

    def step(self, u: np.ndarray):
        try:
            u = np.asarray(u, float)
        except (TypeError, ValueError):
            raise ValueError(f"action {u!r}: expected numbers, shape "
                             f"({self.num_envs}, 2)") from None
        if u.shape not in ((self.num_envs, 2),) + (((2,),) if self.num_envs == 1 else ()):
            raise ValueError(f"action of shape {u.shape}: expected "
                             f"{'(2,)' if self.num_envs == 1 else f'({self.num_envs}, 2)'}, "
                             "one (step, heading) pair in [-1, 1] per episode")
        if not np.isfinite(u).all():
            # A diverged agent: flown as a hover it would train on and look fine.
            raise ValueError(f"action {u.tolist()!r}: not finite (every entry must be a "
                             "number in [-1, 1]; larger ones are clipped)")
        u = u.reshape(self.num_envs, 2)
        z, th = to_move(np.clip(u, -1.0, 1.0), "disc", self.scenario.max_step)
        obs = self.sim.step(z, th + self.frame)
        self.win.push(obs.rss_dbw, obs.last_move, obs.reward)
        self.last_reward = obs.reward
        self.flown.append(self.sim.q[0].copy())
        return self.observe(), obs.reward.astype(np.float64), self.sim.done

    def render(self):
        """Episode 0 so far, drawn as the demo draws a trajectory: (H, W, 3) uint8, or shown."""
        if self.render_mode is None:
            return None
        if self.render_mode == "human" and not _has_display():
            # Headless (a server, CI, gymnasium's check_env trying every mode): say so once
            # and go on, rather than fail where nothing could be shown anyway.
            if not self._warned_headless:
                self._warned_headless = True
                warnings.warn("render_mode 'human': no display (DISPLAY and WAYLAND_DISPLAY "
                              "are unset), nothing is shown; use render_mode='rgb_array' for "
                              "the frames", RuntimeWarning, stacklevel=3)
            return None
        import matplotlib.image as mpimg

        from .plots import trajectory_figure

        scn, sim = self.scenario, self.sim
        tracks = sim.users.tracks[0, :sim.t + 1]
        with tempfile.TemporaryDirectory(prefix="uav_rl_render_") as tmp:
            png = trajectory_figure(os.path.join(tmp, "frame.png"),
                                    f"{scn.name}: slot {sim.t} of {scn.horizon}",
                                    {"uav": np.asarray(self.flown)}, tracks, tuple(self.start[0]),
                                    scn.area, switch_slot=(scn.mobility.switch_slot
                                                           if scn.mobility.model == "two_stage"
                                                           else None))
            frame = (mpimg.imread(png)[..., :3] * 255).round().astype(np.uint8)
        if self.render_mode == "rgb_array":
            return frame
        import matplotlib.pyplot as plt
        if self._figure is None or not plt.fignum_exists(self._figure.number):
            self._figure = plt.figure(f"uav_rl_ros {scn.name}")
        self._figure.clf()
        ax = self._figure.add_axes([0, 0, 1, 1])
        ax.imshow(frame)
        ax.axis("off")
        plt.pause(0.001)
        return None

    def close(self):
        if self._figure is not None:
            import matplotlib.pyplot as plt
            plt.close(self._figure)
            self._figure = None


class UavTrackingEnv(gym.Env):
    """One episode at a time (what Stable-Baselines3 and most libraries expect)."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": 4}

    def __init__(self, scenario="heterogeneous", state: str = "robust", window: int | None = None,
                 rss_unit: str | None = None, render_mode: str | None = None):
        self.core = _Core(scenario, 1, state, window, rss_unit, render_mode)
        self.render_mode = render_mode
        self.observation_space = _obs_space(state, self.core.window, self.core.scenario.num_users)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        if options:
            # Ignored silently, a scenario or a start passed here would look applied.
            raise ValueError(f"reset options {options!r}: this env takes none (the scenario, "
                             "start and channel are set when it is made)")
        super().reset(seed=seed)
        return self.core.reset(self.np_random, seed)[0], {}

    def step(self, action):
        obs, reward, done = self.core.step(action)
        info = {"large_scale_rate": float(self.core.sim.true_rate[0])}   # what J sums
        if done:
            info["position"] = self.core.sim.q[0].copy()
        return obs[0], float(reward[0]), bool(done), False, info

    def render(self):
        return self.core.render()

    def close(self):
        self.core.close()


class UavTrackingVectorEnv(VectorEnv):
    """N episodes stepped at once by the batched simulator.

    Autoreset follows gymnasium's `AutoresetMode` as SyncVectorEnv implements it, with the
    same infos: NEXT_STEP (the default) returns an episode's last observation with
    terminated=True and restarts on the next step(), whose actions are ignored (reward 0,
    terminated=truncated=False); SAME_STEP restarts at once, the last observation and info
    under 'final_obs'/'final_info'; DISABLED leaves reset() to the caller. All N episodes
    share the horizon, so they end, and restart, together.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": RENDER_MODES,
                "render_fps": 4}

    def __init__(self, num_envs: int = 8, scenario="heterogeneous", state: str = "robust",
                 window: int | None = None, rss_unit: str | None = None,
                 render_mode: str | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP):
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode {autoreset_mode!r}: must be one of "
                             f"{', '.join(m.value for m in AutoresetMode)}") from None
        self.core = _Core(scenario, num_envs, state, window, rss_unit, render_mode)
        self.num_envs = self.core.num_envs
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.single_observation_space = _obs_space(state, self.core.window,
                                                   self.core.scenario.num_users)
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space,
                                                              self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._rng = np.random.default_rng()
        self._ended = False

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            if not isinstance(seed, (int, np.integer)):
                raise ValueError(f"seed {seed!r}: the batched env takes one integer seed for all "
                                 f"{self.num_envs} episodes")
            self._rng = np.random.default_rng(seed)
        extra = sorted(set(options or {}) - {"reset_mask"})
        if extra:
            raise ValueError(f"reset options {extra}: this env takes only 'reset_mask' (the "
                             "scenario, start and channel are set when it is made)")
        mask = (options or {}).get("reset_mask")
        if mask is not None and not np.all(mask):
            raise ValueError("reset_mask: the batched simulator restarts all episodes together; "
                             "pass no mask or an all-True one")
        self._ended = False
        return self.core.reset(self._rng, seed), {}

    def _batched(self, info: dict) -> dict:
        out = {}
        for i in range(self.num_envs):
            out = self._add_info(out, {k: v[i] for k, v in info.items()}, i)
        return out

    def step(self, actions):
        n, mode = self.num_envs, self.metadata["autoreset_mode"]
        if self._ended:
            if mode != AutoresetMode.NEXT_STEP:
                raise RuntimeError("the episodes are over: call reset() (autoreset_mode DISABLED)")
            self._ended = False
            return (self.core.reset(self._rng), np.zeros(n), np.zeros(n, bool), np.zeros(n, bool),
                    {})
        obs, reward, done = self.core.step(actions)
        info = {"large_scale_rate": self.core.sim.true_rate.copy()}     # what J sums
        if done:
            info["position"] = self.core.sim.q.copy()
        infos = self._batched(info)
        if done and mode == AutoresetMode.SAME_STEP:
            final_info = [{"large_scale_rate": r, "position": q}
                          for r, q in zip(info["large_scale_rate"], info["position"])]
            infos = self._batched({"final_obs": obs, "final_info": final_info})
            obs = self.core.reset(self._rng)
        else:
            self._ended = done
        return obs, reward, np.full(n, done), np.zeros(n, bool), infos

    def render(self):
        return self.core.render()

    def close_extras(self, **kwargs):
        self.core.close()


class GymPolicy:
    """A trained DPG policy acting on this env's observations: ``policy(obs)`` -> action.

    ``path``: a checkpoint file or a shipped policy's name ('two-stage'); None is the shipped
    default. The env must show it the state it was trained on: make it with
    ``**policy.env_kwargs`` (state, window; rss_unit for the paper's state). Batched
    ``(N, D)`` observations give ``(N, 2)`` actions (float64). Inference runs in float64, as
    ``uav-rl eval`` does, so an episode flown through the env has the J that eval reports
    for it (but for a config with `random_warmup`, whose first L moves eval draws at random).

        policy = GymPolicy()
        env = gym.make("uav_rl_ros.env:uav_rl_ros/Tracking-v0", scenario="heterogeneous",
                       **policy.env_kwargs)
    """

    def __init__(self, path: str | None = None):
        from .learner.agent import (Float64Actor, load_agent, resolve_checkpoint,
                                    shipped_policy_path)

        self.path = resolve_checkpoint(path) if path else str(shipped_policy_path())
        agent, _ = load_agent(self.path)
        self.cfg, self.state_dim = agent.cfg, agent.state_dim
        self.lo, self.hi = agent.lo, agent.hi
        self._net = Float64Actor(agent)

    @property
    def env_kwargs(self) -> dict:
        kw = {"state": self.cfg.state, "window": self.cfg.window}
        return {**kw, "rss_unit": self.cfg.rss_unit} if self.cfg.state == "paper" else kw

    def __call__(self, obs) -> np.ndarray:
        x = np.asarray(obs, np.float64)
        one = x.ndim == 1
        x = x.reshape(1, -1) if one else x
        if x.ndim != 2 or x.shape[1] != self.state_dim:
            raise ValueError(
                f"observation of shape {np.shape(obs)}: this policy reads state "
                f"{self.cfg.state!r} with window {self.cfg.window}, {self.state_dim} numbers "
                f"per episode; make the env with **policy.env_kwargs ({self.env_kwargs})")
        if self.cfg.state == "paper":
            x = x * self.cfg.input_scale         # the env shows the unscaled differences
        u = np.clip(self._net(x), self.lo, self.hi)
        if self.cfg.action != "disc":
            # The env's action is 'disc': the same move (step, heading), as the env reads it.
            z, th = to_move(u, self.cfg.action, 1.0)
            u = np.stack([z * np.cos(th), z * np.sin(th)], -1) * DISC_FULL
        # float64, as eval flies it (a float32 action moves the UAV by ~1e-7 m otherwise).
        return u[0] if one else u


def to_sb3(env: UavTrackingVectorEnv):
    """Wrap the batched env as a Stable-Baselines3 VecEnv (SB3 resets itself: its autoreset)."""
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    class _Sb3VecEnv(VecEnv):
        def __init__(self):
            super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
            self._actions = None
            self._seed = None

        def reset(self):
            obs, _ = env.reset(seed=self._seed)
            self._seed = None
            return obs

        def step_async(self, actions):
            self._actions = actions

        def step_wait(self):
            obs, reward, term, trunc, _ = env.step(self._actions)
            done = term | trunc
            infos = [{} for _ in range(env.num_envs)]
            # SB3's convention: the last observation in the info, the new one returned.
            if done.any():
                for i, info in enumerate(infos):
                    info["terminal_observation"] = obs[i]
                    info["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                obs, _ = env.reset()
            return obs, reward.astype(np.float32), done, infos

        def seed(self, seed=None):
            self._seed = seed
            return [seed] * env.num_envs

        def close(self):
            env.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(env, attr_name)] * len(self._get_indices(indices))

        def set_attr(self, attr_name, value, indices=None):
            setattr(env, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(env, method_name)(*args, **kwargs)] * len(self._get_indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))

    return _Sb3VecEnv()


gym.register(ENV_ID, entry_point="uav_rl_ros.env:UavTrackingEnv",
             vector_entry_point="uav_rl_ros.env:UavTrackingVectorEnv")
