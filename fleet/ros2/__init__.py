"""ROS 2 without ROS 2: the mission as ROS 2 sees it.

- :mod:`fleet.ros2.types`: the message types (``rosbags``' ROS 2 Jazzy store plus
  ``fleet_msgs/msg/RssReport``), CDR, definitions, RIHS01 type hashes;
- :mod:`fleet.ros2.view`: the pure translation, mission messages in, ROS 2 messages out;
- :mod:`fleet.ros2.rmw_zenoh`: rmw_zenoh's wire format (key expressions, liveliness
  tokens, attachments, gids) and a thin publisher over a Zenoh session.
"""
