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

"""`uav-rl demo` through the real CLI: nodes over DDS, MCAP, PNGs, table == JSON."""
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")


def _png_pixels(path):
    import matplotlib.image as mpimg
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return mpimg.imread(str(path))


def _run_demo(tmp_path, *extra):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "demo", "--out", str(out), *extra],
                       capture_output=True, text=True, timeout=400,
                       env={**os.environ, "UAV_RL_CACHE": str(tmp_path / "cache")})
    assert r.returncode == 0, r.stdout + r.stderr
    return out, r.stdout


def _check(out, stdout, scenarios):
    summary = json.loads((out / "summary.json").read_text())
    assert [r["scenario"] for r in summary["results"]] == scenarios
    # The printed table is the JSON, value by value.
    table = {}
    for line in stdout.splitlines():
        # dpg's row names the policy flown (dpg:two-stage where one is shipped for it)
        m = re.match(r"^(\S+)\s+(dpg\S*|es_filtered|es|optimal)\s+([\d.]+)\s+([\d.]+)$", line)
        if m:
            table[(m[1], m[2].split(":")[0])] = (float(m[3]), float(m[4]))
    for r in summary["results"]:
        assert r["users_match_eval_seed"], "sim_node drew other users than uav-rl eval --seed"
        assert r["slots"] == 75
        for pol, v in r["policies"].items():
            j, ratio = table[(r["scenario"], pol)]
            assert j == pytest.approx(v["return"], abs=5e-5) and ratio == pytest.approx(v["ratio"], abs=5e-5)
        assert r["policies"]["optimal"]["ratio"] == pytest.approx(1.0)
        assert 0.5 < r["policies"]["dpg"]["ratio"] <= 1.0 + 1e-6
        # J read from the bag equals the return sim_node announced at the episode's end.
        assert r["policies"]["dpg"]["return"] == pytest.approx(r["end_event_return"], rel=1e-9)
        assert (out / f"{r['scenario']}.mcap").stat().st_size > 1000
        for fig in r["figures"]:
            img = _png_pixels(out / os.path.basename(fig))
            h, w = img.shape[:2]
            assert w >= 500 and h >= 300
            rgb = img[..., :3]
            # Not blank: many non-white pixels, and the trajectory colours are present.
            assert (rgb.min(axis=-1) < 0.9).mean() > 0.01
            blue = (np.abs(rgb - np.array([0.12, 0.47, 0.71])).max(axis=-1) < 0.08).sum()
            orange = (np.abs(rgb - np.array([1.0, 0.5, 0.05])).max(axis=-1) < 0.08).sum()
            assert blue > 50 and orange > 50, f"{fig}: dpg (blue) or es (orange) line missing"


def test_demo_heterogeneous(tmp_path):
    out, stdout = _run_demo(tmp_path, "--scenario", "heterogeneous")
    _check(out, stdout, ["heterogeneous"])


@pytest.mark.slow
def test_demo_default_two_scenarios(tmp_path):
    out, stdout = _run_demo(tmp_path)
    _check(out, stdout, ["heterogeneous", "two-stage"])


SCENARIO_FILE = """\
name: uniform_start
area: [[0, 100], [0, 100]]
start: uniform
horizon: 30
users: {count: 6, region: [[20, 80], [20, 80]], powers: 1.0}
"""
CHANNELS = {
    # a channel drawn per episode: the truth's draw record rebuilds it
    "shadowed": "{shadowing: {model: correlated, std_db: 4, decorrelation_m: 50}, "
                "rate_noise_std_rel: 0.03}",
    # nothing drawn per episode, but noisy readings
    "faded": "{fading: rayleigh, fading_samples: 100, rss_noise_std_db: 1, "
             "rate_noise_std_rel: 0.03}",
}


@pytest.mark.parametrize("case", sorted(CHANNELS))
def test_demo_scores_its_episode_as_eval_does(tmp_path, case):
    # A drawn start, a channel drawn per episode (correlated shadowing) and a noisy rate: the
    # demo crashed on the draw, scored es and the optimum from the scenario's default start
    # and summed the noisy readings for dpg; and a scenario file given by its path put every
    # output next to that file instead of in --out.
    from uav_rl_ros.baselines import make_baseline
    from uav_rl_ros.evaluate import eval_users, optimal_returns, rollout
    from uav_rl_ros.policy_registry import make_policy
    from uav_rl_ros.scenarios import load_scenario

    path = tmp_path / "uni.yaml"
    path.write_text(SCENARIO_FILE + f"channel: {CHANNELS[case]}\n")
    out, _ = _run_demo(tmp_path, "--scenario", str(path), "--seed", "2")
    (r,) = json.loads((out / "summary.json").read_text())["results"]
    scn = load_scenario(str(path))
    users = eval_users(scn, 1, 2)
    got = {p: v["return"] for p, v in r["policies"].items()}
    assert r["users_match_eval_seed"]
    assert got["optimal"] == pytest.approx(optimal_returns(scn, users)[0][0], rel=1e-9)
    assert got["es"] == pytest.approx(rollout(make_baseline("es", scn, 2), scn, users, 2)
                                      .returns[0], rel=1e-9)
    assert got["dpg"] == pytest.approx(r["end_event_return"], rel=1e-9)
    assert got["dpg"] == pytest.approx(rollout(make_policy("dpg", scn, 0), scn, users, 2)
                                       .returns[0], rel=1e-6)
    assert {f.name for f in out.iterdir()} >= {"uni.mcap", "uni.png", "uni_rate.png"}
    assert not list(tmp_path.glob("uni.yaml.*"))


def test_demo_bad_policy_is_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "demo", "--policy", "dpg:/no/such.safetensors",
                        "--out", str(tmp_path / "d")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "/no/such.safetensors" in r.stderr and "Traceback" not in r.stderr


def test_figures_fly_the_shipped_policy_of_each_scenario(tmp_path):
    """`uav-rl figures`: Figs. 3-5 as PNGs; dpg on two-stage is the two-stage policy."""
    from uav_rl_ros.policy_registry import make_policy
    from uav_rl_ros.evaluate import eval_users, rollout
    from uav_rl_ros.scenarios import load_scenario

    out = tmp_path / "figs"
    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "figures", "--out", str(out), "--seed", "2"],
                       capture_output=True, text=True, timeout=400,
                       env={**os.environ, "UAV_RL_CACHE": str(tmp_path / "cache")})
    assert r.returncode == 0, r.stdout + r.stderr
    for name in ("fig3_homogeneous", "fig4_heterogeneous", "fig5_two_stage"):
        for suffix in ("", "_rate"):
            assert _png_pixels(out / f"{name}{suffix}.png").std() > 0.01
    js = json.loads((out / "figures.json").read_text())
    scn = load_scenario("two-stage")
    users = eval_users(scn, 1, 2)
    want = {spec: rollout(make_policy(spec, scn, 2), scn, users, 2).returns[0] for spec in ("dpg:two-stage", "dpg")}
    assert js["two-stage"]["dpg"] == pytest.approx(want["dpg:two-stage"], rel=1e-9)
    assert want["dpg:two-stage"] != pytest.approx(want["dpg"], rel=1e-6)
    # ... and says so: the printed row names the policy flown, the others fly plain dpg.
    rows = {line.split()[0]: line for line in r.stdout.splitlines() if " J=" in line}
    assert " dpg:two-stage J=" in rows["two-stage"] and " dpg J=" in rows["heterogeneous"]
