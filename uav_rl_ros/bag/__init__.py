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
