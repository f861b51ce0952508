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

"""Fly the default scenario with sim_node and policy_node (and trainer_node).

The ROS-free equivalent is ``uav-rl launch``.

    ros2 launch uav_rl_ros tracking.launch.py
    ros2 launch uav_rl_ros tracking.launch.py with_trainer:=true namespace:=/uav2
    ros2 launch uav_rl_ros tracking.launch.py sim_node_params:=my_sim.yaml
    ros2 launch uav_rl_ros tracking.launch.py namespace:=/uav2 clock_topic:=/uav2/clock

Each node gets the ``ros__parameters`` of its params file (by default the package's
``config/<node>.yaml``) whose keys match its full name or its bare ``/<node>``, merged
in file order as rclpy merges them. They are read here and handed to the node as a
dictionary, which launch_ros writes out under the ``/**`` key, so they apply under any
``namespace``.
When sim_node exits the launch shuts down: with code 0 after ``exit_when_done``, and
with an error (``ros2 launch`` exits non-zero) when sim_node failed, e.g. exit 2 on a
bad parameter. Any other node that fails (policy_node on a bad parameter, trainer_node on
a checkpoint that does not fit) ends the launch with an error too, as ``uav-rl launch``
does: a simulator left waiting for moves that never come would look like a hang.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler, Shutdown)
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from uav_rl_ros.param_files import clock_remapping, params_for_node
import yaml

NODES = ('sim_node', 'policy_node', 'trainer_node')


class BadParamsFile(RuntimeError):
    """A <node>_params file that cannot be read as ROS parameters: the launch ends (exit 1)."""


def read_params_file(argument, path):
    """Return the mapping in a parameters file; raise BadParamsFile (one line) otherwise."""
    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except OSError as e:
        raise BadParamsFile(f'{argument}:={path}: cannot read it: {e.strerror or e}') from None
    except yaml.YAMLError as e:
        where = getattr(e, 'problem_mark', None)
        at = f' (line {where.line + 1})' if where is not None else ''
        raise BadParamsFile(f'{argument}:={path}: not YAML{at}') from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        # Taken as empty, it started the node on its defaults without a word.
        raise BadParamsFile(f'{argument}:={path}: holds a {type(data).__name__}, not a '
                            'mapping of node names to ros__parameters')
    return data


def _parameters(name, namespace, context):
    argument = f'{name}_params'
    path = LaunchConfiguration(argument).perform(context)
    data = read_params_file(argument, path)
    fqn = f'/{namespace.strip("/")}/{name}' if namespace.strip('/') else f'/{name}'
    # its full name and its bare name: a /sim_node: file still applies under namespace:=/uav2
    try:
        return [params_for_node(data, fqn, f'/{name}')]
    except ValueError as e:
        # which argument and file, as for a file that cannot be read (a training config
        # given as a params file said only "'name' is neither a node name ...")
        raise BadParamsFile(f'{argument}:={path}: {e}') from None


class BadLaunchArgument(RuntimeError):
    """A launch argument with a value it cannot take: the launch ends (exit 1), one line."""


def launch_bool(argument, text):
    """Read a true/false launch argument as launch's IfCondition reads one."""
    value = text.strip().lower()
    if value not in ('true', 'false', '1', '0'):
        # Read as false, with_trainer:=ture started no trainer without a word.
        raise BadLaunchArgument(f'{argument}:={text}: expected true or false (or 1 / 0)')
    return value in ('true', '1')


def _nodes(context):
    namespace = LaunchConfiguration('namespace').perform(context)
    with_trainer = launch_bool('with_trainer',
                               LaunchConfiguration('with_trainer').perform(context))
    try:
        remappings = clock_remapping(LaunchConfiguration('clock_topic').perform(context))
    except ValueError as e:
        raise BadLaunchArgument(f'clock_topic: {e}') from None
    names = NODES if with_trainer else NODES[:2]
    actions = []
    for name in names:
        node = Node(package='uav_rl_ros', executable=name, name=name, namespace=namespace,
                    parameters=_parameters(name, namespace, context), output='screen',
                    emulate_tty=True, remappings=remappings)
        actions.append(node)
        handler = _sim_node_exited if name == 'sim_node' else _node_exited(name)
        actions.append(RegisterEventHandler(OnProcessExit(target_action=node,
                                                          on_exit=handler)))
    return actions


class EssentialNodeFailed(RuntimeError):
    """A node ended with an error: the launch ends, and ``ros2 launch`` exits 1."""


def _failed(name, event, context):
    if getattr(context, 'is_shutdown', False):
        return None         # stopping anyway (Ctrl-C, sim_node done): nothing to add
    # An exception raised here makes the launch service shut down and return 1 (a
    # Shutdown action alone would end the launch with 0).
    raise EssentialNodeFailed(f'{name} exited with code {event.returncode}')


def _sim_node_exited(event, context):
    if event.returncode == 0:
        return [Shutdown(reason='sim_node exited')]
    return _failed('sim_node', event, context)


def _node_exited(name):
    def on_exit(event, context):
        return None if event.returncode == 0 else _failed(name, event, context)
    return on_exit


def generate_launch_description():
    config = os.path.join(get_package_share_directory('uav_rl_ros'), 'config')
    arguments = [
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of every node, e.g. /uav2'),
        DeclareLaunchArgument('with_trainer', default_value='false',
                              description='also start trainer_node (true or false)'),
        DeclareLaunchArgument('clock_topic', default_value='/clock',
                              description="sim_node's clock, absolute as every simulator's; "
                                          'give a second launch its own, e.g. /uav2/clock'),
    ]
    for name in NODES:
        arguments.append(DeclareLaunchArgument(
            f'{name}_params', default_value=os.path.join(config, f'{name}.yaml'),
            description=f'params file of {name} (ros__parameters format)'))
    return LaunchDescription(arguments + [OpaqueFunction(function=_nodes)])
