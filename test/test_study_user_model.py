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

"""bench/study_user_model.py: the per-user RSS model localises users where eq. 1 holds."""
from __future__ import annotations


import numpy as np
import pytest

from uav_rl_ros.evaluate import eval_users, rollout
from uav_rl_ros.scenarios import load_scenario



@pytest.fixture(scope="module")
def study(bench_script):
    return bench_script("study_user_model")


@pytest.mark.parametrize("exponent", [2.0, 3.0])
def test_clean_rss_localises_every_user_and_the_exponent(study, exponent):
    from dataclasses import replace
    scn = load_scenario("heterogeneous")
    scn = replace(scn, channel=replace(scn.channel, path_loss_exponent=exponent))
    users = eval_users(scn, 2, 5)
    policy = study.UserModelExtremumSeeking(scn, always=True)
    rollout(policy, scn, users, 5)
    found = policy.model.theta[..., 1:] + np.asarray(scn.start)
    np.testing.assert_allclose(found, users.tracks[:, 0], atol=0.05)
    np.testing.assert_allclose(policy.model.c, 5 * exponent / np.log(10), rtol=1e-3)
