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

"""A bag of ``ros2 bag record -a`` holds the hidden truth as /sim/truth messages, not
as the recorder's metadata records: the tracking reader takes it from the topic."""
from __future__ import annotations

import json

import numpy as np

from uav_rl_ros.bag.tracking import read_tracking_run
from uav_rl_ros.nodes.sim_core import SimCore
from uav_rl_ros.scenarios import load_scenario

from helpers.nodes import write_tracking_bag


def test_truth_from_the_topic_when_no_metadata_has_it(tmp_path):
    scn = load_scenario("heterogeneous")
    moves = [(1.0, 0.3 * k) for k in range(2 * scn.horizon)]
    path = write_tracking_bag(tmp_path / "ros2bag.mcap", scn, 3, 2, moves, truth_topic=True)
    episodes = read_tracking_run(path)
    assert len(episodes) == 2
    sim = SimCore(scn, 3, 2)
    truths = [e.payload for e in sim.begin_episode() if e.kind == "truth"]
    for z, th in moves:
        truths += [e.payload for e in sim.step(z, th) if e.kind == "truth"]
    for episode, text in zip(episodes, truths):
        assert episode.truth is not None, "no truth recorded"
        want = json.loads(text)
        np.testing.assert_allclose(episode.truth["users"], np.asarray(want.get(
            "users", want.get("tracks")), dtype=float))


def test_a_bag_without_truth_still_reads(tmp_path):
    scn = load_scenario("heterogeneous")
    path = write_tracking_bag(tmp_path / "plain.mcap", scn, 0, 1,
                              [(1.0, 0.0)] * scn.horizon)
    (episode,) = read_tracking_run(path)
    assert episode.truth is None and episode.complete
