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

"""The 8 symmetries of a square area, and a change of length unit, applied to episodes.

The channel depends on distances only, so mapping the start and every user by one of
these leaves each episode's optimum unchanged; a policy that flies the same J on the
mapped episode did not learn a preferred heading. Rotations keep handedness, mirrors
reverse it. Scaling every length by s (area, start, users, altitude, V) with the
reference gain raised by 10 beta log10 s keeps every SNR, so the rates and the optimum
are the same too: a policy that flies the same J did not learn the metre.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .scenarios import Scenario, UserDraw

ROTATIONS = ("identity", "rot90", "rot180", "rot270")
MIRRORS = ("mirror_x", "mirror_y", "diagonal", "antidiagonal")
SYMMETRIES = ROTATIONS + MIRRORS


def map_points(name: str, xy: np.ndarray, area) -> np.ndarray:
    """Map points (..., 2) by symmetry `name` of the square `area` about its centre."""
    (x0, x1), (y0, y1) = area
    if not np.isclose(x1 - x0, y1 - y0):
        raise ValueError(f"area {area!r} is not a square: it has no {name} symmetry")
    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    u, v = xy[..., 0] - c[0], xy[..., 1] - c[1]
    maps = {"identity": (u, v), "rot90": (-v, u), "rot180": (-u, -v), "rot270": (v, -u),
            "mirror_x": (-u, v), "mirror_y": (u, -v), "diagonal": (v, u), "antidiagonal": (-v, -u)}
    if name not in maps:
        raise ValueError(f"symmetry {name!r}: must be one of {', '.join(SYMMETRIES)}")
    a, b = maps[name]
    return np.stack([a + c[0], b + c[1]], -1)


def map_episode(name: str, scenario: Scenario, users: UserDraw) -> tuple[Scenario, UserDraw]:
    """(scenario with the start mapped, users with every track and start mapped)."""
    start = map_points(name, np.asarray(scenario.start, float), scenario.area)
    mapped = replace(users, tracks=map_points(name, users.tracks, scenario.area))
    if getattr(users, "starts", None) is not None:
        mapped = replace(mapped, starts=map_points(name, users.starts, scenario.area))
    return replace(scenario, start=(float(start[0]), float(start[1]))), mapped


def scale_episode(factor: float, scenario: Scenario,
                  users: UserDraw) -> tuple[Scenario, UserDraw]:
    """(scenario, users) with every length times `factor` and every SNR kept.

    For the episodes as drawn (their tracks are scaled; the mobility and explicit positions
    of the returned scenario are not, so it must not draw users again). Not for a drawn
    large-scale channel: a shadowing field or a realised LoS state has lengths of its own
    (ValueError); the mean LoS loss depends on angles only and scales.
    """
    s = float(factor)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"scale factor {factor!r}: must be a finite number > 0")
    if users.channel is not None:
        raise ValueError("scale_episode: the episodes carry a drawn large-scale channel")
    ch = scenario.channel
    ch = replace(ch, altitude=ch.altitude * s,
                 ref_gain_db=ch.ref_gain_db + 10.0 * ch.path_loss_exponent * np.log10(s))

    def box(b):
        return tuple(tuple(float(v) * s for v in axis) for axis in b)
    scaled = replace(scenario, area=box(scenario.area), region=box(scenario.region),
                     start=tuple(float(v) * s for v in scenario.start),
                     max_step=scenario.max_step * s, cluster_size=scenario.cluster_size * s,
                     channel=ch)
    moved = replace(users, tracks=users.tracks * s)
    if users.starts is not None:
        moved = replace(moved, starts=users.starts * s)
    return scaled, moved
