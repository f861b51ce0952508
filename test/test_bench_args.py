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

"""Bench scripts refuse a bad argument in one line with exit code 2, before any work."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.mark.parametrize("script, args, word", [
    ("bench_optimal.py", ["--draws", "-1"], "--draws -1"),
    ("bench_optimal.py", ["--solvers", "NOPE"], "'NOPE'"),
    ("bench_env.py", ["--steps", "-5"], "--steps -5"),
    ("bench_env.py", ["--num-envs", "16", "0"], "--num-envs 0"),
    ("bench_env.py", ["--scenario", "nope"], "'nope'"),
    ("bench_env.py", ["--state", "x"], "'x'"),
    ("study_user_model.py", ["--cases", "nope"], "'nope'"),
    ("study_user_model.py", ["--cases", ","], "','"),
    ("study_user_model.py", ["--episodes", "1"], "--episodes 1"),
    ("study_user_model.py", ["--seed", "-1"], "--seed -1"),
    ("study_heading_bound.py", ["--case", "homogeneous/identity"], "'homogeneous"),
    ("study_heading_bound.py", ["--episodes", "0"], "--episodes 0"),
    ("study_heading_bound.py", ["--seed", "-1"], "--seed -1"),
    # a walkthrough's: 3 episodes for K_varies' 5 blocks crashed; an unwritable --out only
    # failed after the whole suite had run
    ("bench_robust.py", ["--episodes", "3", "--only", "K_varies"], "--episodes 3"),
    ("bench_robust.py", ["--episodes", "2", "--only", "K1", "--out", __file__ + "/x.json"],
     "is a file, not a folder"),
    ("bench_robust.py", ["--episodes", "2", "--only", "K1", "--markdown", str(BENCH)],
     "is a directory"),
    # a walkthrough's: any --policy flew the shipped default under "dpg", a missing file
    # failed after every case had flown, and an --only that matched nothing printed no rows
    ("bench_breakers.py", ["--policy", "es"], "'es'"),
    ("bench_breakers.py", ["--policy", "foo"], "'foo'"),
    ("bench_breakers.py", ["--policy", "dpg:/no/such.safetensors"], "/no/such.safetensors"),
    ("bench_breakers.py", ["--only", "zzz"], "'zzz' matches no case"),
])
def test_bad_argument_is_one_line_and_exit_2(script, args, word):
    proc = subprocess.run([sys.executable, str(BENCH / script), *args], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert word in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("script", sorted(p.name for p in BENCH.glob("*.py")
                                           if "OneLineParser(" in p.read_text()))
def test_every_bench_script_refuses_a_bad_flag_in_one_line(script):
    # A walkthrough's: argparse's usage block came before the error ("--episodes abc").
    proc = subprocess.run([sys.executable, str(BENCH / script), "--no-such-flag"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "--no-such-flag" in proc.stderr


def test_every_bench_script_with_arguments_uses_the_one_line_parser():
    plain = [p.name for p in BENCH.glob("*.py") if "argparse.ArgumentParser(" in p.read_text()]
    assert not plain


def test_bench_train_gives_sb3_the_learners_reward(monkeypatch):
    """The SB3 row "given our inputs" learns from the learner's reward: log_diff x scale,
    whose sum over an episode telescopes to scale * (log R_T - log R_0)."""
    import numpy as np

    pytest.importorskip("stable_baselines3")
    monkeypatch.syspath_prepend(str(BENCH))
    import bench_train
    from uav_rl_ros.env import UavTrackingVectorEnv, to_sb3
    from uav_rl_ros.learner.config import TrainConfig

    cfg = TrainConfig.from_yaml(BENCH.parent / "config" / "train_pooled_best.yaml")
    assert cfg.reward_transform == "log_diff"

    def shaped_env():
        return bench_train.LearnerReward(
            UavTrackingVectorEnv(3, "heterogeneous", state=cfg.state, window=cfg.window), cfg)

    env = shaped_env()
    env.reset(seed=5)
    core = env.env.core
    r0, total, actions = core.last_reward.copy(), np.zeros(3), []
    for _ in range(core.scenario.horizon):
        actions.append(np.random.default_rng(len(actions)).uniform(-1, 1, (3, 2)))
        _, shaped, done, _, _ = env.step(actions[-1])
        total += shaped
    assert done.all()
    want = cfg.reward_scale * (np.log(core.last_reward) - np.log(r0))
    np.testing.assert_allclose(total, want, rtol=1e-9, atol=1e-12)
    assert np.all(np.abs(total) > 1e-3)
    # through to_sb3, SB3 gets the same rewards, and a fresh episode after the last
    venv = to_sb3(shaped_env())
    venv.seed(5)
    venv.reset()
    got = sum(venv.step(a.astype(np.float32))[1] for a in actions)
    np.testing.assert_allclose(got, total, rtol=1e-5)
