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

"""setup.py declares what the package imports, and the test-only packages sit in the test extra."""
import ast
import re
import sys
from importlib.metadata import packages_distributions, requires
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "uav_rl_ros"
FROM_ROS = {"rclpy", "rcl_interfaces"}           # package.xml's exec_depend, not pip
# env.to_sb3 only: an extra, (extra, distribution), named here since it may not be installed
# (a ROS user's `colcon test` without it: the test failed with KeyError instead of passing).
OPTIONAL = {"stable_baselines3": ("bench", "stable-baselines3")}


def _imported_top_level() -> set:
    names = set()
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n != "uav_rl_ros"}


def _requirements():
    core, extras = set(), {}
    for req in requires("uav_rl_ros") or []:
        name = re.split(r"[<>=!~ ;\[]", req, maxsplit=1)[0].lower().replace("_", "-")
        extra = re.search(r"extra == ['\"](\w+)['\"]", req)
        (extras.setdefault(extra.group(1), set()) if extra else core).add(name)
    return core, extras


def _dist(module: str) -> str:
    if module in OPTIONAL:
        return OPTIONAL[module][1]
    found = packages_distributions().get(module)
    assert found, f"uav_rl_ros imports {module!r}, which no installed distribution provides"
    return found[0].lower().replace("_", "-")


def test_every_imported_package_is_declared():
    core, extras = _requirements()
    missing = []
    for module in sorted(_imported_top_level() - FROM_ROS):
        dist = _dist(module)
        want = extras.get(OPTIONAL[module][0], set()) if module in OPTIONAL else core
        if dist not in want:
            missing.append(f"{module} ({dist})")
    assert not missing, f"imported but not in setup.py install_requires: {missing}"


def test_nothing_declared_that_the_package_does_not_import():
    core, _ = _requirements()
    used = {_dist(m) for m in _imported_top_level() - FROM_ROS}
    assert core <= used, f"declared but never imported (move to an extra): {sorted(core - used)}"
