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

"""The nodes' console entry points (`ros2 run uav_rl_ros sim_node`, ...).

A node module imports numpy, torch or the middleware before its main can install the
signal handlers of `transport.run_node`; a Ctrl-C in that second used to end in a
KeyboardInterrupt traceback and exit 130. Here the handlers come first, before any of
those imports, so a SIGINT or SIGTERM at start-up is the same quiet exit 0 as later.

The handler here only notes the signal. It used to raise SystemExit, which lands at any
bytecode of those imports: inside cyclonedds' class set-up Python turned it into a
RuntimeError traceback (exit 1), and where an import swallowed it the node went on
running with Ctrl-C spent (both seen on the real Jazzy under `ros2 run`).
"""
import importlib
import signal
import sys

_signalled = False


def _note(signum, frame):
    global _signalled
    _signalled = True


def _run(module: str):
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _note)
    node = importlib.import_module(f'uav_rl_ros.nodes.{module}')
    from uav_rl_ros.transport.common import (ignore_exit_signals, install_signal_handlers,
                                             shutdown_event)

    # From here a signal asks run_node for a clean stop, which it checks before it builds
    # the node and before it spins; one that came during the imports does the same
    # (signals ignored first: a handler run inside Event.set would wait on its lock).
    install_signal_handlers()
    if _signalled:
        ignore_exit_signals()
        shutdown_event.set()
    return node.main()


def sim_node():
    return _run('sim_node')


def policy_node():
    return _run('policy_node')


def trainer_node():
    return _run('trainer_node')


def replay_node():
    return _run('replay_node')


def recorder_node():
    return _run('recorder_node')


NODES = ('sim_node', 'policy_node', 'trainer_node', 'replay_node', 'recorder_node')

if __name__ == '__main__':
    # `python -m uav_rl_ros.nodes.entry sim_node --ros-args ...`: how `uav-rl launch` and
    # `uav-rl demo` start a node, with the same early handlers as its console script, and
    # with the node's own name in its error lines.
    if len(sys.argv) < 2 or sys.argv[1] not in NODES:
        print(f"usage: python -m uav_rl_ros.nodes.entry {{{','.join(NODES)}}} [--ros-args ...]",
              file=sys.stderr)
        sys.exit(2)
    name = sys.argv.pop(1)
    sys.argv[0] = name
    sys.exit(_run(name))
