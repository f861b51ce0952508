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

"""The 8 symmetries of a square area, applied to a scenario's start and drawn users.

The channel depends on distances only, so mapping the start and every user by one of
these leaves each episode's optimum unchanged; a policy that flies the same J on the
mapped episode did not learn a preferred heading. Rotations keep handedness, mirrors
reverse it.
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
