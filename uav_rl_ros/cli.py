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

"""The `uav-rl` command line: one subcommand per job (`uav-rl --help` lists them).

The subcommands are listed in `uav_rl_ros.commands.COMMAND_MODULES`; each module defines
its `COMMANDS` (see `uav_rl_ros.commands.common.Subcommand`). This module only builds the
parser and turns user errors into one line on stderr and exit code 2, never a traceback.

    uav-rl optimal --scenario heterogeneous --seed 3
    uav-rl eval --policy es --scenario two-stage --episodes 50 --seed 1 --json
    python -m uav_rl_ros.cli eval --policy hover --scenario my_users.yaml --episodes 5
"""
from __future__ import annotations

import argparse
import os
import sys

from .commands import load_commands, version
from .commands.common import CliError, Subcommand
from .policy_registry import PolicySpecError
from .scenarios import ScenarioError

PROG = "uav-rl"
SUBCOMMANDS: dict[str, Subcommand] = load_commands()

__all__ = ["PROG", "SUBCOMMANDS", "CliError", "OneLineParser", "Subcommand", "build_parser",
           "main"]


class OneLineParser(argparse.ArgumentParser):
    """argparse, but an error is one line (the usage block would bury the bad value)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


_Parser = OneLineParser


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="UAV trajectory design with reinforcement learning "
                                            "(Yin et al.): simulate, solve, evaluate.",
                     epilog=f"run '{PROG} COMMAND --help' for each command's options and an "
                            "example",
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"{PROG} {version()}")
    subs = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for sub in SUBCOMMANDS.values():
        p = subs.add_parser(sub.name, help=sub.help, description=sub.description,
                            epilog="example:\n" + "\n".join(
                                "  " + line for line in sub.example.splitlines()),
                            formatter_class=argparse.RawDescriptionHelpFormatter)
        sub.add_arguments(p)
        p.set_defaults(_subcommand=sub, _parser=p)
    return parser


def main(argv: list[str] | None = None) -> int:
    args, extra = build_parser().parse_known_args(argv)
    if extra:   # blame the subcommand whose options these are not ('uav-rl replay: error: ...')
        args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        rc = args._subcommand.run(args)
    except (CliError, ScenarioError, PolicySpecError) as e:
        print(f"{PROG} {args.command}: error: {e}", file=sys.stderr)
        return getattr(e, "code", 2)
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:   # `uav-rl eval ... | head`: the reader left, nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # no second error at exit
        return 1
    return 0 if rc is None else int(rc)


if __name__ == "__main__":
    sys.exit(main())
