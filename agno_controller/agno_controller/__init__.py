"""agno_controller: ROS 2 (rclpy) admittance and controller nodes for agno.

Thin rclpy nodes over the ROS-free core ``agno_msgs_free_pkg``:

* ``admittance_node`` (console script ``admittance``): the wrench estimate moves the compliant reference.
* ``controller_node`` (console script ``controller``): odometry + reference -> per-UAV commands.
* ``conversions``: every message <-> array conversion of this package.
* ``live``: rebuild core objects with new parameters keeping their state.
* ``node_support``: diagnostics period, steady clock.
"""
