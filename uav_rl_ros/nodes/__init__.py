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

"""The ROS 2 node suite: sim_node, policy_node and trainer_node.

Each node is two modules. ``*_core.py`` holds the node's logic as plain Python that takes
and returns plain values (lists, floats, dicts) and is unit tested without middleware;
``*_node.py`` is the thin wrapper that declares parameters, turns messages into calls on
the core and the core's answers into messages, through :mod:`uav_rl_ros.transport` only.
Topic contracts: ``msg_docs/topics.md``; parameters: ``msg_docs/nodes.md``.
"""
