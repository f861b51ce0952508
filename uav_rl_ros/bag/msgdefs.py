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

"""ROS 2 Jazzy message definitions of the tracking topics, in rosbag2's MCAP schema form.

rosbag2 stores, for every topic type, the root ``.msg`` text followed by each
dependency after a line of 80 ``=`` and ``MSG: pkg/Type``. Readers that have no ROS
install (Foxglove, ``mcap_ros2``, rosbags) decode a bag from that text alone, so it has
to be complete. The texts below carry the fields, constants and defaults of the Jazzy
interfaces (upstream comments left out); ``test_bag_msgdefs`` checks them against the
Jazzy type store of rosbags, and the RIHS01 hashes against ones computed from it.
"""

import re

from ..wire.msgs import TYPE_HASHES as ALL_TYPE_HASHES


SEPARATOR = '=' * 80

# Each type's own definition; field types name other packages as ``pkg/Type``.
_OWN = {
    'builtin_interfaces/msg/Time': 'int32 sec\nuint32 nanosec\n',
    'builtin_interfaces/msg/Duration': 'int32 sec\nuint32 nanosec\n',
    'std_msgs/msg/Header': 'builtin_interfaces/Time stamp\nstring frame_id\n',
    'std_msgs/msg/String': 'string data\n',
    'std_msgs/msg/Float64': 'float64 data\n',
    'std_msgs/msg/ColorRGBA': 'float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n',
    'std_msgs/msg/MultiArrayDimension': 'string label\nuint32 size\nuint32 stride\n',
    'std_msgs/msg/MultiArrayLayout': (
        'std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n'),
    'std_msgs/msg/Float64MultiArray': 'std_msgs/MultiArrayLayout layout\nfloat64[] data\n',
    'geometry_msgs/msg/Vector3': 'float64 x\nfloat64 y\nfloat64 z\n',
    'geometry_msgs/msg/Point': 'float64 x\nfloat64 y\nfloat64 z\n',
    'geometry_msgs/msg/Quaternion': 'float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n',
    'geometry_msgs/msg/Pose': (
        'geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n'),
    'geometry_msgs/msg/PoseStamped': 'std_msgs/Header header\ngeometry_msgs/Pose pose\n',
    'geometry_msgs/msg/PointStamped': 'std_msgs/Header header\ngeometry_msgs/Point point\n',
    'geometry_msgs/msg/Twist': 'geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n',
    'nav_msgs/msg/Path': 'std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n',
    'sensor_msgs/msg/CompressedImage': 'std_msgs/Header header\nstring format\nuint8[] data\n',
    'visualization_msgs/msg/UVCoordinate': 'float32 u\nfloat32 v\n',
    'visualization_msgs/msg/MeshFile': 'string filename\nuint8[] data\n',
    'visualization_msgs/msg/Marker': (
        'int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\n'
        'int32 LINE_STRIP=4\nint32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\n'
        'int32 POINTS=8\nint32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\n'
        'int32 TRIANGLE_LIST=11\nint32 ARROW_STRIP=12\n'
        'int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n'
        'std_msgs/Header header\n'
        'string ns\n'
        'int32 id\n'
        'int32 type\n'
        'int32 action\n'
        'geometry_msgs/Pose pose\n'
        'geometry_msgs/Vector3 scale\n'
        'std_msgs/ColorRGBA color\n'
        'builtin_interfaces/Duration lifetime\n'
        'bool frame_locked\n'
        'geometry_msgs/Point[] points\n'
        'std_msgs/ColorRGBA[] colors\n'
        'string texture_resource\n'
        'sensor_msgs/CompressedImage texture\n'
        'visualization_msgs/UVCoordinate[] uv_coordinates\n'
        'string text\n'
        'string mesh_resource\n'
        'visualization_msgs/MeshFile mesh_file\n'
        'bool mesh_use_embedded_materials\n'),
    'visualization_msgs/msg/MarkerArray': 'visualization_msgs/Marker[] markers\n',
}

# The types of the topics in msg_docs/topics.md, and their RIHS01 type hashes (one
# table for the package, in ``wire.msgs``).
TRACKING_TYPES = (
    'geometry_msgs/msg/Twist', 'std_msgs/msg/Float64MultiArray', 'std_msgs/msg/Float64',
    'geometry_msgs/msg/PointStamped', 'nav_msgs/msg/Path', 'visualization_msgs/msg/MarkerArray',
    'std_msgs/msg/String',
)
TYPE_HASHES = {name: ALL_TYPE_HASHES[name] for name in TRACKING_TYPES}

_FIELD_TYPE = re.compile(r'^\s*([A-Za-z0-9_]+/[A-Za-z0-9_]+)')


def full_name(short: str) -> str:
    """Return ``pkg/msg/Type`` for ``pkg/Type`` (and leave a full name alone)."""
    parts = short.split('/')
    return short if len(parts) == 3 else f'{parts[0]}/msg/{parts[1]}'


def short_name(ros_type: str) -> str:
    """Return ``pkg/Type`` for ``pkg/msg/Type``, the form of rosbag2's ``MSG:`` lines."""
    pkg, _, name = ros_type.split('/')
    return f'{pkg}/{name}'


def dependencies(ros_type: str) -> list:
    """Return every type ``ros_type`` depends on, depth first in field order, once each."""
    seen = []

    def visit(name):
        for line in _OWN[name].splitlines():
            match = _FIELD_TYPE.match(line)
            if match:
                dep = full_name(match.group(1))
                if dep not in seen:
                    seen.append(dep)
                    visit(dep)

    visit(ros_type)
    return seen


def msgdef(ros_type: str) -> str:
    """Return the full ros2msg schema text of ``ros_type`` (``pkg/msg/Type``).

    Raises KeyError for a type this module does not define.
    """
    parts = [_OWN[ros_type]]
    for dep in dependencies(ros_type):
        parts.append(f'{SEPARATOR}\nMSG: {short_name(dep)}\n{_OWN[dep]}')
    return ''.join(parts)


def known_types() -> tuple:
    """Return every type whose definition this module holds."""
    return tuple(_OWN)


MSGDEFS = {name: msgdef(name) for name in TRACKING_TYPES}
