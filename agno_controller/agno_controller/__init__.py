"""agno_controller: ROS 2 (rclpy) admittance and controller nodes for agno.

This package will hold the thin rclpy nodes for the admittance filter (reshaping the
reference from the estimated external wrench) and the tracking controller with control
allocation, built on the ROS-free core ``agno_msgs_free_pkg``.

Skeleton for now: no nodes are defined yet.
"""
