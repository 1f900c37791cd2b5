"""The agno system for a full ROS 2 install: `ros2 launch agno_sim_node agno_system.launch.py`.

The same processes, YAML files, namespace and remaps as `agno-launch` (without its scoring monitor):
plant_sim, one estimator node per name in `estimators`, admittance (driven by `driver`) and controller, with
use_sim_time on everything but the simulator. Arguments: namespace (/agno), estimators (agno,ekf), driver
(agno), scenario (paper70), noise (true), seed (0), lockstep (true), duration (0 = the scenario's).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {"namespace": "/agno", "estimators": "agno,ekf", "driver": "agno", "scenario": "paper70",
             "noise": "true", "seed": "0", "lockstep": "true", "duration": "0.0"}


def _config(package: str, name: str) -> str:
    return os.path.join(get_package_share_directory(package), "config", name)


def _nodes(context):
    arg = {key: LaunchConfiguration(key).perform(context) for key in ARGUMENTS}
    lockstep = arg["lockstep"].lower() == "true"
    timeout = 2.0 if lockstep else 0.05  # lockstep waits for exact pairs; real time must not wait
    names = list(dict.fromkeys([arg["driver"], *[n for n in arg["estimators"].split(",") if n]]))
    sim_time = {"use_sim_time": True}
    nodes = [Node(package="agno_estimator", executable="estimator", name=f"{name}_estimator",
                  namespace=arg["namespace"], output="screen",
                  parameters=[_config("agno_estimator", "estimator.yaml"), sim_time,
                              {"estimator": name, "control_timeout": timeout,
                               "queue_depth": 20000 if lockstep else 10}])
             for name in names]
    nodes.append(Node(package="agno_controller", executable="admittance", name="admittance",
                      namespace=arg["namespace"], output="screen",
                      parameters=[_config("agno_controller", "admittance.yaml"), sim_time,
                                  {"start_pose": [0.0, 0.0, 0.0, 0.0]}],
                      remappings=[("wrench_estimate", f"wrench/{arg['driver']}")]))
    nodes.append(Node(package="agno_controller", executable="controller", name="controller",
                      namespace=arg["namespace"], output="screen",
                      parameters=[_config("agno_controller", "controller.yaml"), sim_time,
                                  {"reference_timeout": timeout}]))
    nodes.append(Node(package="agno_sim_node", executable="plant_sim", name="plant_sim",
                      namespace=arg["namespace"], output="screen",
                      parameters=[_config("agno_sim_node", "plant_sim.yaml"),
                                  {"scenario": arg["scenario"], "noise": arg["noise"].lower() == "true",
                                   "seed": int(arg["seed"]), "lockstep": lockstep,
                                   "duration": float(arg["duration"])}]))
    return nodes


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([*(DeclareLaunchArgument(key, default_value=value) for key, value in ARGUMENTS.items()),
                              OpaqueFunction(function=_nodes)])
