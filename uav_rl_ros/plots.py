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

"""Paper-style figures: trajectories against the SCA optimum, sum rate, learning curve.

Trajectories against the optimum are Figs. 3-5; the sum rate is per slot. matplotlib with
the Agg backend: no screen needed.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STYLE = {"optimal": dict(color="k", ls="--", lw=1.6), "dpg": dict(color="tab:blue", lw=1.8),
         "es": dict(color="tab:orange", lw=1.4),
         # dotted: on clean maps it flies almost on dpg's line (dpg starts from its move)
         "es_filtered": dict(color="tab:purple", ls=":", lw=1.6),
         "oracle": dict(color="tab:green", lw=1.2),
         "hover": dict(color="tab:gray", lw=1.0), "random": dict(color="tab:gray", lw=0.8)}


MIN_MARGIN_SPAN = 1e-5
"""Half the smallest y-range of the margin figure: a validation margin below it is a tie."""


def _style(name: str) -> dict:
    return STYLE.get(name.split(":")[0], dict(lw=1.4))


def trajectory_figure(path, title: str, trajectories: dict, users: np.ndarray, start, area,
                      returns: dict | None = None, switch_slot: int | None = None) -> Path:
    """trajectories: name -> (T+1, 2); users: (T+1, K, 2) track (two groups drawn if they move)."""
    first, last = users[0], users[-1]
    moved = not np.allclose(first, last)
    # The flight area, widened to what is drawn (a scenario with bounds: false may start or
    # fly outside it).
    pts = np.concatenate([np.asarray(q, float).reshape(-1, 2) for q in trajectories.values()]
                         + [np.asarray(start, float).reshape(1, 2), first, last])
    pts = pts[np.isfinite(pts).all(axis=1)]
    limits = []
    for axis, (lo, hi) in ((0, area[0]), (1, area[1])):
        a, b = min(lo, pts[:, axis].min()), max(hi, pts[:, axis].max())
        pad = 0.02 * (b - a) if (a < lo or b > hi) else 0.0
        limits.append((a - pad, b + pad))
    # A long area keeps its aspect (equal axes) on a canvas of its shape, legend outside it:
    # on the square canvas a 300 x 50 m corridor was a strip under its own legend.
    ratio = (limits[0][1] - limits[0][0]) / max(limits[1][1] - limits[1][0], 1e-9)
    if ratio > ELONGATED:
        figsize, legend = (8.0, min(5.4, max(3.2, 8.0 / ratio + 2.4))), "below"
    elif ratio < 1.0 / ELONGATED:
        figsize, legend = (min(8.0, max(4.6, 5.4 * ratio + 3.4)), 6.0), "right"
    else:
        figsize, legend = (5.6, 5.4), "inside"
    fig, ax = plt.subplots(figsize=figsize, dpi=120)
    # Two groups: the two stages of a jump, else where users that keep moving began and ended.
    labels = (("users (stage 1)", "users (stage 2)") if switch_slot is not None
              else ("users at slot 0", f"users at slot {len(users) - 1}"))
    ax.scatter(first[:, 0], first[:, 1], marker="^", s=36, c="tab:red",
               label=labels[0] if moved else "users", zorder=3)
    if moved:
        ax.scatter(last[:, 0], last[:, 1], marker="v", s=36, c="tab:purple",
                   label=labels[1], zorder=3)
    marked = False
    for name, q in trajectories.items():
        # Four significant digits: a far map's J of 0.006 would read the same for everyone.
        lab = name if not returns else f"{name} (J = {returns[name]:.4g})"
        ax.plot(q[:, 0], q[:, 1], label=lab, **_style(name))
        if switch_slot is not None and moved and switch_slot < len(q):
            ax.plot(*q[switch_slot], marker="x", color=_style(name).get("color", "k"), ms=7,
                    ls="", label=None if marked else f"where each is at slot {switch_slot}")
            marked = True
    ax.plot(*start, marker="o", ms=9, mfc="white", mec="k", ls="", label="start $q_0$", zorder=4)
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    if legend == "below":
        # Points below the axes, not axes heights: the flatter the strip, the nearer -0.3 is.
        from matplotlib.transforms import offset_copy
        ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=3,
                  bbox_transform=offset_copy(ax.transAxes, fig=fig, y=-30, units="points"),
                  framealpha=0.7)
    elif legend == "right":
        ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.02, 1.0), framealpha=0.7)
    else:
        ax.legend(fontsize=7.5, loc="best", framealpha=0.7)
    fig.tight_layout()
    return _save(fig, path, tight=legend != "inside")


ELONGATED = 1.6
"""Width / height of the drawn area beyond which the canvas takes its shape."""


def rate_figure(path, title: str, rewards: dict) -> Path:
    """rewards: name -> (T,) per-slot sum rate."""
    fig, ax = plt.subplots(figsize=(6.0, 3.6), dpi=120)
    for name, r in rewards.items():
        ax.plot(np.arange(1, len(r) + 1), r, label=name, **_style(name))
    ax.set_xlabel("slot t")
    ax.set_ylabel("sum rate $R_t$ (bit/s/Hz)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def learning_curve_figure(path, curves: dict) -> Path:
    """curves: label -> list of rows with 'wall_s', 'episodes', 'val_mean_ratio'."""
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6 + 0.22 * len(curves)), dpi=120,
                             layout="constrained")
    for label, rows in curves.items():
        ep = [r["episodes"] for r in rows]
        wall = [r["wall_s"] / 60 for r in rows]
        ratio = [r["val_mean_ratio"] for r in rows]
        axes[0].plot(ep, ratio, marker=".", label=label)
        axes[1].plot(wall, ratio, marker=".")
    axes[0].set_xlabel("training episodes")
    axes[1].set_xlabel("training wall time (min)")
    for ax in axes:
        ax.set_ylabel("validation J / J optimal")
        ax.grid(alpha=0.3)
    # One legend under both panels: a legend per panel covered the curves and the next
    # panel's axis labels (long validation-set names).
    fig.legend(fontsize=8, loc="outside lower center", ncols=1, frameon=False)
    fig.suptitle("DPG learning curves (each run on its own validation set, in brackets)",
                 fontsize=10)
    return _save(fig, path)


def margin_curve_figure(path, rows: list, label: str) -> Path:
    """Plot the model-selection score of a run against its validations.

    The score is the worst paired margin + s.e.
    """
    fig, ax = plt.subplots(figsize=(5.0, 3.4), dpi=120)
    ep = [r["episodes"] for r in rows]
    score = np.array([r["val_score"] for r in rows], float)
    ax.plot(ep, score, marker=".", label=label)
    ax.axhline(0.0, color="k", lw=0.8)
    # A run that ties its baseline has scores of ~1e-13 (rounding): drawn at that scale they
    # look like a signal. Below 1e-5 (0.001 % of the optimum) it is a tie; show it as one.
    fin = score[np.isfinite(score)]
    if fin.size and max(fin.max(), 0.0) - min(fin.min(), 0.0) < MIN_MARGIN_SPAN:
        mid = 0.5 * (max(fin.max(), 0.0) + min(fin.min(), 0.0))
        ax.set_ylim(mid - MIN_MARGIN_SPAN, mid + MIN_MARGIN_SPAN)
    # Margins of a tiny run are ~1e-16 to 1e-5: an offset or a 1e-5 multiplier label would
    # sit on the title.
    ax.ticklabel_format(axis="y", useOffset=False, style="plain")
    ax.set_xlabel("training episodes")
    ax.set_ylabel("worst validation margin + s.e.")
    ax.set_title("over the baseline the actor starts from (0 = a tie)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path, tight: bool = False) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # tight: crop to what is drawn (a legend outside the axes, an equal-aspect strip)
    fig.savefig(path, **({"bbox_inches": "tight", "pad_inches": 0.1} if tight else {}))
    plt.close(fig)
    return path
