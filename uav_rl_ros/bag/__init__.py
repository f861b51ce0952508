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

"""Recording and reading rosbag2-compatible MCAP bags of the tracking topics.

Works on CDR bytes with no ROS install: ``BagWriter`` records, ``open_bag`` reads any
rosbag2 MCAP bag (also cut-short ones), ``read_tracking_run`` turns a recorded run into
per-episode numpy arrays. The CDR encoders/decoders of the tracking types live in
``cdr`` and are re-exported by ``writer`` and ``reader``.
"""

from .errors import BagError, CdrError
from .msgdefs import msgdef, MSGDEFS, TYPE_HASHES
from .reader import Bag, MetadataRecord, open_bag, TopicData, TopicInfo
from .tracking import Episode, NotATrackingRun, read_tracking_run
from .writer import BagWriter


__all__ = ['Bag', 'BagError', 'BagWriter', 'CdrError', 'Episode', 'MSGDEFS',
           'MetadataRecord', 'NotATrackingRun', 'TYPE_HASHES', 'TopicData', 'TopicInfo',
           'msgdef', 'open_bag', 'read_tracking_run']
