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

"""The `uav-rl` subcommands, listed in one place.

Each module named in `COMMAND_MODULES` defines `COMMANDS`, a tuple of
`common.Subcommand`; `uav_rl_ros.cli` builds its parser from them in this order. The
modules sit above the library (scenarios, learner, bag, nodes) and below the command line.
"""
from __future__ import annotations

import importlib

COMMAND_MODULES: tuple[str, ...] = (
    "uav_rl_ros.commands.solve",       # optimal, eval
    "uav_rl_ros.commands.train",       # train
    "uav_rl_ros.commands.replay",      # replay
    "uav_rl_ros.figures",              # figures
    "uav_rl_ros.demo",                 # demo
    "uav_rl_ros.launch_local",         # launch
)


def load_commands() -> dict:
    """{name: Subcommand} of every listed module, in the listed order."""
    out = {}
    for mod in COMMAND_MODULES:
        for sub in importlib.import_module(mod).COMMANDS:
            out[sub.name] = sub
    return out


def version() -> str:
    """Return the installed package's version, from setup.py, or 'unknown' in a bare tree."""
    from importlib.metadata import PackageNotFoundError, version as _version
    try:
        return _version("uav_rl_ros")
    except PackageNotFoundError:
        return "unknown"
