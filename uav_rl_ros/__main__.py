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

"""`uav-rl` (and `python -m uav_rl_ros`): the command line, with Ctrl-C covered from its start.

The CLI imports numpy, torch and cvxpy before its own main can catch KeyboardInterrupt; a
Ctrl-C in that first second printed a traceback (seen as `uav-rl launch` stopped 0.3 s after
it started). Here nothing heavy is imported before the guard.
"""
import sys


def main() -> int:
    try:
        from uav_rl_ros.cli import main as cli_main
        return cli_main()
    except KeyboardInterrupt:
        print('uav-rl: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
