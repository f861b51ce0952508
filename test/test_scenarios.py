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

"""Scenario loading, validation and the user draws (placement, powers, mobility)."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import yaml

from uav_rl_ros.evaluate import eval_users
from uav_rl_ros.scenarios import (BUILTIN, ScenarioError, config_dir, draw_users, load_scenario,
                                  scenario_from_dict)


def _inside(points, box):
    (x0, x1), (y0, y1) = box
    return bool(np.all((points[..., 0] >= x0) & (points[..., 0] <= x1)
                       & (points[..., 1] >= y0) & (points[..., 1] <= y1)))


# ---------------------------------------------------------------------------- built-ins

@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_scenarios_load_with_paper_parameters(name):
    s = load_scenario(name)
    assert s.name == name
    assert (config_dir() / f"scenario_{name}.yaml").is_file()
    assert (s.num_users, s.horizon, s.window, s.max_step, s.start) == (15, 75, 3, 2.0, (10.0, 10.0))
    assert (s.channel.altitude, s.channel.path_loss_exponent, s.channel.snr_ref) == (30.0, 2.0, 1.0)
    assert s.channel.is_deterministic


def test_builtin_user_placements():
    assert load_scenario("homogeneous").region == ((80.0, 100.0), (80.0, 100.0))
    assert load_scenario("heterogeneous").region == ((70.0, 90.0), (30.0, 50.0))
    two = load_scenario("two-stage")
    assert two.mobility.model == "two_stage" and two.mobility.switch_slot == 40
    assert two.mobility.region == ((80.0, 100.0), (80.0, 100.0))
    assert load_scenario("anywhere").placement == "cluster"
    assert load_scenario("spread").placement == "uniform"


# ---------------------------------------------------------------------------- bad files

BAD = [
    ("negative V", "max_step: -1\n", "max_step", "-1"),
    ("zero V", "max_step: 0\n", "max_step", "0"),
    ("K = 0", "users: {count: 0}\n", "users.count", "0"),
    ("no positions", "users: {positions: []}\n", "users.positions", "[]"),
    ("L < 1", "window: 0\n", "window", "0"),
    ("non-integer T", "horizon: 7.5\n", "horizon", "7.5"),
    ("bool as number", "altitude: true\n", "altitude", "True"),
    ("string as number", "altitude: high\n", "altitude", "high"),
    ("NaN position", "users: {positions: [[1, .nan], [2, 3]]}\n", "users.positions[0][1]", "nan"),
    ("inf start", "start: [.inf, 3]\n", "start[0]", "inf"),
    ("unknown key", "colour: red\n", "colour", "unknown key"),
    ("unknown user key", "users: {count: 3, colour: red}\n", "users.colour", "unknown key"),
    ("unknown mobility key", "mobility: {model: static, sped: 1}\n", "mobility.sped", "unknown key"),
    ("bad mobility model", "mobility: {model: teleport}\n", "mobility.model", "teleport"),
    ("bad fading", "channel: {fading: nakagami}\n", "channel.fading", "nakagami"),
    ("powers length", "users: {count: 3, powers: [1, 2]}\n", "users.powers", "2 values for 3 users"),
    ("zero power", "users: {count: 2, powers: [1, 0]}\n", "users.powers[1]", "0"),
    ("count mismatch", "users: {count: 3, positions: [[1, 2]]}\n", "users.count", "3"),
    ("box min > max", "area: [[10, 0], [0, 10]]\n", "area", "min > max"),
    ("area without extent", "area: [[0, 0], [0, 0]]\nstart: [0, 0]\n", "area", "no extent"),
    ("users outside the area", "users: {region: [[150, 160], [150, 160]]}\n", "users.region",
     "outside the area"),
    ("default region outside a small area", "area: [[0, 20], [0, 10]]\nstart: [1, 1]\n",
     "users.region", "(the default) is outside the area"),
    ("a user outside the area", "users: {positions: [[1, 2], [120, 3]]}\n",
     "users.positions[1]", "[120.0, 3.0] is outside the area"),
    ("second region outside", "mobility: {model: two_stage, region: [[90, 110], [0, 10]]}\n",
     "mobility.region", "outside the area"),
    ("positions and region", "users: {positions: [[1, 2]], region: [[0, 1], [0, 1]]}\n",
     "users.region", "cannot be combined"),
    ("switch after the end", "horizon: 75\nmobility: {model: two_stage, switch_slot: 500}\n",
     "mobility.switch_slot", "500"),
    ("name not a string", "name: [1, 2]\n", "name", "[1, 2]"),
    # a walkthrough's: accepted, then the SCA asked for 75 GB with a traceback
    ("horizon beyond the optimum's reach", "horizon: 100001\n", "horizon", "100001"),
    ("huge noise power", "noise_power_db: 5000\n", "noise_power_db", "5000"),
    ("tiny noise power", "noise_power_db: -5000\n", "noise_power_db", "-5000"),
    ("huge ref gain", "ref_gain_db: 5000\n", "ref_gain_db", "5000"),
    ("huge Rician K", "channel: {rician_k_db: 5000}\n", "channel.rician_k_db", "5000"),
    ("huge path loss", "path_loss_exponent: 1.0e6\n", "path_loss_exponent", "1000000"),
    ("tiny altitude", "altitude: 1.0e-300\n", "altitude", "1e-300"),
    ("huge shadowing", "channel: {shadowing: {model: correlated, std_db: 1000}}\n",
     "channel.shadowing.std_db", "1000"),
    ("start outside", "start: [500, 3]\n", "start", "500"),
    ("cluster too big", "users: {cluster: 500}\n", "users.cluster", "500"),
    ("alpha 1", "mobility: {model: gauss_markov, alpha: 1}\n", "mobility.alpha", "1"),
    # Values that overflow or degenerate the optimum's arithmetic (a new user's files).
    ("huge power in dB", "users: {count: 5, powers: {low_db: 0, high_db: 4000}}\n",
     "users.powers.high_db", "4000"),
    ("tiny power in dB", "users: {count: 5, powers: {low_db: -4000, high_db: -3000}}\n",
     "users.powers.low_db", "-4000"),
    ("huge power in W", "users: {count: 2, powers: [1, 1.0e300]}\n", "users.powers[1]", "1e+300"),
    ("huge V", "max_step: 1.0e300\n", "max_step", "1e+300"),
    ("huge area", "area: [[0, 1.0e200], [0, 1.0e200]]\n", "area", "1e+200"),
    # Fields that would do nothing: refused rather than ignored.
    ("LoS without a model", "channel: {los: {environment: urban}}\n", "channel.los.model",
     "required"),
    ("an environment no model reads", "channel: {los: {model: none, environment: urban}}\n",
     "channel.los.environment", "model none"),
    ("shadowing without std_db", "channel: {shadowing: {model: correlated}}\n",
     "channel.shadowing.std_db", "required"),
    ("pilots without fading", "channel: {fading: none, fading_samples: 50}\n",
     "channel.fading_samples", "'none'"),
    ("Rician K without Rician", "channel: {fading: rayleigh, rician_k_db: 5}\n",
     "channel.rician_k_db", "'rayleigh'"),
    ("switch slot of static users", "mobility: {model: static, switch_slot: 10}\n",
     "mobility.switch_slot", "'static'"),
    ("speed of two-stage users", "mobility: {model: two_stage, speed: 1}\n", "mobility.speed",
     "'two_stage'"),
    ("uniform not a bool", "users: {uniform: 'no'}\n", "users.uniform", "'no'"),
    ("uniform and region", "users: {uniform: true, region: [[0, 10], [0, 10]]}\n",
     "users.region", "cannot be combined"),
    ("malformed YAML", "start: [1, 2\nhorizon: 3\n", "cannot be parsed", "line 2"),
    ("not a mapping", "- 1\n- 2\n", "top level must be a mapping", ""),
    ("empty file", "", "is empty", ""),
]


@pytest.mark.parametrize("label,text,field,value", BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_file_gives_one_line_naming_the_value(tmp_path, label, text, field, value):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert field in msg and value in msg
    assert str(path) in msg


@pytest.mark.parametrize("text,needle", [('{"users": {"positions": [[1, NaN]]}}', "nan"),
                                         ('{"start": [1, 2', "cannot be parsed"),
                                         ('{"window": -2}', "window")])
def test_bad_json_scenario(tmp_path, text, needle):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=needle):
        load_scenario(path)


def test_missing_file_and_unknown_name():
    with pytest.raises(ScenarioError, match="no such built-in"):
        load_scenario("/nonexistent/scenario.yaml")
    with pytest.raises(ScenarioError, match="'heterogenous'"):
        load_scenario("heterogenous")


def test_undecodable_file(tmp_path):
    path = tmp_path / "bin.yaml"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ScenarioError, match="cannot be parsed"):
        load_scenario(path)


# ---------------------------------------------------------------------------- explicit users

@pytest.mark.parametrize("fmt", ["json", "yaml"])
def test_explicit_users_file(explicit_files, explicit_users, fmt):
    s = load_scenario(explicit_files[fmt])
    assert s.placement == "explicit" and s.num_users == 4
    assert s.start == (5.0, 50.0) and s.horizon == 30 and s.max_step == 3.0
    assert s.channel.altitude == 20.0 and s.channel.path_loss_exponent == 2.5
    d = draw_users(s, 3, np.random.default_rng(0))
    assert d.tracks.shape == (3, 31, 4, 2)
    np.testing.assert_array_equal(d.tracks, np.broadcast_to(explicit_users["users"]["positions"], d.tracks.shape))
    np.testing.assert_array_equal(d.powers, np.broadcast_to(explicit_users["users"]["powers"], (3, 4)))


def test_json_and_yaml_files_give_the_same_scenario(explicit_files):
    assert load_scenario(explicit_files["json"]) == load_scenario(explicit_files["yaml"])


def test_dict_and_file_agree(explicit_files, explicit_users):
    assert scenario_from_dict(explicit_users) == load_scenario(explicit_files["json"])
    assert json.loads(json.dumps(load_scenario(explicit_files["yaml"]).to_dict()))["num_users"] == 4


# ---------------------------------------------------------------------------- placements and powers

def test_region_cluster_uniform_placements():
    rng = np.random.default_rng(3)
    het = load_scenario("heterogeneous")
    w = draw_users(het, 200, rng).tracks[:, 0]
    assert _inside(w, het.region)
    # Uniform: the draws fill the region, not just a corner of it.
    assert w[..., 0].min() < 71 and w[..., 0].max() > 89 and w[..., 1].min() < 31 and w[..., 1].max() > 49

    anyw = load_scenario("anywhere")
    w = draw_users(anyw, 200, rng).tracks[:, 0]
    assert _inside(w, anyw.area)
    extent = w.max(axis=1) - w.min(axis=1)              # per-episode cluster extent
    assert np.all(extent <= anyw.cluster_size + 1e-9)
    assert np.ptp(w.mean(axis=1), axis=0).min() > 50     # clusters land all over the area

    spread = load_scenario("spread")
    w = draw_users(spread, 200, rng).tracks[:, 0]
    assert _inside(w, spread.area) and np.ptp(w[..., 0]) > 95


def test_more_clusters_than_users_is_taken():
    # The training class draws 1-3 clusters for any K, K = 1 included: some centres stay empty.
    scn = scenario_from_dict({"name": "c", "users": {"count": 1, "cluster": 10, "clusters": 3}})
    w = draw_users(scn, 50, np.random.default_rng(0)).tracks[:, 0]
    assert w.shape == (50, 1, 2) and _inside(w, scn.area)


def test_db_range_powers():
    s = scenario_from_dict({"users": {"count": 5, "powers": {"low_db": -3, "high_db": 6}}})
    p = draw_users(s, 400, np.random.default_rng(0)).powers
    db = 10 * np.log10(p)
    assert db.min() >= -3 and db.max() <= 6 and db.std() > 1


def test_same_seed_same_users_other_seed_other_users():
    s = load_scenario("two-stage")
    a, b, c = eval_users(s, 6, 11), eval_users(s, 6, 11), eval_users(s, 6, 12)
    np.testing.assert_array_equal(a.tracks, b.tracks)
    np.testing.assert_array_equal(a.powers, b.powers)
    assert not np.allclose(a.tracks, c.tracks)


# ---------------------------------------------------------------------------- mobility

def test_static_users_never_move():
    t = draw_users(load_scenario("heterogeneous"), 10, np.random.default_rng(0)).tracks
    assert np.all(t == t[:, :1])


def test_two_stage_switches_exactly_at_switch_slot():
    s = scenario_from_dict({"users": {"region": [[70, 90], [30, 50]]}, "horizon": 20,
                            "mobility": {"model": "two_stage", "switch_slot": 7, "region": [[80, 100], [80, 100]]}})
    t = draw_users(s, 50, np.random.default_rng(1)).tracks
    assert t.shape[1] == 21
    assert np.all(t[:, :7] == t[:, :1]) and _inside(t[:, :7], ((70, 90), (30, 50)))
    assert np.all(t[:, 7:] == t[:, 7:8]) and _inside(t[:, 7:], ((80, 100), (80, 100)))
    assert not np.any(np.all(t[:, 6] == t[:, 7], axis=(1, 2)))


@pytest.mark.parametrize("speed", [0.5, 2.0])
def test_random_waypoint_inside_area_at_configured_speed(speed):
    s = scenario_from_dict({"users": {"uniform": True, "count": 10}, "horizon": 300,
                            "mobility": {"model": "random_waypoint", "speed": speed, "pause": 3}})
    t = draw_users(s, 40, np.random.default_rng(2)).tracks
    assert _inside(t, s.area)
    step = np.linalg.norm(np.diff(t, axis=1), axis=-1)
    assert step.max() <= speed * (1 + 1e-9)
    moving = step[step > 0]
    assert np.median(moving) == pytest.approx(speed, rel=1e-9)   # full speed except arrival slots
    assert 0.02 < np.mean(step == 0) < 0.5                        # it does pause at waypoints


@pytest.mark.parametrize("speed,alpha", [(0.5, 0.9), (1.5, 0.5)])
def test_gauss_markov_inside_area_at_configured_speed(speed, alpha):
    s = scenario_from_dict({"users": {"uniform": True, "count": 10}, "horizon": 200,
                            "mobility": {"model": "gauss_markov", "speed": speed, "alpha": alpha}})
    t = draw_users(s, 40, np.random.default_rng(4)).tracks
    assert _inside(t, s.area)
    step = np.linalg.norm(np.diff(t, axis=1), axis=-1)
    # Reflections at the edges shorten a few steps; the mean is the configured speed.
    assert step.mean() == pytest.approx(speed, rel=0.05)
    # Heading changes over time (not a straight-line drift).
    v = np.diff(t, axis=1)
    turn = np.abs(np.arctan2(v[..., 1], v[..., 0])[:, 1:] - np.arctan2(v[..., 1], v[..., 0])[:, :-1])
    assert np.mean(turn > 1e-3) > 0.5


def test_gauss_markov_huge_speed_still_inside():
    s = scenario_from_dict({"area": [[0, 10], [0, 10]], "start": [1, 1], "users": {"uniform": True, "count": 3},
                            "horizon": 50, "mobility": {"model": "gauss_markov", "speed": 10}})
    # a file may not ask for more than the area's side per slot; the draw still clips one that does
    s = dataclasses.replace(s, mobility=dataclasses.replace(s.mobility, speed=25.0))
    assert _inside(draw_users(s, 20, np.random.default_rng(0)).tracks, s.area)


def test_yaml_round_trip_of_builtin_file(tmp_path):
    data = yaml.safe_load((config_dir() / "scenario_two-stage.yaml").read_text())
    p = tmp_path / "copy.json"
    p.write_text(json.dumps(data))
    assert load_scenario(p) == load_scenario("two-stage")
