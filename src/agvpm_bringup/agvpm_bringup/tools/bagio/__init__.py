"""Reading and writing rosbag2-style bags (MCAP storage) without rosbag2.

Pure Python on top of the ``mcap`` library and PyYAML; no rclpy import, so the bag tools
(``agvpm bag info``, ``agvpm bag recover``) start fast and this layer is testable without a
ROS graph. The ROS side lives in ``agvpm_bringup.tools.record`` and ``.play``.

Format written (checked against the rosbag2 Jazzy sources and the ``rosbags`` reader):

* a bag directory ``<dir>/`` with ``<dir-name>_<i>.mcap`` files and ``metadata.yaml``
  (``rosbag2_bagfile_information``, version 9, storage ``mcap``);
* each MCAP file: profile ``ros2``, message encoding ``cdr``, schema encoding ``ros2msg``
  holding the full definition (main type, then one ``MSG: pkg/Name`` section per nested type,
  as rosbag2's ``MessageDefinitionCache`` builds it), channel metadata
  ``offered_qos_profiles`` (YAML, version-9 spelling) and ``topic_type_hash`` (RIHS01), a
  ``rosbag2`` metadata record with ``serialized_metadata``, zstd-compressed chunks with message
  indexes, a chunk index, and a Statistics record.
"""

from agvpm_bringup.tools.bagio.errors import BagError

__all__ = ['BagError']
