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

"""An RSS map of one episode: the total received power over the area (`uav-rl figures`).

Drawn for a non-default channel so the reader sees what the UAV flies through: left the
paper's path loss alone, right the episode's large-scale channel (correlated shadowing and
the realised LoS state), each with the users and the start marked.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from . import channel
from .channel import ChannelParams
from .evaluate import eval_users
from .scenarios import Scenario, load_scenario

MAP_CHANNEL = {"shadowing_model": "correlated", "shadowing_std_db": 8.0, "decorrelation_m": 20.0,
               "los_model": "realised", "los_environment": "urban"}
"""The channel of the figure: 8 dB correlated shadowing at D = 20 m and the urban realised LoS."""


def total_power_map(scn: Scenario, users, episode: int = 0, step_m: float = 1.0):
    """(xs, ys, dBW (ny, nx)): the large-scale total received power at every grid point, slot 0."""
    xs, ys, _ = channel.area_grid(scn.area, step_m)     # coarser on a large area
    q = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    draw = None if users.channel is None else users.channel.select(slice(episode, episode + 1))
    total = channel.grid_gain_reduce(q, users.tracks[episode, 0], users.powers[episode],
                                     scn.channel, draw, lambda g: g.sum(-1))
    return xs, ys, channel.to_dbw(total).reshape(len(ys), len(xs))


def _channel_title(ch: ChannelParams) -> str:
    """Describe what the large-scale map adds to path loss (fading and noise are not on it)."""
    parts = []
    if ch.shadowing_std_db > 0:
        parts.append(f"{ch.shadowing_std_db:g} dB correlated shadowing, "
                     f"D = {ch.decorrelation_m:g} m" if ch.correlated_shadowing else
                     f"{ch.shadowing_std_db:g} dB i.i.d. shadowing (per slot: not on the map)")
    if ch.los_model != "none":
        parts.append(f"{ch.los_environment} {ch.los_model} LoS")
    return ", ".join(parts) or "its large-scale channel: path loss only"


def rss_map_figure(path, scenario: str | Scenario = "heterogeneous", seed: int = 1,
                   channel_params: dict | None = None, step_m: float = 1.0) -> Path:
    """Two panels of one seeded episode: path loss only, and the episode's large-scale channel.

    One panel where that channel is path loss only.
    """
    from .plots import _save, plt

    base = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    scn = replace(base, channel=replace(
        base.channel, **(MAP_CHANNEL if channel_params is None else channel_params)))
    users = eval_users(scn, 1, seed)
    plain = replace(scn, channel=ChannelParams(altitude=scn.channel.altitude,
                                               path_loss_exponent=scn.channel.path_loss_exponent,
                                               ref_gain_db=scn.channel.ref_gain_db))
    ch = scn.channel
    # Nothing on the map beyond path loss: one panel, not the same one twice.
    maps = ([total_power_map(scn, users, step_m=step_m)] if ch.is_paper_large_scale else
            [total_power_map(plain, users, step_m=step_m),
             total_power_map(scn, users, step_m=step_m)])
    lo = min(m[2].min() for m in maps)
    hi = max(m[2].max() for m in maps)
    (x0, x1), (y0, y1) = scn.area
    wide = (x1 - x0) / (y1 - y0)
    # A long, thin area drawn to scale side by side is two slivers: stack the panels, and
    # beyond 8:1 (or 1:8) stretch the short side (said on its axis).
    stretched = not 1 / 8 <= wide <= 8
    n = len(maps)
    if wide > 2:
        tall = 6.4 if stretched else 1.2 + n * (0.45 + 8.5 / wide)    # panels of 8.5 in
        fig, axes = plt.subplots(n, 1, figsize=(10.5, tall / (2 if stretched and n == 1 else 1)),
                                 dpi=110, sharex=True, layout="constrained", squeeze=False)
    else:
        fig, axes = plt.subplots(1, n, figsize=(10.5 if n == 2 else 6.0, 4.8), dpi=110,
                                 sharey=True, layout="constrained", squeeze=False)
    axes = list(axes.ravel())
    iid = (f"\n(its {ch.shadowing_std_db:g} dB i.i.d. shadowing is per slot, not on the map)"
           if ch.shadowing_std_db > 0 else "")
    titles = ([f"path loss only: the episode's large-scale channel{iid}"] if n == 1
              else ["path loss only (the paper)", _channel_title(ch)])
    for ax, (xs, ys, db), title in zip(axes, maps, titles):
        im = ax.pcolormesh(xs, ys, db, shading="auto", cmap="viridis", vmin=lo, vmax=hi)
        w = users.tracks[0, 0]
        ax.scatter(w[:, 0], w[:, 1], marker="^", s=30, c="tab:red", edgecolors="white", lw=0.5,
                   label="users")
        ax.plot(*users.start_points(scn)[0], marker="o", ms=8, mfc="white", mec="k", ls="",
                label="start $q_0$")
        ax.set_aspect("auto" if stretched else "equal")
        ax.set_title(title, fontsize=9)
    short = "y" if wide > 1 else "x"
    for ax in (axes[1:] if wide > 2 else axes):
        ax.set_xlabel("x (m)" + (", stretched" if stretched and short == "x" else ""))
    for ax in (axes if wide > 2 else axes[:1]):
        ax.set_ylabel("y (m)" + (", stretched" if stretched and short == "y" else ""))
    axes[0].legend(fontsize=7.5, loc="best", framealpha=0.7)
    fig.colorbar(im, ax=axes, label=f"total received power at H = {ch.altitude:g} m (dBW)",
                 shrink=0.85)
    fig.suptitle(f"RSS map of one episode: {base.name}, seed {seed}", fontsize=10)
    return _save(fig, path)
