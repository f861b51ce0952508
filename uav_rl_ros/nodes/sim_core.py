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

"""sim_node's logic: the hidden truth and the episode loop, without middleware.

The users of a run are drawn exactly as :func:`uav_rl_ros.evaluate.eval_users` draws
them and the channel generator is seeded exactly as :func:`uav_rl_ros.evaluate.rollout`
seeds its simulator, so a lockstep run of ``episodes = N, seed = S`` flies the episodes
of ``uav-rl eval --episodes N --seed S`` and, given the same moves, earns the same J.
With ``episodes = 0`` (run forever) the users come in blocks of :data:`BLOCK` episodes;
block 0 is ``eval_users(scenario, BLOCK, seed)`` and block b > 0 uses
:func:`block_seed` ``(seed, b)``. Where the channel is drawn per episode (correlated
shadowing, realised LoS) each truth names that draw (``draw``: seed, episodes, index), so
a replay can rebuild the episode's large-scale channel, which the users' draw holds and
the truth's arrays do not.

A deterministic channel (the paper's) is simulated with one environment. A random one
(shadowing, fading, RSS noise) is simulated with the whole block in the batch, the
other rows hovering, because the batched draws are what ``rollout`` makes: row i of each
slot's draw is what episode i meets there.

The core answers each call with a list of :class:`Event` in publish order; sim_node
turns each into messages.
"""

from collections import deque
from dataclasses import dataclass, field
import json
import math

import numpy as np

from ..evaluate import block_seed, channel_seed, eval_users
from ..scenarios import Scenario, UserDraw
from ..sim import BatchedSim, sanitize_move

__all__ = ['BLOCK', 'Event', 'Slot', 'SimCore', 'block_seed', 'channel_seed']

BLOCK = 100
"""Episodes drawn at once when a run has no episode limit."""
RETURNS_KEPT = 10_000
"""Episode returns SimCore remembers: all of a run up to this many, else the latest."""


@dataclass(frozen=True)
class Slot:
    """What the UAV measures in slot t of an episode, plus its true position for viewers."""

    episode: int
    slot: int
    index: int
    """Slots produced since the core was made (0, 1, ...): the lockstep clock."""
    reward: float
    """R_t, the observed sum rate in bit/s/Hz (R_0 at q_0 is observed, not part of J)."""
    position: tuple
    """q_t (x, y), metres."""
    rss_dbw: list = field(repr=False)
    """Per-user RSS in dBW, K floats."""
    move: tuple = (0.0, 0.0)
    """(z, theta) flown from q_{t-1} to q_t, as check_move made it ((0, 0) at slot 0)."""


@dataclass(frozen=True)
class Event:
    """One thing to publish: kind 'episode' | 'truth' | 'markers' | 'slot'.

    Payloads: the event dict, the truth as JSON text, the users (K, 2), a Slot.
    """

    kind: str
    payload: object


class SimCore:
    """Episodes of one scenario, stepped one move at a time."""

    def __init__(self, scenario: Scenario, seed: int = 0, episodes: int = 0,
                 users: UserDraw | None = None):
        """``users``: fly these episodes instead of the seeded draw (replays, tests)."""
        if episodes < 0 or seed < 0:
            raise ValueError('episodes and seed must be >= 0')
        self.scenario = scenario
        self.seed = int(seed)
        self.episodes = int(episodes) if users is None else int(users.powers.shape[0])
        self._given = users
        self.episode = -1
        """Id of the current (or last) episode; -1 before the first."""
        self.returns: deque[float] = deque(maxlen=RETURNS_KEPT)
        """J of the latest episodes (an endless run keeps the last RETURNS_KEPT)."""
        self.completed = 0
        self.return_sum = 0.0
        self.in_episode = False
        self._index = 0
        self._block = -1
        self._users: UserDraw | None = None
        self._sim: BatchedSim | None = None
        self._row = 0
        self._return = 0.0
        self._last_slot: Slot | None = None

    # -- state ----------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        """Tell whether ``episodes`` episodes are done (never for an endless run)."""
        return self.episodes > 0 and self.completed >= self.episodes

    @property
    def slot(self) -> int:
        """Count the moves made so far in the current episode: t."""
        return self._sim.t if self._sim is not None else 0

    @property
    def current(self) -> Slot | None:
        """Return the last slot produced (what a retransmission repeats)."""
        return self._last_slot

    def user_positions(self) -> np.ndarray:
        """(K, 2) users at the current slot: the truth."""
        return self._sim.user_positions()[self._row]

    def check_move(self, step: float, heading: float):
        """(z, theta, problem): the move as the simulator will fly it, and what was wrong.

        A non-finite z or theta is a hover; z outside [0, V] is clipped. ``problem`` is
        None for a valid move, else a short text for a warning.
        """
        v = self.scenario.max_step
        z, th = sanitize_move(np.array([step], float), np.array([heading], float), v)
        z, th = float(z[0]), float(th[0])
        problem = None
        if not (math.isfinite(step) and math.isfinite(heading)):
            problem = f'non-finite move (z={step!r}, theta={heading!r}): hovering'
        elif z != step:
            problem = f'step z={step!r} m outside [0, {v:g}]: clipped to {z:g}'
        return z, th, problem

    # -- episodes -------------------------------------------------------------------------

    def _draw_block(self, block: int):
        n = self.episodes if self.episodes > 0 else BLOCK
        s = block_seed(self.seed, block)
        given = self._given
        self._users = given if given is not None else eval_users(self.scenario, n, s)
        self._block_channel_seed = channel_seed(s)
        # Only a channel drawn per episode needs it: the paper's truth stays as it was.
        named = given is None and self.scenario.channel.needs_episode_draw
        self._block_draw = {'seed': s, 'episodes': n} if named else None
        self._block = block

    def begin_episode(self) -> list:
        """Start the next episode: its start event, truth, markers and slot 0."""
        if self.finished:
            return []
        e = self.episode + 1
        per_block = self.episodes if self.episodes > 0 else BLOCK
        block, i = divmod(e, per_block)
        if block != self._block:
            self._draw_block(block)
        scn = self.scenario
        if scn.channel.is_deterministic:
            users = self._users.select(slice(i, i + 1))
            self._sim = BatchedSim(scn, 1, seed=self._block_channel_seed, users=users)
            self._row = 0
        else:
            self._sim = BatchedSim(scn, per_block, seed=self._block_channel_seed,
                                   users=self._users)
            self._row = i
        obs = self._sim.reset()
        self.episode = e
        self.in_episode = True
        self._return = 0.0
        k = scn.num_users
        q0 = [float(v) for v in self._sim.start[self._row]]
        start = {'event': 'start', 'episode': e, 'slot': 0, 'horizon': scn.horizon,
                 'num_users': k, 'max_step': scn.max_step, 'start': q0,
                 'area': [[float(v) for v in axis] for axis in scn.area],
                 'altitude': float(scn.channel.altitude)}
        row = self._row
        draw = None if self._block_draw is None else {**self._block_draw, 'index': i}
        truth = self._truth_json(e, self._users.tracks[i], self._users.powers[i], q0, draw)
        events = [Event('episode', start), Event('truth', truth),
                  Event('markers', self.user_positions().copy())]
        events.append(Event('slot', self._slot(obs.rss_dbw[row], obs.reward[row])))
        return events

    def _truth_json(self, episode: int, tracks: np.ndarray, powers: np.ndarray, start,
                    draw: dict | None = None) -> str:
        """Encode the /sim/truth JSON of an episode: users (T+1, K, 2), powers, scenario.

        ``draw`` {seed, episodes, index}: the episode is episode ``index`` of
        ``eval_users(scenario, episodes, seed)``, which also holds its large-scale channel
        (shadowing fields, LoS draws), so a replay can rebuild that channel exactly. None
        (not written) for users handed to the core and for a channel with nothing drawn.

        Exactly ``json.dumps`` of the dict, but each distinct slot of the track is encoded
        once: static users repeat one slot T+1 times, and at K = 500 encoding every slot
        anew would stall the loop for tens of milliseconds.
        """
        scn = self.scenario
        head = {'episode': episode, 'scenario': scn.to_dict(),
                'channel': scn.to_dict()['channel'], 'start': list(start)}
        if draw is not None:
            head['draw'] = draw
        encoded, parts = {}, []
        for slot in tracks:
            key = slot.tobytes()
            if key not in encoded:
                encoded[key] = json.dumps(slot.tolist())
            parts.append(encoded[key])
        text = json.dumps(head)[:-1]
        return (f'{text}, "users": [{", ".join(parts)}], '
                f'"powers": {json.dumps(powers.tolist())}}}')

    def _slot(self, rss_row, reward, move=(0.0, 0.0)) -> Slot:
        q = self._sim.q[self._row]
        s = Slot(self.episode, self._sim.t, self._index,
                 float(reward), (float(q[0]), float(q[1])),
                 [float(v) for v in rss_row], (float(move[0]), float(move[1])))
        self._index += 1
        self._last_slot = s
        return s

    def step(self, step: float, heading: float, next_episode: bool = True) -> list:
        """Fly one move in the current episode; return the events of the new slot.

        After slot T come the end event and, unless ``next_episode`` is False or the run
        is finished, the next episode's :meth:`begin_episode` events.
        """
        if not self.in_episode:
            raise RuntimeError('no episode in progress')
        z, th, _ = self.check_move(step, heading)
        sim = self._sim
        before = sim.user_positions()[self._row].copy()
        zs = np.zeros(sim.num_envs)
        ths = np.zeros(sim.num_envs)
        zs[self._row], ths[self._row] = z, th
        obs = sim.step(zs, ths)
        reward = float(obs.reward[self._row])
        self._return += float(sim.true_rate[self._row])   # J counts the large-scale rate
        events = []
        users = sim.user_positions()[self._row]
        if not np.array_equal(users, before):
            events.append(Event('markers', users.copy()))
        events.append(Event('slot', self._slot(obs.rss_dbw[self._row], reward, (z, th))))
        if sim.done:
            self.in_episode = False
            self.returns.append(self._return)
            self.completed += 1
            self.return_sum += self._return
            events.append(Event('episode', {'event': 'end', 'episode': self.episode,
                                            'slot': sim.t, 'horizon': sim.horizon,
                                            'return': self._return}))
            if next_episode:
                events.extend(self.begin_episode())
        return events
