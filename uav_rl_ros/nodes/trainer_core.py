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

"""trainer_node's logic: live transitions into replay, DPG updates, checkpoints.

Transitions (S_t, A_t, R_{t+1}, S_{t+1}, terminal) are assembled from four topics with
the learner's own state builder (``learner.agent.build_state`` over a
``features.DifferenceWindow``): /uav/rss of slot t gives S_t (and the egocentric frame
angle), the /uav/cmd_move that answers it gives A_t (the Twist inverted into the
normalised action, relative to that frame, by ``learner.logs.move_to_action``), and the
/uav/reward and /uav/rss of slot t+1 give R_{t+1} (stored as the learner stores it,
``learner.dpg.learning_reward``) and S_{t+1}. terminal is t+1 = T.

Messages of different publishers need not arrive in publish order: a move or reward
that comes after the next /uav/rss is waited for (while up to MAX_DEFERRED later
samples are held), and rewards, which come from one writer in order, are paired with
the rss samples in order and re-synchronised at every slot 0. Beyond that the stream is
trusted only while it is whole: a dropped slot, a second episode id, NaN or inf
anywhere, or a move that never came drops the rest of that episode (a warning says why)
and assembly resumes at the next slot 0. In lockstep the transitions are
exactly those the offline trainer stores for the same moves; in realtime the core
assumes that the last move heard before the next /uav/rss is the one sim_node flew.
"""

from collections import deque
import math
from pathlib import Path
import time

import numpy as np

from .common import (BadMessage, LateCopies, layout_mismatch, parse_episode_start, parse_rss,
                     RssSample)
from ..features import RATE_STATES, DifferenceWindow
from ..learner.agent import build_state, load_agent
from ..learner.checkpoint import CheckpointError, save_checkpoint
from ..learner.dpg import learning_reward
from ..learner.logs import move_to_action
from ..learner.train import CHECKPOINT, POLICY, Trainer
from ..sim import polar_to_xy, sanitize_move

__all__ = ['TrainerCore']

MAX_DEFERRED = 2
"""rss samples held while one waits for the move or reward of the slot before it."""


def _ignore(*_args):
    return None


class TrainerCore:
    """A learner.train.Trainer fed from the topics instead of its own rollouts."""

    def __init__(self, cfg, out_dir, log=None, warn=None, resume: bool = True):
        """Build the Trainer for ``cfg`` (a TrainConfig) writing to ``out_dir``.

        ``resume``: continue from ``out_dir/checkpoint.safetensors`` when it exists
        (a CheckpointError says why one does not fit ``cfg``).
        """
        self.log = log or _ignore
        self.warn = warn or _ignore
        self.trainer = Trainer(cfg, out_dir, log=self.log, show_progress=False)
        for m in self.trainer.notices:
            self.warn(m)
        self.cfg = self.trainer.cfg
        self.out = Path(out_dir)
        self.resumed = self.trainer.try_resume() if resume else False
        self.horizon = None
        self.max_step = 2.0
        self.start = np.array([10.0, 10.0])         # until a start event says otherwise
        self.area = ((0.0, 100.0), (0.0, 100.0))
        self.altitude = None                        # the step gain's, when an event says it
        self.window = DifferenceWindow(self.cfg.window)
        self._cur = None        # (episode, slot, padded state, frame angle) of the last rss
        self._action = None     # (u, (dx, dy)) answering self._cur
        self._open = None       # (S_t, A_t, S_{t+1}, terminal) waiting for R_{t+1}
        self._need_reward = False   # the reward of self._cur's slot not taken yet
        self._prev_reward = 0.0     # R of the slot before, for shaped rewards
        self._rewards = deque()     # (arrival number, R) heard and not yet taken
        self._heard = 0             # rewards heard so far
        self._waiting = None    # (rss, rewards heard) of slot t+1, before slot t's move
        self._deferred = deque()    # later (rss, rewards heard), while one is waiting
        # Slot 0's rss (and what followed it) heard before the episode's start event: the
        # two come on different topics, and a late-matched latched start arrives second.
        self._before_start = None   # [(rss, rewards heard), ...] or None
        self._before_start_move = None
        self._return = 0.0
        self._copies = {}           # (episode, slot) -> copies heard, of the last few rss
        self.late = LateCopies()
        # Counters go on from a resumed checkpoint, like its episodes and updates.
        self.transitions = int(self.trainer.progress.get('transitions', 0)) if self.resumed else 0
        self.saved_at = self.transitions
        self._updates_due = 0.0
        # The offline trainer makes updates_per_step updates per num_envs transitions.
        self.updates_per_transition = self.cfg.updates_per_step / self.cfg.num_envs
        self._t0 = time.monotonic()
        self._wall0 = self.trainer.wall_s
        # A state built from the observed rate ('robust') needs the slot's /uav/reward: its
        # state (and frame) wait for it, and so does turning a move heard meanwhile into u.
        self._rate_state = self.cfg.state in RATE_STATES
        self._early_move = None     # (z, theta) heard before the state it answers was built
        self._echoes = False        # /uav/rss carries the move flown (RSS_MOVE_OFFSET)
        self._held = None           # a start event of another episode, for its first rss
        self.announced_updates = 0      # updates of the last policy announced
        self.flying_score = None        # validation score of the policy flying (None: unknown)

    @property
    def agent(self):
        return self.trainer.agent

    @property
    def buffer(self):
        return self.trainer.buffer

    # -- inputs ---------------------------------------------------------------------------

    def on_episode(self, event: dict):
        parsed = parse_episode_start(event)
        if parsed is None:
            return
        if (parsed.episode is not None and self._cur is not None
                and parsed.episode != self._cur[0]):
            # Another episode's start in the middle of this one: it applies from that
            # episode's first rss (as in policy_node), not to this episode's last slots.
            self._held = parsed
            return
        self._apply_start(parsed)

    def _apply_start(self, parsed):
        if parsed.start is not None:
            self.start = np.array(parsed.start)    # where the UAV begins: its first probe
        elif 'start' in (bad := dict(parsed.bad)):
            self.warn('episode_start', f'/uav/episode start with a bad start '
                      f'{bad["start"]!r}; keeping {self.start.tolist()}')
        if parsed.horizon is not None:
            self.horizon = parsed.horizon
        if parsed.max_step is not None:
            self.max_step = parsed.max_step
        if parsed.area is not None:
            self.area = parsed.area                # its centre is the first probe's aim
        if parsed.altitude is not None:
            self.altitude = parsed.altitude        # the policy's step gain goes with it
        if self._before_start is not None and self.horizon is not None:
            heard, move = self._before_start, self._before_start_move
            self._before_start = self._before_start_move = None
            self._arrive(*heard[0])
            if move is not None:
                self._move(*move)
            for item in heard[1:]:
                self._arrive(*item)

    def on_rss(self, data, data_offset: int = 2, dims=()):
        try:
            s = parse_rss(data, data_offset)
        except BadMessage as exc:
            self.warn(f'rss_{exc.key}', str(exc))
            return
        mismatch = layout_mismatch(dims, s)
        if mismatch:
            self.warn('rss_dims', mismatch)
        self._copies[s.key] = self._copies.get(s.key, 0) + 1
        while len(self._copies) > 4:                # oldest first: dicts keep order
            del self._copies[next(iter(self._copies))]
        if self._before_start is not None:
            if s.key == self._before_start[0][0].key:
                return                              # a retransmission
            if len(self._before_start) <= MAX_DEFERRED:
                self._before_start.append((s, self._heard))
                return
            first = self._before_start[0][0]
            self._before_start = self._before_start_move = None
            self.warn('no_horizon', 'no /uav/episode start event heard (T unknown): '
                      f'episode {first.episode} skipped')
        self._arrive(s, self._heard)

    def _arrive(self, s: RssSample, heard: int):
        """Consume a parsed /uav/rss heard after ``heard`` rewards, in arrival order."""
        if self._waiting is not None:
            if s.key == self._waiting[0].key:
                return                              # a retransmission
            if len(self._deferred) < MAX_DEFERRED:
                self._deferred.append((s, heard))
                return
            episode, slot = self._cur[:2]
            what = 'reward' if self._need_reward else 'cmd_move'
            self._drop(f'no /uav/{what} heard for slot {slot} of episode {episode}')
        self._take(s, heard)

    def _take(self, s: RssSample, heard: int):
        """Consume one /uav/rss; ``heard``: how many rewards had come before it did."""
        if self._cur is not None and s.key == self._cur[:2]:
            return                                  # a retransmission
        if s.slot == 0:
            self._start(s, heard)
            return
        if self._cur is not None:
            episode, slot = self._cur[:2]
            if s.episode != episode or s.slot != slot + 1:
                self._drop(f'/uav/rss jumped from {(episode, slot)} to {s.key}')
                self._forget(heard)
                return
            if s.move is not None:
                self._flown(*s.move)
            if self._need_reward or self._action is None:
                # The move (from policy_node) or the reward of slot t may come after the
                # rss of slot t+1 (another publisher, or a retransmission): wait for them.
                self._waiting = (s, heard)
                return
            else:
                self._next(s)
                return
        self._forget(heard)                         # its reward is of no use

    def _flown(self, step: float, heading: float):
        """Take the move sim_node flew from the current slot, carried by the next /uav/rss.

        It is the move of that slot by its stamp, so a /uav/cmd_move that was lost, late or
        answered an earlier copy cannot be paired with the wrong slot; /uav/cmd_move is
        not used once such an rss has been heard.
        """
        self._echoes = True
        self._action = self._early_move = None
        if self._cur[3] is None:                    # its state waits for the slot's reward
            self._early_move = (step, heading)
        else:
            self._set_action(step, heading)

    def on_move(self, step: float, heading: float):
        """Take the /uav/cmd_move answering the last /uav/rss (the first one counts)."""
        if self._echoes:
            return                                  # /uav/rss carries the moves flown
        if self.late.is_late_copy(step, heading):
            return                                  # answers a copy of an earlier rss
        if self._before_start is not None:
            if self._before_start_move is None and len(self._before_start) == 1:
                self._before_start_move = (step, heading)   # answers slot 0: kept for it
            return
        self._move(step, heading)

    def _move(self, step: float, heading: float):
        if self._cur is None or self._action is not None or self._cur[1] >= self.horizon:
            return
        self.late.taken(step, heading, self._copies.get(self._cur[:2], 1))
        if self._cur[3] is None:                    # its state waits for the slot's reward
            self._early_move = (step, heading)
            return
        self._set_action(step, heading)

    def _set_action(self, step: float, heading: float):
        z, th = sanitize_move(np.array([step], float), np.array([heading], float),
                              self.max_step)
        u = move_to_action(z, th, np.array([self._cur[3]]), self.cfg.action, self.max_step)
        self._action = (u[0], polar_to_xy(z, th)[0])
        self._resume()

    def on_reward(self, reward: float):
        """Take a /uav/reward R_t: it belongs to slot t, whose /uav/rss comes next (or came).

        Rewards come from one writer, in order: they are paired with the rss samples in
        order, and at each slot 0 the pairing starts over from the newest reward heard
        before that rss (R_0), so one lost or extra reward never shifts a whole run.
        """
        r = float(reward)
        self._heard += 1
        if not math.isfinite(r):
            self._drop(f'non-finite /uav/reward {r!r}')
            return
        if r < 0:
            # No sum rate is negative; stored, log_diff would make it a -270 reward.
            self._drop(f'negative /uav/reward {r!r} (a sum rate is >= 0)')
            return
        self._rewards.append((self._heard - 1, r))
        if self._cur is not None and self._need_reward:
            self._assign(self._rewards.popleft()[1])
            self._resume()

    # -- assembly -------------------------------------------------------------------------

    def _state(self):
        s, frame = build_state(self.window, self.cfg, self.horizon, self.max_step,
                               self.start, self.area, self.altitude)
        s = np.asarray(s, np.float32)
        dim = self.trainer.state_dim
        if s.shape[1] > dim:
            return None, None
        if s.shape[1] < dim:   # the paper state of a smaller K, padded as in training
            s = np.pad(s, ((0, 0), (0, dim - s.shape[1])))
        return s[0], float(frame[0])

    def _take_reward(self):
        self._need_reward = True
        if self._rewards:
            self._assign(self._rewards.popleft()[1])

    def _forget(self, heard: int):
        """Drop the rewards that came before the ``heard``-th one."""
        while self._rewards and self._rewards[0][0] < heard:
            self._rewards.popleft()

    def _resume(self):
        """Take the waiting rss once the move and reward of the slot before are in."""
        if self._waiting is None or self._need_reward or self._action is None:
            return
        (s, _), self._waiting = self._waiting, None
        self._next(s)
        self._replay()

    def _replay(self):
        """Take the deferred rss samples, in order, until one has to wait again."""
        while self._deferred and self._waiting is None:
            self._take(*self._deferred.popleft())

    def _start(self, s: RssSample, heard: int):
        if self._held is not None and self._held.episode == s.episode:
            held, self._held = self._held, None
            self._apply_start(held)
        self._cur = self._action = self._open = None
        self._need_reward = False
        # R_0 is the newest reward heard before this rss; older ones are leftovers.
        before = [item for item in self._rewards if item[0] < heard]
        self._forget(heard)
        if before:
            self._rewards.appendleft(before[-1])
        bad = s.unusable
        if bad:
            self.warn(bad[0], f'/uav/rss {s.key} {bad[1]}: episode skipped')
            return
        if self.horizon is None:
            # Wait for it (on_episode takes this rss again), up to MAX_DEFERRED more rss.
            self._before_start = [(s, heard)]
            return
        self.window.reset(s.rss_dbw[None, :])
        state, frame = (None, None) if self._rate_state else self._state()
        if state is None and not self._rate_state:
            self.warn('rss_users', f'{s.num_users} users do not fit a network built for '
                      f'state size {self.trainer.state_dim}: episode skipped')
            return
        self._early_move = None
        self._cur = (s.episode, s.slot, state, frame)
        self._return = 0.0
        self._prev_reward = 0.0
        self._take_reward()     # R_0, measured at q_0: the base of shaped rewards

    def _drop(self, why: str):
        if self._cur is not None:
            self.warn('transition_drop', f'{why}: rest of episode {self._cur[0]} not used')
        self._cur = self._action = self._open = self._waiting = None
        self._need_reward = False
        self._replay()             # what came after the gap: the next episode, perhaps

    def _next(self, s: RssSample):
        bad = s.unusable
        if bad:
            self._drop(f'/uav/rss {s.key} {bad[1]}')
            return
        if s.num_users != self.window.num_users:
            self._drop(f'/uav/rss {s.key} has {s.num_users} users, not '
                       f'{self.window.num_users}')
            return
        u, move_xy = self._action
        self.window.push(s.rss_dbw[None, :], move_xy[None, :])
        state2, frame2 = (None, None) if self._rate_state else self._state()
        terminal = float(s.slot >= self.horizon)
        self._open = (self._cur[2], u, state2, terminal)
        self._cur = (s.episode, s.slot, state2, frame2)
        self._action = None
        self._take_reward()

    def _assign(self, r: float):
        """R of the current slot: the base at slot 0, else completes the open transition."""
        self._need_reward = False
        if self._rate_state and self._cur is not None and self._cur[2] is None:
            # The rate-built state of this slot, now that its reward is in.
            self.window.add_rate(np.array([r]))
            state, frame = self._state()
            self._cur = self._cur[:2] + (state, frame)
            if self._open is not None:
                self._open = self._open[:2] + (state,) + self._open[3:]
            if self._early_move is not None:
                move, self._early_move = self._early_move, None
                self._finish_reward(r)
                if self._cur is not None:
                    self._set_action(*move)
                return
        self._finish_reward(r)

    def _finish_reward(self, r: float):
        if self._open is None:
            self._prev_reward = r
            return
        state, u, state2, terminal = self._open
        self._open = None
        stored = learning_reward(self.cfg, np.array([r]), np.array([self._prev_reward]))
        self.buffer.add(state[None], u[None], stored, state2[None], np.array([terminal]))
        self.transitions += 1
        self._return += r
        self._prev_reward = r
        if terminal:
            self.trainer.episodes += 1
            self._cur = None
        self._learn()

    def _learn(self):
        cfg = self.cfg
        if len(self.buffer) < cfg.learning_starts:
            return
        self._updates_due += self.updates_per_transition
        while self._updates_due >= 1.0:
            self.agent.update(self.buffer.sample(cfg.batch_size))
            self._updates_due -= 1.0

    # -- checkpoints ----------------------------------------------------------------------

    @property
    def unsaved(self) -> int:
        """Transitions taken since the last checkpoint."""
        return self.transitions - self.saved_at

    def worth_announcing(self, flying=None) -> str | None:
        """None if the policy just saved should replace the one flying, else why not.

        A policy is announced only once it has learned something since the last one
        (more updates), and, where the config's validation can score it, only if its
        validation score is no worse than that of the policy flying: the last one
        announced, or at first ``flying`` (a policy spec for ``policy_registry``, e.g.
        ``'dpg'`` for the shipped default; None = no comparison).
        """
        updates = self.agent.updates
        if updates <= self.announced_updates:
            return (f'not announced: no updates since the last policy announced '
                    f'({updates} updates; learning starts after '
                    f'{self.cfg.learning_starts} transitions)')
        tr = self.trainer
        tr.validate()
        score = tr.val_score
        if math.isfinite(score):
            if self.flying_score is None and flying is not None:
                self.flying_score = self._score_of(flying)
            bar = self.flying_score
            if bar is not None and math.isfinite(bar) and score < bar:
                return (f'not announced: validation score {score:.6g} is below that of '
                        f'the policy flying ({bar:.6g})')
            self.flying_score = score
        self.announced_updates = updates
        return None

    def _score_of(self, spec: str) -> float:
        """Return the validation score (as Trainer.validate computes it) of policy ``spec``."""
        from ..evaluate import rollout
        from ..learner.train import VAL_SEED
        from ..policy_registry import make_policy, PolicySpecError

        tr = self.trainer
        ratios = []
        for scn, (users, opt, _) in zip(tr.val_scns, tr.validation_set()):
            try:
                policy = make_policy(spec, scn)
            except (PolicySpecError, ValueError):
                return float('nan')
            ratios.append(rollout(policy, scn, users, VAL_SEED).returns / opt)
        return tr.selection_score(ratios)

    def _progress(self) -> dict:
        tr = self.trainer
        tr.wall_s = self._wall0 + time.monotonic() - self._t0
        return {'episodes': tr.episodes, 'updates': self.agent.updates, 'wall_s': tr.wall_s,
                'batches': tr.batches, 'transitions': self.transitions, 'source': 'trainer_node'}

    def checkpoint(self) -> Path:
        """Write checkpoint.safetensors (full, to resume from) atomically; return its path.

        policy.safetensors, the file policy_node flies, is written by `publish_policy` only,
        when a policy is announced: rewritten at every checkpoint, it handed a policy that
        validation had refused to any policy_node that loaded it later (a restart, a late
        joiner reading the latched topic).
        """
        self.out.mkdir(parents=True, exist_ok=True)
        save_checkpoint(self.out / CHECKPOINT, self.agent, self._progress(), full=True)
        self.saved_at = self.transitions
        return (self.out / CHECKPOINT).resolve()

    def publish_policy(self) -> Path:
        """Write policy.safetensors (the actor, to fly) atomically; return its absolute path."""
        self.out.mkdir(parents=True, exist_ok=True)
        save_checkpoint(self.out / POLICY, self.agent, self._progress(), full=False)
        return (self.out / POLICY).resolve()

    def announce_candidate(self, flying=None) -> tuple[Path | None, str | None]:
        """Write policy.safetensors if the agent is worth announcing: (its path, None).

        Else (None, why not). A failed write (OSError, raised) leaves the bar as it was: a
        policy that was never flown must not become the one later candidates have to beat.
        """
        bar = (self.flying_score, self.announced_updates)
        why_not = self.worth_announcing(flying)
        if why_not:
            return None, why_not
        try:
            return self.publish_policy(), None
        except OSError:
            self.flying_score, self.announced_updates = bar
            raise

    def resumed_policy(self, flying=None) -> tuple[Path | None, str | None]:
        """Return (the policy file of a resumed run to announce, or None; why not, or None).

        The file holds the last policy that run announced, but the bar is checked again: the
        run may have been started with another ``flying`` policy. Sets the bar that later
        candidates must meet: the file's score where it is announced, else the flying one's.
        """
        path = self.out / POLICY
        if not (self.resumed and path.is_file()):
            return None, None
        try:
            updates = int(load_agent(path)[1].get('updates', 0))
        except (CheckpointError, OSError, ValueError) as exc:
            return None, f'not announced: {path} of the resumed run cannot be read ({exc})'
        score = self._score_of(f'dpg:{path}')
        bar = self._score_of(flying) if flying is not None else None
        # As worth_announcing: compared where the validation can score it.
        if math.isfinite(score) and bar is not None and math.isfinite(bar) and score < bar:
            self.flying_score = bar
            return None, (f'not announced: {path} of the resumed run scores {score:.6g} on '
                          f'validation, below the policy flying ({bar:.6g})')
        self.flying_score = score if math.isfinite(score) else None
        self.announced_updates = updates
        return path.resolve(), None
