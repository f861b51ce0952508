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

"""The recorder's logic without middleware: truth records, receive times, repeats, naming."""
from __future__ import annotations

import json
from datetime import datetime

import numpy as np
import pytest

from uav_rl_ros.bag import cdr, open_bag, read_tracking_run
from uav_rl_ros.nodes.recorder_node import (
    TOPICS, TrackingRecorder, default_output, truth_metadata)


def _topics(ns=""):
    return {f"{ns}/{rel}": (ros_type, profile) for rel, ros_type, profile in TOPICS}


def test_truth_metadata_keeps_every_key_as_json():
    users = np.arange(3 * 2 * 2, dtype=float).reshape(3, 2, 2)
    msg = {"episode": 4, "scenario": {"name": "x", "horizon": 2}, "start": [1.0, 2.0],
           "tracks": users.tolist(), "powers": [1.0, 0.5]}
    name, record = truth_metadata(json.dumps(msg))
    assert name == "uav_rl_ros.episode.4"
    assert set(record) == {"scenario", "start", "users", "powers"}   # tracks -> users
    assert all(isinstance(v, str) for v in record.values())
    assert json.loads(record["users"]) == users.tolist()
    for bad in ("[1, 2]", '{"episode": -1}', '{"episode": "3"}', '{"scenario": {}}', "not json"):
        with pytest.raises(ValueError):
            truth_metadata(bad)


def test_recorded_run_reads_back_as_episodes_with_truth(tmp_path):
    path = tmp_path / "rec.mcap"
    rec = TrackingRecorder(path, _topics(), repeat_topics=["/uav/rss"], flush_interval_s=0.2)
    k, horizon = 3, 4
    rng = np.random.default_rng(0)
    rss = rng.normal(-80, 3, (horizon + 1, k))
    users = rng.uniform(0, 100, (horizon + 1, k, 2))
    rec.truth(cdr.encode_string(json.dumps({"episode": 0, "scenario": {"horizon": horizon}, "users": users.tolist(),
                                            "powers": [1.0] * k, "start": [0.0, 0.0]})))
    event = {"episode": 0, "slot": 0, "horizon": horizon, "num_users": k}
    rec.message("/uav/episode", cdr.encode_string(json.dumps({"event": "start", **event})))
    for s in range(horizon + 1):
        if s:
            rec.message("/uav/reward", cdr.encode_float64(float(s)))
        rec.message("/uav/pose", cdr.encode_point_stamped(s, 2.0 * s, 30.0))
        assert rec.message("/uav/rss", cdr.encode_rss(0, s, rss[s]))
        if s == 1:   # sim_node re-publishing the waiting slot: left out
            assert not rec.message("/uav/rss", cdr.encode_rss(0, s, rss[s]))
        if s < horizon:
            rec.message("/uav/cmd_move", cdr.encode_twist(1.5, 0.25 * s))
    rec.message("/uav/episode", cdr.encode_string(json.dumps({**event, "event": "end", "return": 10.0})))
    rec.close()
    assert (rec.messages, rec.repeats, rec.truths) == (2 * (horizon + 1) + 2 * horizon + 2, 1, 1)

    with open_bag(path) as bag:
        assert not bag.truncated
        assert set(bag.topics) == set(_topics())
        data = bag.read_topics()
        times = np.sort(np.concatenate([d.log_time for d in data.values()]))
        assert len(np.unique(times)) == len(times)   # strictly increasing receive times
        for d in data.values():
            np.testing.assert_array_equal(d.publish_time, d.log_time)
        assert bag.topics["/uav/path"].qos[0]["durability"] == "transient_local"
        assert bag.topics["/uav/rss"].qos[0]["reliability"] == "reliable"
    (ep,) = read_tracking_run(path)
    assert ep.complete and ep.ret == 10.0
    np.testing.assert_array_equal(ep.rss_db, rss)
    np.testing.assert_array_equal(ep.reward, np.arange(1, horizon + 1))
    np.testing.assert_array_equal(ep.moves[:, 1], 0.25 * np.arange(horizon))
    np.testing.assert_array_equal(ep.truth["users"], users)


def test_receive_times_never_go_back(monkeypatch, tmp_path):
    import uav_rl_ros.nodes.recorder_node as mod

    rec = TrackingRecorder(tmp_path / "t.mcap", {"/uav/reward": ("std_msgs/msg/Float64", "reliable")})
    clock = iter([5_000, 4_000, 4_000, 6_000])
    monkeypatch.setattr(mod.time, "time_ns", lambda: next(clock))
    for x in range(4):
        rec.message("/uav/reward", cdr.encode_float64(float(x)))
    rec.close()
    with open_bag(tmp_path / "t.mcap") as bag:
        d = bag.read_topics(["/uav/reward"])["/uav/reward"]
    assert d.log_time.tolist() == [5_000, 5_001, 5_002, 6_000]


def test_default_output_names():
    now = datetime(2025, 3, 4, 5, 6, 7)
    assert default_output(False, now) == "tracking_2025-03-04_05-06-07.mcap"
    assert default_output(True, now) == "tracking_2025-03-04_05-06-07"


def test_a_late_reward_lands_in_its_slot_by_source_timestamp(tmp_path):
    """Under load a reliable retransmission of slot 2's /uav/reward reaches the recorder
    after slot 3's /uav/rss. Recorded with the DDS source timestamps as publish times, the
    tracking reader still gives every slot its own reward (the test_record_nodes flake)."""
    path = tmp_path / "late.mcap"
    rec = TrackingRecorder(path, _topics(), repeat_topics=["/uav/rss"])
    k, horizon = 2, 4
    rss = np.arange((horizon + 1) * k, dtype=float).reshape(horizon + 1, k) - 90.0
    event = {"episode": 0, "slot": 0, "horizon": horizon, "num_users": k}
    sent = []   # (source stamp, topic, payload) in sim_node's publish order
    t = 1_000_000
    sent.append((t, "/uav/episode", cdr.encode_string(json.dumps({"event": "start", **event}))))
    for s in range(horizon + 1):
        if s:
            sent.append((t := t + 10, "/uav/reward", cdr.encode_float64(float(s))))
        sent.append((t := t + 10, "/uav/rss", cdr.encode_rss(0, s, rss[s])))
        if s < horizon:
            sent.append((t := t + 10, "/uav/cmd_move", cdr.encode_twist(1.0, 0.0)))
    sent.append((t + 10, "/uav/episode",
                 cdr.encode_string(json.dumps({**event, "event": "end", "return": 10.0}))))
    late = next(i for i, m in enumerate(sent) if m[1] == "/uav/reward"
                and cdr.decode_float64(m[2]) == 2.0)
    arrival = sent[:late] + sent[late + 1:late + 3] + [sent[late]] + sent[late + 3:]
    assert [m[1] for m in arrival[late:late + 3]] == ["/uav/rss", "/uav/cmd_move", "/uav/reward"]
    for stamp, topic, payload in arrival:
        rec.message(topic, payload, stamp)
    rec.close()
    (ep,) = read_tracking_run(path)
    assert ep.complete
    np.testing.assert_array_equal(ep.reward, np.arange(1, horizon + 1))
    np.testing.assert_array_equal(ep.rss_db, rss)
