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

"""No import runs back up: a module imports only from its own layer or the ones below.

The layers, lowest first. Every import counts, the lazy ones inside functions too: a
lazy import back up is still a cycle, only deferred.
"""
import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "uav_rl_ros"

LAYERS = [
    # the model: physics, users, the simulator, the baselines and the optimum, plots
    ("core", ["channel", "channel_map", "loaders", "scenarios", "sim", "symmetry", "features", "baselines",
              "optimal", "evaluate", "plots", "progress", "param_files"]),
    # storage (rosbag2 MCAP) and the middleware, neither knowing of the other or of learning
    # ROS 2 message types, their type hashes and the CDR codec, below storage and middleware
    ("wire", ["wire"]),
    ("storage", ["bag", "transport"]),
    ("learner", ["learner"]),
    # what builds a policy from a name, and the gymnasium face of the simulator
    ("registry", ["policy_registry", "env"]),
    ("nodes", ["nodes"]),
    # the subcommands of uav-rl, listed in commands/__init__.py
    ("commands", ["commands", "figures", "demo", "launch_local"]),
    ("cli", ["cli", "__main__"]),
]
LEVEL = {f"uav_rl_ros.{name}": i for i, (_, names) in enumerate(LAYERS) for name in names}


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        yield ".".join(parts), path, is_pkg


def _layer(module: str):
    """The layer index of a uav_rl_ros module (longest listed prefix), None for the package root."""
    parts = module.split(".")
    for n in range(len(parts), 1, -1):
        got = LEVEL.get(".".join(parts[:n]))
        if got is not None:
            return got
    return None


def _imports(module: str, path: Path, is_pkg: bool):
    """(line, imported uav_rl_ros module) for every import in the file, absolute or relative."""
    package = module if is_pkg else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            yield node.lineno, target
            for alias in node.names:   # `from .. import transport` imports a module
                yield node.lineno, f"{target}.{alias.name}"


def test_every_module_has_a_layer():
    missing = [m for m, _, _ in _modules() if m != "uav_rl_ros" and _layer(m) is None]
    assert not missing, f"put these modules in a layer of LAYERS: {missing}"


@pytest.mark.parametrize("module, path, is_pkg", list(_modules()), ids=lambda v: str(v))
def test_no_import_from_a_lower_layer_to_a_higher_one(module, path, is_pkg):
    mine = _layer(module)
    if mine is None:
        return
    up = []
    for line, target in _imports(module, path, is_pkg):
        if not target.startswith("uav_rl_ros."):
            continue
        theirs = _layer(target)
        if theirs is not None and theirs > mine:
            up.append(f"{path.name}:{line} imports {target} ({LAYERS[theirs][0]} is above {LAYERS[mine][0]})")
    assert not up, "\n".join(up)


def test_the_check_sees_an_import_back_up(tmp_path):
    """The checker itself: a lazy relative import from the bag up into the cli is found."""
    f = tmp_path / "x.py"
    f.write_text("def f():\n    from ..cli import main\n")
    assert ("uav_rl_ros.cli" in {t for _, t in _imports("uav_rl_ros.bag.x", f, False)})
    assert _layer("uav_rl_ros.cli") > _layer("uav_rl_ros.bag.x")
