"""agno_estimator: ROS 2 (rclpy) estimator nodes for agno.

This package will hold the thin rclpy nodes that subscribe to the vehicle state and
commanded inputs, run the external-wrench estimators of the ROS-free core
(``agno_msgs_free_pkg.estimators``) and publish the estimated force/torque plus diagnostics.
All numerics stay in ``agno_msgs_free_pkg``; only ROS plumbing belongs here.

Skeleton for now: no nodes are defined yet.
"""
