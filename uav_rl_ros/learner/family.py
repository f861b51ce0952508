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

"""The class of scenarios the robust default is trained on (scenario_family 'robust').

Every batch of training episodes gets its own scenario drawn here: where the UAV starts,
how many users there are and how they are laid out, their powers, the altitude, the path
loss, the horizon, whether and how users move, and the channel's randomness. It is drawn
wide on purpose -- the policy is judged on cases outside any list (bench/bench_robust.py
is a sample of this class, not its definition), so training covers the class, never a
list. Everything comes from the trainer's generator: the same seed, the same class draws.
"""
from __future__ import annotations

import numpy as np

from ..scenarios import Scenario, scenario_from_dict

AREA = [[0.0, 100.0], [0.0, 100.0]]


def _box(rng, size: float) -> list:
    lo = rng.uniform(0.0, 100.0 - size, 2)
    return [[float(lo[0]), float(lo[0] + size)], [float(lo[1]), float(lo[1] + size)]]


def family_dict(rng: np.random.Generator) -> dict:
    """One scenario of the class, as a scenario file's mapping (validated on load)."""
    k = int(np.clip(np.round(np.exp(rng.uniform(0.0, np.log(100.0)))), 1, 100))
    users: dict = {"count": k}
    layout = rng.choice(["cluster", "region", "uniform"], p=[0.5, 0.3, 0.2])
    if layout == "cluster":
        users["cluster"] = float(rng.uniform(5.0, 40.0))
        users["clusters"] = int(rng.choice([1, 1, 2, 3]))
    elif layout == "region":
        users["region"] = _box(rng, float(rng.uniform(5.0, 40.0)))
    else:
        users["uniform"] = True
    spread = float(rng.choice([0.0, 0.0, 10.0, 20.0]))
    if spread > 0:
        users["powers"] = {"low_db": -spread, "high_db": 0.0}
    mobility: dict = {"model": "static"}
    m = rng.random()
    if m < 0.15:
        mobility = {"model": "random_waypoint", "speed": float(rng.uniform(0.2, 1.2)),
                    "pause": int(rng.integers(0, 10))}
    elif m < 0.25:
        mobility = {"model": "two_stage", "switch_slot": int(rng.integers(20, 60)),
                    "region": _box(rng, float(rng.uniform(10.0, 30.0)))}
    channel: dict = {}
    if rng.random() < 0.25:
        channel["fading"] = "rayleigh"
        channel["fading_samples"] = int(np.round(np.exp(rng.uniform(np.log(5.0), np.log(200.0)))))
    if rng.random() < 0.2:
        channel["rate_noise_std_rel"] = float(rng.uniform(0.0, 0.1))
    if rng.random() < 0.25:
        channel["shadowing"] = {"model": "correlated", "std_db": float(rng.uniform(2.0, 8.0)),
                                "decorrelation_m": float(rng.uniform(10.0, 60.0))}
    if rng.random() < 0.25:
        channel["los"] = {"model": str(rng.choice(["mean_excess", "realised"])),
                          "environment": str(rng.choice(["suburban", "urban", "dense_urban",
                                                         "high_rise"]))}
    if rng.random() < 0.3:
        channel["rss_noise_std_db"] = float(rng.uniform(0.0, 3.0))
    start = "uniform" if rng.random() < 0.5 else [float(v) for v in rng.uniform(0.0, 100.0, 2)]
    horizon = int(rng.integers(40, 161))
    if mobility["model"] == "two_stage" and mobility["switch_slot"] > horizon:
        # A jump after the last slot never happens: the users are static (what these drawn
        # episodes were before a scenario with such a switch was refused; same draws).
        mobility = {"model": "static"}
    return {
        "name": "family",
        "area": AREA,
        "start": start,
        "horizon": horizon,
        "max_step": 2.0,
        "altitude": float(rng.uniform(20.0, 110.0)),
        "path_loss_exponent": float(rng.uniform(2.0, 3.2)),
        "ref_gain_db": float(rng.uniform(-5.0, 15.0)),
        "users": users,
        "mobility": mobility,
        "channel": channel,
    }


def draw_family_scenario(rng: np.random.Generator) -> Scenario:
    return scenario_from_dict(family_dict(rng))
