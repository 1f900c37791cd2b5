"""agno_sim_node: ROS 2 (rclpy) plant simulator node for agno.

This package will hold the thin rclpy node that steps the multirotor plant of the ROS-free
core (``agno_msgs_free_pkg.plant``) in simulated time, consumes actuator commands, applies
scenario disturbances and publishes the vehicle state, ground truth and /clock.

Skeleton for now: no nodes are defined yet.
"""
