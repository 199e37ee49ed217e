"""fleet_robot_agent (folder ``robot_agent/``): the robot agent, one process per robot
(distributed CA-FMM, motion, RSS reports), and the ROS 2 bridge of ``--ros2-robot``."""
