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

"""ROS 2 Jazzy message types as Cyclone DDS ``IdlStruct`` classes.

These are the types the suite puts on the wire when rclpy is absent. Each class carries
the DDS type name that rmw_cyclonedds derives from the ROS name
(``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_``), field names and
order from the Jazzy ``.msg`` files, and field defaults so that ``Twist()`` and
``Twist(linear=Vector3(x=1.0))`` work as with rclpy's generated classes. Payloads are
XCDR1 (plain CDR) with the 4-byte little-endian encapsulation header ``00 01 00 00``.

Message constants (``Marker.ARROW`` ...) are plain class attributes, not fields.
``TYPE_HASHES`` holds the RIHS01 hashes rmw puts in endpoint USER_DATA; a test recomputes
them with rosbags.
"""

from dataclasses import dataclass, field
import types

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

from . import cdr

__all__ = [
    'TYPES', 'TYPE_HASHES', 'SERVICES', 'dds_type_name', 'serialize', 'deserialize',
    'ros_type_name', 'normalize_type_name',
]


def normalize_type_name(ros_type: str) -> str:
    """Accept ``pkg/Name`` as well as ``pkg/msg/Name``; return the long form."""
    parts = ros_type.split('/') if isinstance(ros_type, str) else []
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'not a ROS message type name: {ros_type!r}')
    return '/'.join(parts)


def dds_type_name(ros_type: str) -> str:
    """``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_`` (rmw_cyclonedds naming)."""
    pkg, kind, name = normalize_type_name(ros_type).split('/')
    return f'{pkg}::{kind}::dds_::{name}_'


# --- builtin_interfaces -------------------------------------------------------------

@dataclass
class Time(IdlStruct, typename='builtin_interfaces::msg::dds_::Time_'):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
class Duration(IdlStruct, typename='builtin_interfaces::msg::dds_::Duration_'):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


# --- std_msgs ------------------------------------------------------------------------

@dataclass
class Header(IdlStruct, typename='std_msgs::msg::dds_::Header_'):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ''


@dataclass
class Float64(IdlStruct, typename='std_msgs::msg::dds_::Float64_'):
    data: t.float64 = 0.0


@dataclass
class String(IdlStruct, typename='std_msgs::msg::dds_::String_'):
    data: str = ''


@dataclass
class ColorRGBA(IdlStruct, typename='std_msgs::msg::dds_::ColorRGBA_'):
    r: t.float32 = 0.0
    g: t.float32 = 0.0
    b: t.float32 = 0.0
    a: t.float32 = 0.0


@dataclass
class MultiArrayDimension(IdlStruct, typename='std_msgs::msg::dds_::MultiArrayDimension_'):
    label: str = ''
    size: t.uint32 = 0
    stride: t.uint32 = 0


@dataclass
class MultiArrayLayout(IdlStruct, typename='std_msgs::msg::dds_::MultiArrayLayout_'):
    dim: t.sequence[MultiArrayDimension] = field(default_factory=list)
    data_offset: t.uint32 = 0


@dataclass
class Float64MultiArray(IdlStruct, typename='std_msgs::msg::dds_::Float64MultiArray_'):
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: t.sequence[t.float64] = field(default_factory=list)


# --- geometry_msgs -------------------------------------------------------------------

@dataclass
class Vector3(IdlStruct, typename='geometry_msgs::msg::dds_::Vector3_'):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Twist(IdlStruct, typename='geometry_msgs::msg::dds_::Twist_'):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class Point(IdlStruct, typename='geometry_msgs::msg::dds_::Point_'):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename='geometry_msgs::msg::dds_::Quaternion_'):
    # Quaternion.msg declares w default 1 (the identity rotation), as rclpy does.
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0
    w: t.float64 = 1.0


@dataclass
class Pose(IdlStruct, typename='geometry_msgs::msg::dds_::Pose_'):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename='geometry_msgs::msg::dds_::PoseStamped_'):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class PointStamped(IdlStruct, typename='geometry_msgs::msg::dds_::PointStamped_'):
    header: Header = field(default_factory=Header)
    point: Point = field(default_factory=Point)


# --- nav_msgs ------------------------------------------------------------------------

@dataclass
class Path(IdlStruct, typename='nav_msgs::msg::dds_::Path_'):
    header: Header = field(default_factory=Header)
    poses: t.sequence[PoseStamped] = field(default_factory=list)


# --- sensor_msgs / visualization_msgs ------------------------------------------------

@dataclass
class CompressedImage(IdlStruct, typename='sensor_msgs::msg::dds_::CompressedImage_'):
    header: Header = field(default_factory=Header)
    format: str = ''
    data: t.sequence[t.uint8] = field(default_factory=list)


@dataclass
class UVCoordinate(IdlStruct, typename='visualization_msgs::msg::dds_::UVCoordinate_'):
    u: t.float32 = 0.0
    v: t.float32 = 0.0


@dataclass
class MeshFile(IdlStruct, typename='visualization_msgs::msg::dds_::MeshFile_'):
    filename: str = ''
    data: t.sequence[t.uint8] = field(default_factory=list)


@dataclass
class Marker(IdlStruct, typename='visualization_msgs::msg::dds_::Marker_'):
    # Constants of Marker.msg (not annotated, so not fields).
    ARROW = 0
    CUBE = 1
    SPHERE = 2
    CYLINDER = 3
    LINE_STRIP = 4
    LINE_LIST = 5
    CUBE_LIST = 6
    SPHERE_LIST = 7
    POINTS = 8
    TEXT_VIEW_FACING = 9
    MESH_RESOURCE = 10
    TRIANGLE_LIST = 11
    ARROW_STRIP = 12
    ADD = 0
    MODIFY = 0
    DELETE = 2
    DELETEALL = 3

    header: Header = field(default_factory=Header)
    ns: str = ''
    id: t.int32 = 0
    type: t.int32 = 0
    action: t.int32 = 0
    pose: Pose = field(default_factory=Pose)
    scale: Vector3 = field(default_factory=Vector3)
    color: ColorRGBA = field(default_factory=ColorRGBA)
    lifetime: Duration = field(default_factory=Duration)
    frame_locked: bool = False
    points: t.sequence[Point] = field(default_factory=list)
    colors: t.sequence[ColorRGBA] = field(default_factory=list)
    texture_resource: str = ''
    texture: CompressedImage = field(default_factory=CompressedImage)
    uv_coordinates: t.sequence[UVCoordinate] = field(default_factory=list)
    text: str = ''
    mesh_resource: str = ''
    mesh_file: MeshFile = field(default_factory=MeshFile)
    mesh_use_embedded_materials: bool = False


@dataclass
class MarkerArray(IdlStruct, typename='visualization_msgs::msg::dds_::MarkerArray_'):
    markers: t.sequence[Marker] = field(default_factory=list)


# --- rmw_dds_common (graph discovery) ------------------------------------------------

@dataclass
class Gid(IdlStruct, typename='rmw_dds_common::msg::dds_::Gid_'):
    # char[16] in Gid.msg; rosidl maps char to an 8-bit unsigned, and the binding
    # returns it as bytes.
    data: t.array[t.uint8, 16] = field(default_factory=lambda: bytes(16))


@dataclass
class NodeEntitiesInfo(IdlStruct, typename='rmw_dds_common::msg::dds_::NodeEntitiesInfo_'):
    node_namespace: t.bounded_str[256] = ''
    node_name: t.bounded_str[256] = ''
    reader_gid_seq: t.sequence[Gid] = field(default_factory=list)
    writer_gid_seq: t.sequence[Gid] = field(default_factory=list)


@dataclass
class ParticipantEntitiesInfo(
        IdlStruct, typename='rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_'):
    gid: Gid = field(default_factory=Gid)
    node_entities_info_seq: t.sequence[NodeEntitiesInfo] = field(default_factory=list)


# --- rosgraph_msgs, rcl_interfaces (the clock, logging and parameter API) --------------

@dataclass
class Clock(IdlStruct, typename='rosgraph_msgs::msg::dds_::Clock_'):
    clock: Time = field(default_factory=Time)


@dataclass
class Log(IdlStruct, typename='rcl_interfaces::msg::dds_::Log_'):
    DEBUG = 10
    INFO = 20
    WARN = 30
    ERROR = 40
    FATAL = 50
    stamp: Time = field(default_factory=Time)
    level: t.uint8 = 0
    name: str = ''
    msg: str = ''
    file: str = ''
    function: str = ''
    line: t.uint32 = 0


@dataclass
class ParameterValue(IdlStruct, typename='rcl_interfaces::msg::dds_::ParameterValue_'):
    type: t.uint8 = 0
    bool_value: bool = False
    integer_value: t.int64 = 0
    double_value: t.float64 = 0.0
    string_value: str = ''
    byte_array_value: t.sequence[t.uint8] = field(default_factory=bytes)
    bool_array_value: t.sequence[bool] = field(default_factory=list)
    integer_array_value: t.sequence[t.int64] = field(default_factory=list)
    double_array_value: t.sequence[t.float64] = field(default_factory=list)
    string_array_value: t.sequence[str] = field(default_factory=list)


@dataclass
class Parameter(IdlStruct, typename='rcl_interfaces::msg::dds_::Parameter_'):
    name: str = ''
    value: ParameterValue = field(default_factory=ParameterValue)


@dataclass
class ParameterEvent(IdlStruct, typename='rcl_interfaces::msg::dds_::ParameterEvent_'):
    stamp: Time = field(default_factory=Time)
    node: str = ''
    new_parameters: t.sequence[Parameter] = field(default_factory=list)
    changed_parameters: t.sequence[Parameter] = field(default_factory=list)
    deleted_parameters: t.sequence[Parameter] = field(default_factory=list)


@dataclass
class FloatingPointRange(IdlStruct, typename='rcl_interfaces::msg::dds_::FloatingPointRange_'):
    from_value: t.float64 = 0.0
    to_value: t.float64 = 0.0
    step: t.float64 = 0.0


@dataclass
class IntegerRange(IdlStruct, typename='rcl_interfaces::msg::dds_::IntegerRange_'):
    from_value: t.int64 = 0
    to_value: t.int64 = 0
    step: t.uint64 = 0


@dataclass
class ParameterDescriptor(IdlStruct,
                          typename='rcl_interfaces::msg::dds_::ParameterDescriptor_'):
    name: str = ''
    type: t.uint8 = 0
    description: str = ''
    additional_constraints: str = ''
    read_only: bool = False
    dynamic_typing: bool = False
    floating_point_range: t.sequence[FloatingPointRange, 1] = field(default_factory=list)
    integer_range: t.sequence[IntegerRange, 1] = field(default_factory=list)


@dataclass
class SetParametersResult(IdlStruct,
                          typename='rcl_interfaces::msg::dds_::SetParametersResult_'):
    successful: bool = False
    reason: str = ''


@dataclass
class ListParametersResult(IdlStruct,
                           typename='rcl_interfaces::msg::dds_::ListParametersResult_'):
    names: t.sequence[str] = field(default_factory=list)
    prefixes: t.sequence[str] = field(default_factory=list)


# Service requests and replies as rmw_cyclonedds puts them on the wire: the request
# header (the client's 64-bit id and the request's sequence number) and then the
# fields of the .srv half. Topics: rq/<service>Request and rr/<service>Reply.

def _service_half(service: str, half: str, fields: dict) -> type:
    """Build the wire class of ``rcl_interfaces/srv/<service>`` ``half``, header first.

    ``half`` is 'Request' or 'Response'; ``fields``: name -> (annotation, default factory).
    """
    annotations = {'client_guid': t.uint64, 'sequence_number': t.int64}
    annotations.update({name: ann for name, (ann, _) in fields.items()})
    defaults = {'client_guid': 0, 'sequence_number': 0}
    defaults.update({name: field(default_factory=make) for name, (_, make) in fields.items()})

    def body(namespace):
        namespace['__annotations__'] = annotations
        namespace.update(defaults)
    cls = types.new_class(f'{service}_{half}', (IdlStruct,),
                          {'typename': f'rcl_interfaces::srv::dds_::{service}_{half}_'}, body)
    return dataclass(cls)


_NAMES = {'names': (t.sequence[str], list)}
_PARAMETERS = {'parameters': (t.sequence[Parameter], list)}
SERVICES: dict[str, tuple[type, type]] = {
    f'rcl_interfaces/srv/{service}': (_service_half(service, 'Request', request),
                                      _service_half(service, 'Response', response))
    for service, request, response in (
        ('ListParameters', {'prefixes': (t.sequence[str], list), 'depth': (t.uint64, int)},
         {'result': (ListParametersResult, ListParametersResult)}),
        ('GetParameters', _NAMES, {'values': (t.sequence[ParameterValue], list)}),
        ('GetParameterTypes', _NAMES, {'types': (t.sequence[t.uint8], bytes)}),
        ('SetParameters', _PARAMETERS, {'results': (t.sequence[SetParametersResult], list)}),
        ('SetParametersAtomically', _PARAMETERS,
         {'result': (SetParametersResult, SetParametersResult)}),
        ('DescribeParameters', _NAMES,
         {'descriptors': (t.sequence[ParameterDescriptor], list)}),
    )
}
"""Service type -> (request, reply) wire classes, request header included."""


def service_class(service: str, half: str) -> type:
    """Return one half, 'Request' or 'Response', of ``rcl_interfaces/srv/<service>``."""
    request, response = SERVICES[f'rcl_interfaces/srv/{service}']
    return request if half == 'Request' else response


# --- registry ------------------------------------------------------------------------

def ros_type_name(cls: type) -> str:
    """Return the ROS name of one of these classes, from its DDS type name."""
    pkg, kind, _, name = cls.__idl_typename__.split('::')
    return f'{pkg}/{kind}/{name[:-1]}'


TYPES: dict[str, type] = {ros_type_name(c): c for c in (
    Time, Duration, Header, Float64, String, ColorRGBA, MultiArrayDimension,
    MultiArrayLayout, Float64MultiArray, Vector3, Twist, Point, Quaternion, Pose,
    PoseStamped, PointStamped, Path, CompressedImage, UVCoordinate, MeshFile, Marker,
    MarkerArray, Gid, NodeEntitiesInfo, ParticipantEntitiesInfo, Clock, Log, ParameterValue,
    Parameter, ParameterEvent, FloatingPointRange, IntegerRange, ParameterDescriptor,
    SetParametersResult, ListParametersResult,
)}

# RIHS01 type description hashes (Jazzy), as rmw advertises them in USER_DATA
# ``typehash=...;``. Recomputed from rosbags' Jazzy typestore in test_transport_msgs.py.
TYPE_HASHES: dict[str, str] = {
    'builtin_interfaces/msg/Duration':
        'RIHS01_e8d009f659816f758b75334ee1a9ca5b5c0b859843261f14c7f937349599d93b',
    'builtin_interfaces/msg/Time':
        'RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197',
    'geometry_msgs/msg/Point':
        'RIHS01_6963084842a9b04494d6b2941d11444708d892da2f4b09843b9c43f42a7f6881',
    'geometry_msgs/msg/PointStamped':
        'RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897',
    'geometry_msgs/msg/Pose':
        'RIHS01_d501954e9476cea2996984e812054b68026ae0bfae789d9a10b23daf35cc90fa',
    'geometry_msgs/msg/PoseStamped':
        'RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8',
    'geometry_msgs/msg/Quaternion':
        'RIHS01_8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684',
    'geometry_msgs/msg/Twist':
        'RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a',
    'geometry_msgs/msg/Vector3':
        'RIHS01_cc12fe83e4c02719f1ce8070bfd14aecd40f75a96696a67a2a1f37f7dbb0765d',
    'nav_msgs/msg/Path':
        'RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b',
    'rcl_interfaces/msg/FloatingPointRange':
        'RIHS01_e6af23a23c177fee5f3075c8b1e435162a9b63c863d78c06017460b49684262d',
    'rcl_interfaces/msg/IntegerRange':
        'RIHS01_f7b7fdc0f65f07702e099218e13288c3963bcb9345bde78b560e6cd19800fc5a',
    'rcl_interfaces/msg/ListParametersResult':
        'RIHS01_237ae3428413dcbcfb452b510c42355f3a2b021dc091afa3e18526d57022f1cd',
    'rcl_interfaces/msg/Log':
        'RIHS01_e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac',
    'rcl_interfaces/msg/Parameter':
        'RIHS01_ddfe6442cffc462317adb5c92536a7b6dd55858c5c3e1e328165a6b73c2831af',
    'rcl_interfaces/msg/ParameterDescriptor':
        'RIHS01_52175dbfda6c51153101d33d2a9da05743f66f02d5ab2ca9ec4709b46b73d704',
    'rcl_interfaces/msg/ParameterEvent':
        'RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204',
    'rcl_interfaces/msg/ParameterValue':
        'RIHS01_115fc089a387e23c7ecd3525c9189c379109119d6ab82e8dfbde0fdf6a7f9b68',
    'rcl_interfaces/msg/SetParametersResult':
        'RIHS01_cfcc0fb0371ee5159b403960ef4300f8f9d2f1fd6117c8666b7f9654d528a9b1',
    'rmw_dds_common/msg/Gid':
        'RIHS01_a8e2f2bd4b156011c7ed7618c1db625ac341c2dc3ff09b8dd107f33f20dcec07',
    'rmw_dds_common/msg/NodeEntitiesInfo':
        'RIHS01_8ecbfcad87fa92b9c1458f525b5faf5bf7cab9427a92524d72a394112992b5ab',
    'rmw_dds_common/msg/ParticipantEntitiesInfo':
        'RIHS01_e725f4a506958c79f95dd693b965722c57b19cd18e7eff984f49561b93dc985d',
    'rosgraph_msgs/msg/Clock':
        'RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564',
    'sensor_msgs/msg/CompressedImage':
        'RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a',
    'std_msgs/msg/ColorRGBA':
        'RIHS01_77a7a5b9ae477306097665106e0413ba74440245b1f3d0c6d6405fe5c7813fe8',
    'std_msgs/msg/Float64':
        'RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a',
    'std_msgs/msg/Float64MultiArray':
        'RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f',
    'std_msgs/msg/Header':
        'RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01',
    'std_msgs/msg/MultiArrayDimension':
        'RIHS01_5e773a60a4c7fc8a54985f307c7837aa2994252a126c301957a24e31282c9cbe',
    'std_msgs/msg/MultiArrayLayout':
        'RIHS01_4c66e6f78e740ac103a94cf63259f968e48c617e7699e829b63c21a5cb50dac6',
    'std_msgs/msg/String':
        'RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18',
    'visualization_msgs/msg/Marker':
        'RIHS01_45b13ccf791f225962bf74e746f9644518855d783a6f42ba0cc14fde2b4f3ce0',
    'visualization_msgs/msg/MarkerArray':
        'RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf',
    'visualization_msgs/msg/MeshFile':
        'RIHS01_7710ece15a148fb7c9b546364cfb215bb06098087bd6394fe5b73a493508f8c4',
    'visualization_msgs/msg/UVCoordinate':
        'RIHS01_f27f7ed21fe360c6066944f856b801a0c0d1e94e815b6886444b42d90b196a26',
}


def serialize(msg) -> bytes:
    """CDR (XCDR1, little endian) with the 4-byte encapsulation header, no padding."""
    return cdr.encode(msg)


def deserialize(ros_type: str, data: bytes):
    """Decode CDR bytes (header included; trailing padding ignored) into a message."""
    return cdr.decode(TYPES[normalize_type_name(ros_type)], data)
