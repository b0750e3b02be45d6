"""ROS 2 executables of agvpm_agv (the only modules of this package that import rclpy)."""
