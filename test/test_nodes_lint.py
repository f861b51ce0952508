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

"""ament's linters on the node suite's files, where ament_lint is installed (a ROS 2
machine); skipped elsewhere."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NODES = ("__init__", "common", "sim_core", "sim_node", "policy_core", "policy_node",
         "trainer_core", "trainer_node")
FILES = [str(REPO / "uav_rl_ros" / "nodes" / f"{n}.py") for n in NODES] + [
    str(REPO / "uav_rl_ros" / "launch_local.py"), str(REPO / "launch" / "tracking.launch.py")]


@pytest.mark.linter
def test_flake8():
    main = pytest.importorskip("ament_flake8.main", reason="ament_flake8 is not installed")
    rc, errors = main.main_with_errors(argv=FILES)
    assert rc == 0, f"{len(errors)} flake8 errors:\n" + "\n".join(errors)


@pytest.mark.linter
def test_pep257():
    main = pytest.importorskip("ament_pep257.main", reason="ament_pep257 is not installed")
    from test_lint import PEP257_IGNORE    # the default run's list (ament's, D212 -> D213)

    assert main.main(argv=FILES + ["--ignore", *PEP257_IGNORE]) == 0, "pep257 errors (see above)"


@pytest.mark.linter
def test_copyright():
    main = pytest.importorskip("ament_copyright.main", reason="ament_copyright is not installed")
    assert main.main(argv=FILES) == 0, "copyright or license header missing (see above)"
