"""agno_msgs_free_pkg: the ROS-free scientific core of agno (numpy/scipy only, never rclpy)."""
