# Copyright 2025 uav_rl_ros maintainers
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

"""policy_node's logic: from /uav/rss to one move per slot, without middleware.

The UAV knows only what it measures and what it commanded. :class:`PolicyCore` turns
each /uav/rss sample into a ``sim.Observation`` with N = 1 -- slot, RSS, the last move it
commanded (z clipped to [0, V], as the simulator reports it) and the running sum of its
moves -- and asks a ``baselines.Policy`` (the learned DPG policy or a baseline) for the
next move. The policy keeps the L-step difference window itself; the core decides, from
the ``[episode, slot]`` stamps, when that window is continued and when it starts over:

- slot 0, or an episode id never seen: a new episode (window reset, running sum 0);
- slot = previous + 1 in the same episode: the normal step;
- a later slot of the same episode (slots dropped): window reset, keep flying;
- episode id back to 0 (a restarted sim_node): as a new episode;
- the same (episode, slot) again: a retransmission, see :meth:`PolicyCore.on_rss`;
- anything older: ignored.

NaN or inf in the RSS, or a changed number of users K, never reach the policy: the
first is answered with a hover and breaks the window, the second starts over as a new
episode. No move leaves the core unless both numbers are finite and 0 <= z <= V.
"""

from dataclasses import dataclass, replace
import math
import time

import numpy as np

from .common import BadMessage, layout_mismatch, parse_episode_start, parse_rss, RssSample
from ..loaders import MAX_AREA_M
from ..scenarios import Scenario
from ..sim import Observation, polar_to_xy, sanitize_move

__all__ = ['POLICIES', 'Move', 'PolicyFactory', 'PolicyCore', 'PolicyError']

POLICIES = ('dpg', 'es', 'es_filtered', 'hover', 'random')
"""What policy_node can fly; 'oracle' and 'optimal' need the hidden truth."""


class PolicyError(ValueError):
    """A policy that cannot be built or loaded; one line naming the file or value."""


@dataclass(frozen=True)
class Move:
    """One /uav/cmd_move: step z in metres (0..V) and heading theta in radians."""

    z: float
    theta: float
    episode: int
    slot: int
    repeat: bool = False
    """True when this republishes the cached move of a retransmitted slot."""


class PolicyFactory:
    """Builds the policy for what the UAV knows: K, T, V, its start point and area."""

    def __init__(self, name: str = 'dpg', checkpoint: str = '', seed: int = 0,
                 noise_std: float = 0.0, start=(10.0, 10.0),
                 area=((0.0, 100.0), (0.0, 100.0)), altitude: float | None = None):
        if name not in POLICIES:
            why = ' (it needs the hidden truth)' if name in ('oracle', 'optimal') else ''
            raise PolicyError(f'policy {name!r} cannot fly from /uav/rss{why}: use one of '
                              f'{", ".join(POLICIES)}')
        self.name = name
        self.seed = int(seed)
        self.noise_std = float(noise_std)
        self.start = (float(start[0]), float(start[1]))
        self.area = tuple(tuple(float(v) for v in axis) for axis in area)
        self.altitude = altitude
        """The UAV's altitude (m) for the step gain (features.gain_scale); None: not told."""
        self.agent = None
        self.checkpoint = None
        self.progress: dict = {}
        if name == 'dpg':
            self.load(checkpoint)
        self._noise_rng = np.random.default_rng([self.seed, 7])

    @property
    def needs_reward(self) -> bool:
        """Extremum seeking and the 'robust' dpg state climb the observed sum rate: /uav/reward."""
        from ..features import RATE_STATES

        if self.name == 'dpg':
            return self.agent.cfg.state in RATE_STATES
        return self.name in ('es', 'es_filtered')

    @property
    def needs_first_reward(self) -> bool:
        """Return True when the policy reads R_0 (its rate fit starts at the start point)."""
        return self.needs_reward and self.name != 'es'

    def load(self, checkpoint: str = ''):
        """Load a DPG checkpoint ('' = the shipped default, or a shipped name).

        Raise PolicyError if it does not load.
        """
        from ..learner.agent import load_agent, resolve_checkpoint, shipped_policy_path
        from ..learner.checkpoint import CheckpointError

        path = resolve_checkpoint(checkpoint) or str(shipped_policy_path())
        if not checkpoint and not shipped_policy_path().is_file():
            raise PolicyError(f'the shipped dpg policy {path!r} is not installed; pass '
                              'checkpoint:=PATH (a policy.safetensors from uav-rl train)')
        try:
            agent, progress = load_agent(path)
        except CheckpointError as exc:
            raise PolicyError(' '.join(str(exc).split())) from None
        except OSError as exc:
            raise PolicyError(f'checkpoint {path!r}: cannot be read: '
                              f'{exc.strerror or exc}') from None
        self.agent, self.checkpoint, self.progress = agent, path, progress

    def scenario(self, num_users: int, horizon: int, max_step: float) -> Scenario:
        """Build a Scenario of only what the UAV knows (the policy constructors take one)."""
        return replace(Scenario(), name='uav', num_users=int(num_users), horizon=int(horizon),
                       max_step=float(max_step), start=self.start, area=self.area)

    def build(self, num_users: int, horizon: int, max_step: float):
        """Build a fresh Policy for K users, T slots and steps up to V; raise PolicyError."""
        from ..policy_registry import make_policy, policy_seed

        scn = self.scenario(num_users, horizon, max_step)
        if self.name != 'dpg':
            return make_policy(self.name, scn, self.seed, altitude=self.altitude)
        import torch

        from ..features import state_dim
        from ..learner.agent import DpgPolicy
        from ..learner.config import usable_threads

        cfg = self.agent.cfg
        need = state_dim(cfg.state, cfg.window, num_users)
        if need != self.agent.state_dim:
            raise PolicyError(f'checkpoint {self.checkpoint!r}: trained for state size '
                              f'{self.agent.state_dim}, K = {num_users} users give {need}')
        torch.set_num_threads(usable_threads(cfg.torch_threads))
        seed = policy_seed(self.seed) if self.noise_std > 0 else None
        return DpgPolicy(self.agent, int(horizon), float(max_step), seed, self.noise_std,
                         start=self.start, area=self.area, altitude=self.altitude)

    def add_noise(self, z: float, theta: float, max_step: float):
        """Gaussian exploration noise in the normalised 'disc' action space (baselines)."""
        if self.noise_std <= 0 or self.name == 'dpg':  # DpgPolicy adds its own
            return z, theta
        from ..learner.logs import move_to_action
        from ..learner.networks import to_move

        u = move_to_action(np.array([z]), np.array([theta]), 0.0, 'disc', max_step)
        u = np.clip(u + self._noise_rng.normal(0.0, self.noise_std, u.shape), -1.0, 1.0)
        z2, th2 = to_move(u, 'disc', max_step)
        return float(z2[0]), float(th2[0])


REWARD_WAIT_S = 2.0
"""A slot's rss held this long without its reward is reported (check_waiting)."""


def _ignore(*_args):
    return None


SHOWN_PATH = 120
"""Characters of an announced path a log line shows (a 5000-character one was echoed whole)."""


def _short(path: str) -> str:
    return path if len(path) <= SHOWN_PATH else f'{path[:80]}...{path[-30:]}'


MAX_OWED = 1
"""Most rewards owed to slots already taken: R_T of the episode that just ended."""


class PolicyCore:
    """Gap-aware driver of one Policy for the stream of /uav/rss samples."""

    def __init__(self, factory: PolicyFactory, horizon: int = 75, max_step: float = 2.0,
                 warn=None, info=None):
        """Make the core; ``warn(key, text)`` and ``info(text)`` report what happens."""
        self.factory = factory
        self.horizon = int(horizon)
        self.max_step = float(max_step)
        self.warn = warn or _ignore
        self.info = info or _ignore
        self.policy = None
        self._built_for = None         # (K, T, V, area) of self.policy
        self.num_users = None
        self.last_key = None           # (episode, slot) of the newest sample taken
        self._older = None             # key of the last sample ignored as older
        self._window_ok = False        # the policy's window holds the previous slot
        self._base = 0                 # slot at which the window last started over
        self._last_move = np.zeros(2)  # (dx, dy) last flown (or commanded), metres
        self._position = np.zeros(2)   # running sum of those moves this episode
        self._from = np.zeros(2)       # the position the last commanded move started from
        self._start = None             # q_0 from the episode start event, when it has one
        self._cache = None             # the Move of the newest slot answered
        self._reward = None            # newest /uav/reward not yet paired with an rss
        self._owed = 0                 # rewards still to come for slots taken without theirs
        self._held = None              # a start event of another episode, for its first rss
        self._pending = None           # (rss, kind) waiting for its reward (rate-based policies)
        self._pending_since = 0.0      # time.monotonic() when it began to wait
        self._warned_wait = None       # key of the last sample check_waiting warned about
        self.moves = 0

    # -- inputs ---------------------------------------------------------------------------

    def on_episode(self, event: dict):
        """Take T (and V) of the episode to come from a /uav/episode start event."""
        parsed = parse_episode_start(event)
        if parsed is None:
            return
        if (parsed.episode is not None and self.last_key is not None
                and parsed.episode != self.last_key[0] and self.last_key[1] < self.horizon):
            # Another episode's start, in the middle of this one (another publisher, or its
            # start ahead of this episode's last rss): it applies from that episode's first
            # rss. Taken at once, a T below the current slot stopped every answer for good,
            # and a lockstep sim_node waited for a move forever.
            if self._held is None or self._held.episode != parsed.episode:
                self.warn('episode_overlap', f'/uav/episode start of episode {parsed.episode} '
                          f'during episode {self.last_key[0]} (slot {self.last_key[1]}): kept '
                          'for its first /uav/rss')
            self._held = parsed
            return
        self._apply_start(parsed)

    def _apply_start(self, parsed):
        # a random start per episode, when the event names it
        self._start = None if parsed.start is None else np.array(parsed.start)
        bad = dict(parsed.bad)
        if 'start' in bad:
            self.warn('episode_start', f'/uav/episode start with a bad start {bad["start"]!r} '
                      f'(not two finite numbers within {MAX_AREA_M:g} m); flying from the '
                      'policy\'s own start')
        if parsed.horizon is not None:
            self.horizon = parsed.horizon
        else:
            self.warn('episode_horizon', f'/uav/episode start without a valid horizon '
                      f'({bad.get("horizon")!r}); keeping T = {self.horizon}')
        if parsed.max_step is not None:
            if parsed.max_step != self.max_step:
                self.info(f'max_step V = {parsed.max_step:g} m from the episode start event')
            self.max_step = parsed.max_step
        elif 'max_step' in bad:
            self.warn('episode_max_step', f'/uav/episode start with a bad max_step '
                      f'{bad["max_step"]!r}; keeping V = {self.max_step:g}')
        if parsed.area is not None:
            if parsed.area != self.factory.area:
                self.info(f'area {[list(a) for a in parsed.area]} from the episode start event')
            self.factory.area = parsed.area     # the policy is rebuilt for it (_ensure_policy)
        elif 'area' in bad:
            self.warn('episode_area', f'/uav/episode start with a bad area {bad["area"]!r}; '
                      f'keeping {[list(a) for a in self.factory.area]}')
        if parsed.altitude is not None:
            if parsed.altitude != self.factory.altitude:
                self.info(f'altitude {parsed.altitude:g} m from the episode start event')
            self.factory.altitude = parsed.altitude     # the policy is rebuilt for it
        elif 'altitude' in bad:
            self.warn('episode_altitude', f'/uav/episode start with a bad altitude '
                      f'{bad["altitude"]!r}; keeping {self.factory.altitude!r}')

    def on_reward(self, reward: float):
        """Take a /uav/reward R_t: it belongs to the next /uav/rss (or to one waiting)."""
        value = float(reward)
        if not math.isfinite(value):
            self.warn('reward_nonfinite', f'non-finite /uav/reward {value!r}')
        elif value < 0:
            # No sum rate is negative: taken as a reward not heard, as a NaN one is (plain es
            # fitted log(1e-300) = -690 through it).
            self.warn('reward_negative', f'negative /uav/reward {value!r}: a sum rate is >= 0; '
                      f'taken as not heard')
            value = math.nan
        if self._owed:
            # sim_node sends one reward per slot, in order, just before that slot's rss; on
            # another topic it can arrive after it. This one belongs to a slot already taken
            # without it (the episode's last, which gets no move): pairing it with the next
            # rss made R_T of one episode the R_0 of the next, and changed its flight.
            self._owed -= 1
            return None
        if self._pending is not None:
            (sample, kind), self._pending = self._pending, None
            return self._act(sample, kind, value)
        self._reward = value
        return None

    def on_rss(self, data, data_offset: int = 2, dims=()):
        """Take one /uav/rss ``data`` array; return the Move to publish, or None.

        ``dims``: the message's ``layout.dim`` as (label, size) pairs, checked against the
        values (a warning only: the values decide K).

        A retransmitted sample (same episode and slot) is answered with the cached move
        of that slot, bit for bit, the window untouched: the first move may have been
        lost on the way, and sim_node tells the copies it no longer needs from the next
        slot's move (see :class:`~uav_rl_ros.nodes.common.LateCopies`).
        """
        try:
            sample = parse_rss(data, data_offset)
        except BadMessage as exc:
            self.warn(f'rss_{exc.key}', str(exc))
            return None
        mismatch = layout_mismatch(dims, sample)
        if mismatch:
            self.warn('rss_dims', mismatch)
        if sample.key == self.last_key:
            if (self._pending is not None and self._pending[1] != 'next'
                    and self._pending[0].key == sample.key):
                # Its reward went out before this node heard sim_node (a reward is not
                # re-published): fly without it rather than wait forever; the rate fit
                # starts at the next slot. (Slot 0 after a start, any slot after a restart.)
                (first, kind), self._pending = self._pending, None
                self.warn('reward_missing', f'no /uav/reward for {first.key} (R_{first.slot}) '
                          'by its re-publication: flying without it')
                return self._act(first, kind, None)
            return self._duplicate(sample)
        kind = self._classify(sample)
        if kind == 'older':
            if sample.key != self._older:
                self._older = sample.key
                self.warn('rss_older', f'/uav/rss {sample.key} is older than {self.last_key}: '
                          'ignored')
                return None
            # The same older sample again: its writer re-publishes it, waiting for an answer
            # (sim_node in lockstep). The newer one was a stray (a bag played in, a hand-made
            # message); follow the writer that is waiting rather than stall it for good.
            self.warn('rss_reanchor', f'/uav/rss {sample.key} re-published after '
                      f'{self.last_key}: following it (difference window restarted)')
            kind = 'join'
        if kind in ('gap', 'restart'):
            self.warn(f'rss_{kind}', f'/uav/rss jumped from {self.last_key} to {sample.key} '
                      f'({"slots dropped" if kind == "gap" else "sim_node restarted"}): '
                      'difference window restarted')
        if self.num_users is not None and sample.num_users != self.num_users:
            self.warn('rss_users', f'/uav/rss now has {sample.num_users} users, had '
                      f'{self.num_users}: treated as a new episode')
            kind = 'start'
        if self._held is not None and kind != 'next' and sample.episode == self._held.episode:
            held, self._held = self._held, None
            self._apply_start(held)
        self.last_key = sample.key
        self._older = None
        self._pending = None
        reward, self._reward = self._reward, None
        if kind in ('join', 'restart'):
            self._owed = 0             # another run: what the old one owed will not come
        if sample.slot > self.horizon:
            # No start event of this run matched it: answering keeps the loop flying.
            self.warn('rss_horizon', f'/uav/rss {sample.key} is beyond the horizon '
                      f'T = {self.horizon} of the last start event: answering it')
        elif sample.slot == self.horizon:
            self._window_ok = False    # the episode is over: nothing to answer
            self._owe(reward)
            return None
        bad = sample.unusable
        if bad:
            self.warn(bad[0], f'/uav/rss {sample.key} {bad[1]}: hovering')
            self._window_ok = False
            return self._emit(sample, 0.0, 0.0)
        if kind == 'next' and not self._window_ok:
            kind = 'resume'            # after a hover for bad input: start the window over
        waits = kind == 'next' or self.factory.needs_first_reward
        if self.factory.needs_reward and reward is None and waits:
            # Its /uav/reward is still on the way (another topic: it may come second). A
            # policy whose rate fit starts at R_0 (es_filtered, the 'robust' state) waits at
            # slot 0 too; plain es ignores R_0.
            self._pending = (sample, kind)
            self._pending_since = time.monotonic()
            return None
        return self._act(sample, kind, reward)

    def _owe(self, reward) -> None:
        """Note the episode's last slot taken without its reward: R_T is still on the way.

        It is not the next episode's R_0. Only there: a slot 0 heard without R_0 may never
        get it (R_0 is published once, perhaps before this node matched).
        """
        if reward is None and self.factory.needs_reward:
            self._owed = min(self._owed + 1, MAX_OWED)

    def check_waiting(self, now: float | None = None) -> None:
        """Warn once per sample held longer than REWARD_WAIT_S for its /uav/reward."""
        if self._pending is None or self._pending[0].key == self._warned_wait:
            return
        now = time.monotonic() if now is None else now
        if now - self._pending_since > REWARD_WAIT_S:
            self._warned_wait = self._pending[0].key
            self.warn('reward_wait', f'/uav/rss {self._pending[0].key} waits for its /uav/reward '
                      f'(policy {self.factory.name!r} climbs the observed sum rate): none for '
                      f'{REWARD_WAIT_S:g} s -- is sim_node\'s /uav/reward reaching this node '
                      '(remapped, or left out of a bag played in)?')

    def reload(self, path: str) -> bool:
        """Switch to the DPG checkpoint at ``path``; on failure warn and keep the old one.

        Each announcement gets its line (throttled per path, not per kind: one failed
        reload must not hide the next one's). An empty path is no checkpoint: load('')
        would mean the shipped default, replacing the one flown without a word.
        """
        shown = _short(path)
        if self.factory.name != 'dpg':
            self.info(f'checkpoint {shown!r} announced; policy {self.factory.name!r} does not '
                      'load checkpoints')
            return False
        old_agent, old_path = self.factory.agent, self.factory.checkpoint
        if not path.strip():
            self.warn(f'reload:{shown}', f'/trainer/checkpoint announced an empty path; '
                      f'keeping {old_path!r}')
            return False
        old_progress = self.factory.progress
        try:
            try:
                self.factory.load(path)
            except OSError as exc:       # a name the file system refuses (too long, ...)
                raise PolicyError(f'checkpoint {shown!r}: cannot be read: '
                                  f'{exc.strerror or exc}') from None
            policy = None
            if self._built_for is not None:
                policy = self.factory.build(*self._built_for[:3])
        except PolicyError as exc:
            self.factory.agent, self.factory.checkpoint = old_agent, old_path
            self.factory.progress = old_progress
            why = str(exc).replace(repr(path), repr(shown)) if shown != path else str(exc)
            self.warn(f'reload:{shown}', f'checkpoint reload failed, keeping {old_path!r}: '
                      f'{why}')
            return False
        if policy is not None:
            old = self.policy
            same = (old is not None and hasattr(old, 'window') and old.cfg.window ==
                    policy.cfg.window and old.cfg.state == policy.cfg.state)
            if same and self._window_ok:
                policy.window = old.window   # carry the window on: no restart mid-episode
                policy.horizon = old.horizon
            else:
                self._window_ok = False
            self.policy = policy
        p = self.factory.progress
        self.info(f'loaded checkpoint {shown} ({p.get("episodes", "?")} episodes, '
                  f'{p.get("updates", "?")} updates)')
        return True

    # -- internals ------------------------------------------------------------------------

    def _classify(self, s: RssSample) -> str:
        if self.last_key is None:
            return 'start' if s.slot == 0 else 'join'
        episode, slot = self.last_key
        if s.slot == 0:
            return 'start'
        if s.episode == episode:
            if s.slot == slot + 1:
                return 'next'
            return 'gap' if s.slot > slot else 'older'
        if s.episode > episode:
            return 'join'           # an episode whose first slots we missed
        return 'restart' if s.episode == 0 else 'older'

    def _duplicate(self, s: RssSample):
        m = self._cache
        if m is None or (m.episode, m.slot) != s.key:
            return None             # not answered (over, or waiting for its reward)
        # V may have been lowered by a start event since the move was cached.
        return Move(min(m.z, self.max_step), m.theta, m.episode, m.slot, repeat=True)

    def _ensure_policy(self, k: int):
        """(policy, rebuilt): the policy for K users and the current T and V."""
        want = (k, self.horizon, self.max_step, self.factory.area, self.factory.altitude)
        if self._built_for == want and self.policy is not None:
            return self.policy, False
        self._built_for = None
        self.policy = self.factory.build(*want[:3])
        self._built_for = want
        self.num_users = k
        return self.policy, True

    def _act(self, s: RssSample, kind: str, reward):
        if kind in ('start', 'join', 'restart'):
            self._position = np.zeros(2)
            self._last_move = np.zeros(2)
        elif kind == 'next' and s.move is not None:
            # The move sim_node says it flew into this slot (the commanded one in lockstep,
            # bit for bit; in realtime a hover where the move came too late).
            self._last_move = polar_to_xy(np.array(s.move[0]), np.array(s.move[1]))
            self._position = self._from + self._last_move
        try:
            policy, rebuilt = self._ensure_policy(s.num_users)
            fresh = kind != 'next' or rebuilt
        except PolicyError as exc:
            self.num_users = s.num_users
            self.warn('policy_build', f'{exc}: hovering')
            self._window_ok = False
            return self._emit(s, 0.0, 0.0)
        if fresh:
            self._base = s.slot
            policy.reset(1)
            if hasattr(policy, 'horizon'):
                # After a gap the window starts over; its time-left feature then counts
                # down the slots that remain, reaching 0 at the episode's true end.
                policy.horizon = max(1, self.horizon - s.slot)
        if reward is not None and not math.isfinite(reward):
            reward = None
        obs = Observation(s.slot - self._base, s.rss_dbw[None, :].copy(),
                          np.array([math.nan if reward is None else reward]),  # nan: not heard
                          self._last_move[None, :].copy(), self._position[None, :].copy(),
                          None if self._start is None else self._start[None, :].copy())
        if kind == 'next' and self.factory.needs_reward and reward is None:
            self.warn('reward_missing', f'no finite /uav/reward for {s.key}: window restarted')
            self._base = s.slot
            policy.reset(1)
            obs = replace(obs, slot=0)
        with np.errstate(all='ignore'):   # extreme inputs: the result is checked below
            z, theta = policy.act(obs)
        z, theta = float(np.asarray(z).reshape(-1)[0]), float(np.asarray(theta).reshape(-1)[0])
        z, theta = self.factory.add_noise(z, theta, self.max_step)
        self._window_ok = True
        return self._emit(s, z, theta)

    def _emit(self, s: RssSample, z: float, theta: float) -> Move:
        if not (math.isfinite(z) and math.isfinite(theta)):
            self.warn('policy_nonfinite', f'policy gave a non-finite move (z={z!r}, '
                      f'theta={theta!r}) for {s.key}: hovering')
            self._window_ok = False
        zs, ths = sanitize_move(np.array([z]), np.array([theta]), self.max_step)
        z, theta = float(zs[0]), float(ths[0])
        assert math.isfinite(z) and math.isfinite(theta) and 0.0 <= z <= self.max_step
        self._from = self._position
        self._last_move = polar_to_xy(np.array(z), np.array(theta))
        self._position = self._position + self._last_move
        move = Move(z, theta, s.episode, s.slot)
        self._cache = move
        self.moves += 1
        return move
