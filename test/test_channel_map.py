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

"""The RSS map of `uav-rl figures`."""
from __future__ import annotations

import numpy as np

from uav_rl_ros import channel
from uav_rl_ros.channel_map import rss_map_figure, total_power_map
from uav_rl_ros.evaluate import eval_users
from uav_rl_ros.scenarios import load_scenario


def test_rss_map_figure_is_written(tmp_path):
    path = rss_map_figure(tmp_path / "map.png", "heterogeneous", seed=2, step_m=5.0)
    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_total_power_map_of_the_paper_channel_is_the_path_loss():
    scn = load_scenario("heterogeneous")
    users = eval_users(scn, 1, 2)
    xs, ys, db = total_power_map(scn, users, step_m=10.0)
    q = np.array([xs[3], ys[5]])
    expect = channel.to_dbw(channel.mean_gain(q, users.tracks[0, 0], users.powers[0], scn.channel).sum())
    assert db.shape == (len(ys), len(xs)) and db[5, 3] == expect
