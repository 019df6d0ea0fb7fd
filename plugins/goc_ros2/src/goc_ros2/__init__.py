"""goc-ros2: GoC-MPC live on a ROS 2 cell over DDS, and a simulated cell on the wire."""
