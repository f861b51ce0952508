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

"""What every `uav-rl` subcommand shares: the Subcommand record, CliError, argument types.

A subcommand module defines `COMMANDS = (Subcommand(...), ...)` and is listed in
`uav_rl_ros.commands.COMMAND_MODULES`; `run(args)` returns the exit code. User mistakes
(a bad scenario, a bad count, an unknown policy, a missing file) end as one line on
stderr and exit code 2, never a traceback: raise `CliError`, or use the argument types
below, which report through argparse.
"""
from __future__ import annotations

import argparse
import math
import os
import tempfile
from dataclasses import dataclass
from typing import Callable

from ..policy_registry import POLICIES, PolicySpecError, check_policy_spec, file_problem
from ..scenarios import BUILTIN, MAX_SEED, Scenario, ScenarioError, load_scenario


class CliError(Exception):
    """A user error: printed as one line on stderr, exit code `code` (2 unless said otherwise)."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class Subcommand:
    name: str
    help: str
    """One line for `uav-rl --help`."""
    description: str
    """What the subcommand does, for `uav-rl NAME --help`."""
    example: str
    """One or more example command lines, shown under 'example:' in its --help."""
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int | None]


# ---------------------------------------------------------------------------- argument types

def _int_at_least(low: int, what: str, high: int | None = None):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {text!r}")
        if high is not None and v > high:
            raise argparse.ArgumentTypeError(f"must be <= {high}, got {text!r}")
        return v
    return parse


positive_int = _int_at_least(1, "a positive integer")
"""argparse type: an integer >= 1."""
seed_int = _int_at_least(0, "an integer >= 0", MAX_SEED)
"""argparse type: a seed, an integer in [0, MAX_SEED]."""


def positive_float(text: str) -> float:
    """Argparse type: a finite number > 0 (a timeout, a time budget)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def existing_file(text: str) -> str:
    """Argparse type: a path to a file that exists (a directory is named as such)."""
    why = file_problem(text)
    if why:
        raise argparse.ArgumentTypeError(f"{text!r}: {why}")
    return text


def unwritable(path: str) -> str | None:
    """Say why no file or folder could be written at ``path``, or None.

    Its nearest existing ancestor is a file, or nothing can be created in it (tried with a
    probe file, removed at once: permission bits say nothing for root, nor for /proc or a
    read-only mount). An existing file must open for appending; an existing folder must
    take a file. Checked before the work.
    """
    here = os.path.abspath(path)
    if os.path.isfile(here):
        try:
            with open(here, "ab"):
                pass
        except OSError as e:
            return f"cannot write {here!r} ({e.strerror or e})"
        return None
    while not os.path.exists(here):
        up = os.path.dirname(here)
        if up == here:
            return None
        here = up
    if not os.path.isdir(here):
        return f"{here!r} is a file, not a folder"
    try:
        fd, probe = tempfile.mkstemp(prefix=".uav-rl-probe-", dir=here)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        return f"cannot write in {here!r} ({e.strerror or e})"
    return None


def out_dir(text: str) -> str:
    """Argparse type: an output folder, existing or not, but not an existing file."""
    if os.path.exists(text) and not os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text!r}: exists and is not a directory")
    why = unwritable(text)
    if why:
        raise argparse.ArgumentTypeError(f"{text!r}: {why}")
    return text


def figure_file(text: str) -> str:
    """Argparse type: a figure to write; its suffix picks the format (none: .png is added)."""
    if os.path.isdir(text):
        raise argparse.ArgumentTypeError(
            f"{text!r}: is a directory; give a file name such as run.png")
    why = unwritable(text)
    if why:
        raise argparse.ArgumentTypeError(f"{text!r}: {why}")
    ext = os.path.splitext(text)[1]
    if not ext:
        # What matplotlib writes anyway, so the path printed is the file written.
        return text + ".png"
    from matplotlib.backend_bases import FigureCanvasBase
    formats = FigureCanvasBase.get_supported_filetypes()
    if ext[1:].lower() not in formats:
        raise argparse.ArgumentTypeError(
            f"{text!r}: cannot draw a {ext!r} file "
            f"(use one of {', '.join('.' + f for f in sorted(formats))})")
    return text


def scenario_arg(text: str) -> Scenario:
    """Argparse type: a built-in scenario name or a path to a YAML/JSON scenario file."""
    try:
        return load_scenario(text)
    except ScenarioError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def policy_arg(text: str) -> str:
    """Argparse type: a policy spec; checks the name and that a dpg checkpoint file exists."""
    try:
        return check_policy_spec(text)
    except PolicySpecError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_scenario_argument(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--scenario", type=scenario_arg, required=required, metavar="S",
                   help=f"built-in name ({', '.join(BUILTIN)}) or a YAML/JSON scenario file")


def add_seed_argument(p: argparse.ArgumentParser, default: int = 0) -> None:
    p.add_argument("--seed", type=seed_int, default=default, metavar="N",
                   help=f"seed of the user draws (the same seed gives every policy the same "
                        f"users; default {default})")


def add_json_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true",
                   help="print one JSON object on stdout instead of text")


__all__ = ["CliError", "Subcommand", "POLICIES", "positive_int", "positive_float", "seed_int",
           "existing_file", "out_dir", "unwritable", "figure_file", "scenario_arg", "policy_arg",
           "add_scenario_argument", "add_seed_argument", "add_json_argument"]
