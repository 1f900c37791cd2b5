"""agno_sim_node: ROS 2 (rclpy) plant simulator node for agno.

* :mod:`agno_sim_node.plant_sim` -- ``PlantSimNode`` / console script ``plant_sim``: steps the plant of the
  ROS-free core (``agno_msgs_free_pkg.plant``) in simulated time (lockstep or real time), consumes the two
  per-UAV commands, applies the scenario's human wrench and publishes /clock, odom and wrench/truth.
* :mod:`agno_sim_node.runner` -- the ROS-free stepping (order of ``simulation.run_closed_loop``).
* :mod:`agno_sim_node.conversions` -- message <-> array conversions.
"""
