# Copyright 2025 uav_rl_ros maintainers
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

"""``uav-rl launch``: the ROS-free equivalent of ``ros2 launch uav_rl_ros tracking.launch.py``.

Starts sim_node and policy_node (and trainer_node with ``--with-trainer``) as separate
OS processes, each with its params file from the package's ``config/`` directory, the
same files the launch file passes. ``-p node:name:=value`` overrides one parameter of one
node. SIGINT and SIGTERM are forwarded to every node; when sim_node exits (for instance
after ``-p sim_node:episodes:=5 -p sim_node:exit_when_done:=true``) the others are
stopped and the launcher exits with sim_node's exit code. A node that fails (non-zero
exit) stops the whole launch.
"""

import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import yaml

from .commands.common import CliError, Subcommand
from .policy_registry import file_problem
from .scenarios import config_dir
from .param_files import clock_remapping, params_for_node

NODES = ('sim_node', 'policy_node', 'trainer_node')
STOP_TIMEOUT_S = 10.0
"""How long a node gets to exit after SIGINT before it is killed."""
RESEND_S = 0.5
"""A stop signal is sent again this often until the nodes have exited (see _start_deaf)."""


def parse_override(text: str, nodes) -> tuple:
    """'node:name:=value' -> (node, 'name:=value'); raise CliError naming the bad text."""
    node, sep, rest = text.partition(':')
    if not sep or ':=' not in rest or not rest.split(':=', 1)[0]:
        raise CliError(f'-p {text!r}: expected NODE:NAME:=VALUE, e.g. sim_node:episodes:=5')
    if node not in nodes:
        raise CliError(f'-p {text!r}: node {node!r} is not launched (launched: '
                       f'{", ".join(nodes)})')
    return node, rest


def _params_file(node: str, namespace: str, overrides, params_dir: Path, tmp: Path) -> str:
    """Write the node's params file: its package file plus the overrides, under its full name.

    One file per node, written here, so an override wins whatever keys the package file
    uses (rcl gives a later-matching key precedence, so a ``-p name:=value`` could lose to
    a ``/**/sim_node:`` key); the file's keys are matched against the node's full name and
    its bare ``/<node>`` (the package file is for this node, whatever the namespace).
    """
    path = params_dir / f'{node}.yaml'
    why = file_problem(str(path))
    if why:
        raise CliError(f'params file {str(path)!r}: {why}')
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise CliError(f'params file {str(path)!r}: cannot be parsed: '
                       f"{' '.join(str(exc).split())}") from None
    fqn = f'{namespace.rstrip("/")}/{node}'
    try:
        params = params_for_node(data if isinstance(data, dict) else {}, fqn, f'/{node}')
    except ValueError as exc:         # a node key rcl would refuse
        raise CliError(f'params file {str(path)!r}: {exc}') from None
    for target, assignment in overrides:
        if target == node:
            name, _, text = assignment.partition(':=')
            try:
                value = yaml.safe_load(text)   # rcl types -p values as YAML scalars
            except yaml.YAMLError:
                value = text
            params[name] = '' if value is None else value
    out = tmp / f'{node}.yaml'
    out.write_text(yaml.safe_dump({fqn: {'ros__parameters': params}}))
    return str(out)


def node_commands(nodes, overrides, namespace: str, params_dir, tmp: Path,
                  clock_topic: str = '/clock') -> dict:
    """{node: argv} for each node: ``python -m uav_rl_ros.nodes.entry <node> --ros-args ...``.

    Through `nodes.entry`, as `ros2 run` starts them: its signal handlers come before the
    node's imports, so a Ctrl-C in the first second is a quiet exit 0, not a traceback.
    """
    params_dir = Path(params_dir) if params_dir else config_dir()
    if namespace and not namespace.startswith('/'):
        namespace = '/' + namespace
    try:
        remaps = clock_remapping(clock_topic)
    except ValueError as e:
        raise CliError(f'--clock-topic: {e}') from None
    cmds = {}
    for node in nodes:
        argv = [sys.executable, '-m', 'uav_rl_ros.nodes.entry', node, '--ros-args',
                '--params-file', _params_file(node, namespace, overrides, params_dir, tmp)]
        if namespace:
            argv += ['-r', f'__ns:={namespace}']
        for old, new in remaps:
            argv += ['-r', f'{old}:={new}']
        cmds[node] = argv
    return cmds


def _stop(procs: dict, sig=signal.SIGINT):
    """Stop the nodes: `sig`, sent again every RESEND_S, and SIGKILL after STOP_TIMEOUT_S."""
    deadline = time.monotonic() + STOP_TIMEOUT_S
    while True:
        alive = [p for p in procs.values() if p.poll() is None]
        if not alive:
            return
        if time.monotonic() >= deadline:
            for proc in alive:
                print(f'uav-rl launch: pid {proc.pid} did not stop within {STOP_TIMEOUT_S:g} s '
                      'of the signal; killed', file=sys.stderr)
                proc.kill()
                proc.wait()
            return
        for proc in alive:
            proc.send_signal(sig)
        for proc in alive:
            try:
                proc.wait(timeout=max(0.01, min(RESEND_S, deadline - time.monotonic())))
            except subprocess.TimeoutExpired:
                pass


def _start_deaf():
    # In the child before exec: SIGINT/SIGTERM ignored (SIG_IGN survives exec) until the
    # node's entry point installs its handlers, so a signal in the interpreter's first
    # milliseconds is dropped (launch() sends it again) instead of a KeyboardInterrupt
    # traceback from inside `import signal`.
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)


def launch(cmds: dict) -> int:
    """Run the nodes until sim_node exits or a node fails; return the exit code."""
    procs = {}
    stopping = []
    # A node killed by the signal it was sent (by a default handler) stopped as asked.
    asked = (-signal.SIGINT, -signal.SIGTERM)

    def forward(signum, frame):
        stopping.append(signum)          # the loop below passes it on (_stop), within 0.1 s

    previous = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for node, argv in cmds.items():
            if stopping:
                break            # Ctrl-C while starting: start no more
            # Own session: a Ctrl-C reaches each node once, through forward().
            procs[node] = subprocess.Popen(argv, start_new_session=True, preexec_fn=_start_deaf)
            print(f'uav-rl launch: started {node} (pid {procs[node].pid})', file=sys.stderr)
        while True:
            if stopping:
                # _stop sends the signal, again for a node that was still starting
                # (_start_deaf), and kills what has not stopped in time.
                _stop(procs, stopping[0])
                # sim_node's code, else the first other failure; killed by the signal sent
                # (a node still starting) is a clean stop.
                codes = [p.returncode for n, p in procs.items() if n == 'sim_node']
                codes += [p.returncode for n, p in procs.items() if n != 'sim_node']
                return next((rc for rc in codes if rc != 0 and rc not in asked), 0)
            sim_rc = procs['sim_node'].poll()
            if sim_rc is not None:
                others = {n: p for n, p in procs.items() if n != 'sim_node'}
                _stop(others)
                return sim_rc
            for node, proc in procs.items():
                rc = proc.poll()
                if rc is not None and rc != 0:
                    print(f'uav-rl launch: {node} exited with code {rc}; stopping the others',
                          file=sys.stderr)
                    _stop({n: p for n, p in procs.items() if n != node})
                    return rc
            time.sleep(0.1)
    finally:
        _stop(procs)
        for s, handler in previous.items():
            signal.signal(s, handler)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--with-trainer', action='store_true',
                   help='also start trainer_node (learns online, policy_node reloads its '
                        'checkpoints)')
    p.add_argument('-p', '--param', action='append', default=[], metavar='NODE:NAME:=VALUE',
                   help='override one parameter of one node, e.g. sim_node:episodes:=5 '
                        '(repeatable)')
    p.add_argument('--namespace', default='', metavar='NS',
                   help='run every node in namespace NS (as -r __ns:=NS), e.g. /uav2')
    p.add_argument('--clock-topic', default='/clock', metavar='TOPIC',
                   help="sim_node's clock, absolute as every simulator's (default /clock); "
                        'a second launch in another namespace needs its own, e.g. /uav2/clock')
    p.add_argument('--params-dir', default=None, metavar='DIR',
                   help='directory of sim_node.yaml, policy_node.yaml, trainer_node.yaml '
                        "(default: the package's config/)")


def _run(args: argparse.Namespace) -> int:
    nodes = NODES if args.with_trainer else NODES[:2]
    overrides = [parse_override(text, nodes) for text in args.param]
    with tempfile.TemporaryDirectory(prefix='uav_rl_launch_') as tmp:
        cmds = node_commands(nodes, overrides, args.namespace, args.params_dir, Path(tmp),
                             args.clock_topic)
        env_note = os.environ.get('ROS_DOMAIN_ID', '0')
        print(f'uav-rl launch: {", ".join(nodes)} on ROS_DOMAIN_ID {env_note}',
              file=sys.stderr)
        return launch(cmds)


COMMAND = Subcommand(
    'launch',
    help='start sim_node and policy_node (and trainer_node) as separate processes',
    description='The ROS-free equivalent of `ros2 launch uav_rl_ros tracking.launch.py`: '
                'start the nodes\nas separate OS processes with the params files of the '
                "package's config/ directory,\nforward Ctrl-C to them and exit when "
                'sim_node exits (with its exit code).',
    example='uav-rl launch\n'
            'uav-rl launch -p policy_node:policy:=es -p sim_node:slot_rate:=20.0\n'
            'uav-rl launch --with-trainer -p trainer_node:out_dir:=runs/live\n'
            'uav-rl launch --namespace /uav2 --clock-topic /uav2/clock\n'
            'uav-rl launch -p sim_node:episodes:=3 -p sim_node:exit_when_done:=true',
    add_arguments=_arguments,
    run=_run,
)
COMMANDS = (COMMAND,)
