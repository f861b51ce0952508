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

"""The agent's view: the L-step difference window and the state vectors built from it.

Everything here is computed from what the UAV measures (per-user RSS in dBW) and
what it commanded (its own moves) -- never from positions of users or the channel's
parameters. The same code runs batched in training and evaluation and with N = 1 in
policy_node, so a policy sees identical inputs everywhere.

Three states:
- 'paper' (Section III-A): S_t = {De_t, ..., De_{t-L+1}}, the per-user temporal RSS
  differences of the last L slots, shape (L, K). `rss_unit` picks linear power (the
  paper's e_t) or dB.
- 'pooled': for each of the last L slots, the change of the total
  received power in dB and the spread of the per-user changes, with the UAV's own
  moves; plus a least-squares estimate of the direction of steepest ascent of the
  total received power, the time left and the UAV's own position. It is invariant to
  user order and to unknown powers and gains, and has the same size for any K.
- 'pooled_best' (our default): 'pooled' plus a memory of the best total power heard
  since the users last moved and where it was heard (the gap to it in dB and the way
  back to it in the egocentric frame). The window alone forgets a peak L slots after passing it, so a
  policy could not tell "hovering at the peak" from "hovering anywhere"; with the memory
  it can come back to the peak and stay there.
"""
from __future__ import annotations

import numpy as np

JUMP_DB = 3.0           # a total-power change larger than any 2 m move can cause: the users moved
DB_SCALE = 4.0          # total-power changes are ~0.01-0.3 dB per 2 m move
POS_SCALE = 100.0       # metres, the paper's area side
BEST_GAP_DB = 3.0       # 'pooled_best': gaps to the best total power are clipped here
BEST_STEPS = 5.0        # 'pooled_best': the way back to the best point is clipped to this many V


def total_power_db(rss_dbw: np.ndarray) -> np.ndarray:
    """10 log10(sum_k e_k) from per-user dBW, computed stably (log-sum-exp)."""
    m = rss_dbw.max(axis=-1, keepdims=True)
    return (m + 10.0 * np.log10(np.sum(10.0 ** ((rss_dbw - m) / 10.0), axis=-1, keepdims=True)))[..., 0]


class DifferenceWindow:
    """Batched ring of the last L RSS differences and moves (zero-padded at the start)."""

    def __init__(self, window: int, num_envs: int = 1, num_users: int | None = None, jump_db: float = JUMP_DB):
        self.window = window
        self.jump_db = jump_db
        self.num_envs = num_envs
        self.num_users = num_users
        self.slot = 0

    def reset(self, rss_dbw: np.ndarray) -> None:
        """Start of an episode: slot 0, measured at q_0 before any move."""
        n, k = rss_dbw.shape
        self.num_envs, self.num_users = n, k
        L = self.window
        self.rss = rss_dbw.astype(float).copy()
        self.total = total_power_db(rss_dbw)
        self.d_rss_db = np.zeros((n, L, k))        # newest first
        self.d_rss_lin = np.zeros((n, L, k))
        self.d_total = np.zeros((n, L))
        self.moves = np.zeros((n, L, 2))           # (dx, dy) flown, metres, aligned with d_*
        # Dead-reckoned positions and total powers for the least-squares gradient (L+1 points).
        self.pos_hist = np.zeros((n, L + 1, 2))
        self.tot_hist = np.repeat(self.total[:, None], L + 1, axis=1)
        self.count = np.ones(n, int)               # valid points in the history, per episode
        self.position = np.zeros((n, 2))
        self.best_total = self.total.copy()        # the peak heard since the users last moved
        self.best_pos = np.zeros((n, 2))
        self.slot = 0

    def push(self, rss_dbw: np.ndarray, move_xy: np.ndarray) -> None:
        """Slot t: the RSS after the move `move_xy` (metres) that the UAV flew."""
        total = total_power_db(rss_dbw)
        self.d_rss_db = np.roll(self.d_rss_db, 1, axis=1)
        self.d_rss_lin = np.roll(self.d_rss_lin, 1, axis=1)
        self.d_total = np.roll(self.d_total, 1, axis=1)
        self.moves = np.roll(self.moves, 1, axis=1)
        self.d_rss_db[:, 0] = rss_dbw - self.rss
        self.d_rss_lin[:, 0] = 10.0 ** (rss_dbw / 10.0) - 10.0 ** (self.rss / 10.0)
        self.d_total[:, 0] = total - self.total
        self.moves[:, 0] = move_xy
        self.position = self.position + move_xy
        self.pos_hist = np.roll(self.pos_hist, 1, axis=1)
        self.tot_hist = np.roll(self.tot_hist, 1, axis=1)
        self.pos_hist[:, 0] = self.position
        self.tot_hist[:, 0] = total
        # A change no V-metre move can cause means the users moved: fit only what came after.
        jumped = np.abs(total - self.total) > self.jump_db
        self.count = np.where(jumped, 1, np.minimum(self.count + 1, self.window + 1))
        better = jumped | (total > self.best_total)
        self.best_total = np.where(better, total, self.best_total)
        self.best_pos = np.where(better[:, None], self.position, self.best_pos)
        self.rss, self.total = rss_dbw.astype(float).copy(), total
        self.slot += 1

    # ------------------------------------------------------------------ states

    def paper_state(self, rss_unit: str = "linear", scale: float = 1.0) -> np.ndarray:
        """(N, L*K): the paper's S_t, newest slot first."""
        d = self.d_rss_lin if rss_unit == "linear" else self.d_rss_db
        return (d * scale).reshape(self.num_envs, -1)

    def ls_gradient(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Least-squares fit of the total power over the last L+1 positions.

        Returns (gradient dB/m (N, 2), collinearity in [0, 1] (N,), valid (N,) bool): with
        fewer than 3 points, or points on a line, the fit only knows the along-track part.
        """
        w = (np.arange(self.window + 1)[None, :] < self.count[:, None]).astype(float)   # (N, L+1)
        cnt = w.sum(axis=1, keepdims=True)
        p, y = self.pos_hist, self.tot_hist
        pc = (p - (w[..., None] * p).sum(1, keepdims=True) / cnt[..., None]) * w[..., None]
        yc = (y - (w * y).sum(1, keepdims=True) / cnt) * w
        scatter = np.einsum("nmi,nmj->nij", pc, pc)
        # Ridge relative to the scatter's size, so the 2x2 system stays regular at any scale.
        ridge = (1e-3 + 1e-9 * np.trace(scatter, axis1=1, axis2=2))[:, None, None] * np.eye(2)
        g = np.linalg.solve(scatter + ridge, np.einsum("nmi,nm->ni", pc, yc)[..., None])[..., 0]
        ev = np.linalg.eigvalsh(scatter)
        collinear = 1.0 - ev[:, 0] / np.maximum(ev[:, 1], 1e-9)
        valid = (self.count >= 3) & (ev[:, 1] > 1e-6)
        g = np.where(valid[:, None], g, 0.0)
        return g, np.where(valid, collinear, 1.0), valid

    def frame_angle(self, g: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """The egocentric frame: the fitted ascent direction, else the last move, else +x."""
        last = self.moves[:, 0]
        ang = np.where(np.linalg.norm(last, axis=-1) > 1e-9, np.arctan2(last[:, 1], last[:, 0]), 0.0)
        return np.where(valid & (np.linalg.norm(g, axis=-1) > 1e-9), np.arctan2(g[:, 1], g[:, 0]), ang)

    def pooled_state(self, horizon: int, max_step: float, best: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """((N, 4L + 8) state, or 4L + 11 with `best`, (N,) frame angle): the K-invariant, egocentric state.

        Vectors (moves, position) are rotated into the frame of the fitted ascent direction,
        and the policy's action is read in that frame too (see `networks.to_move`), so
        "keep climbing" is the same output wherever the users are.
        """
        n = self.num_envs
        g, collinear, valid = self.ls_gradient()
        phi = self.frame_angle(g, valid)
        c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]

        def rot(v):  # world -> frame, v (N, ..., 2)
            x, y = v[..., 0], v[..., 1]
            cc = c.reshape((n,) + (1,) * (x.ndim - 1))
            ss = s.reshape((n,) + (1,) * (x.ndim - 1))
            return np.stack([cc * x + ss * y, -ss * x + cc * y], -1)

        gnorm = np.linalg.norm(g, axis=-1)
        parts = [
            self.d_total * DB_SCALE,
            self.d_rss_db.std(axis=-1) * DB_SCALE,
            (rot(self.moves) / max_step).reshape(n, -1),
            (np.log10(np.maximum(gnorm, 1e-4)) + 2.0)[:, None],
            collinear[:, None],
            valid[:, None].astype(float),
            np.full((n, 1), 1.0 - self.slot / horizon),
            rot(self.position) / POS_SCALE,
            c, s,
        ]
        if best:
            gap = np.clip(self.total - self.best_total, -BEST_GAP_DB, 0.0)
            back = np.clip(rot(self.best_pos - self.position) / max_step, -BEST_STEPS, BEST_STEPS)
            parts += [(gap * DB_SCALE)[:, None], back]
        return np.concatenate(parts, axis=1), phi

    def state(self, kind: str, horizon: int, max_step: float, rss_unit: str = "linear",
              scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Any of STATES with its frame angle (zero for 'paper', which has no egocentric frame)."""
        if kind == "paper":
            return self.paper_state(rss_unit, scale), np.zeros(self.num_envs)
        return self.pooled_state(horizon, max_step, best=kind == "pooled_best")


STATES = ("paper", "pooled", "pooled_best")


def state_dim(kind: str, window: int, num_users: int) -> int:
    if kind == "paper":
        return window * num_users
    return 4 * window + 8 + (3 if kind == "pooled_best" else 0)
