from glob import glob

from setuptools import find_packages, setup

package_name = "agno_sim_node"

data_files = [
    ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
    ("share/" + package_name, ["package.xml"]),
]
config_files = sorted(glob("config/*.yaml") + glob("config/*.xml"))
if config_files:
    data_files.append(("share/" + package_name + "/config", config_files))
data_files.append(("share/" + package_name + "/launch", sorted(glob("launch/*.launch.py"))))

setup(
    name=package_name,
    version="0.1.0",
    # An explicit root package_dir makes setuptools' editable install a static .pth entry for this
    # directory instead of a meta-path finder, which would be shadowed by the same-named
    # namespace directory when Python runs from the repo root (`python -m pytest`).
    package_dir={"": "."},
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=data_files,
    install_requires=[],
    zip_safe=True,
    maintainer="agno maintainers",
    maintainer_email="agno@example.com",
    description="ROS 2 (rclpy) node running the agno multirotor plant simulator.",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [
            "plant_sim = agno_sim_node.plant_sim:main",
            "agno-launch = agno_sim_node.launcher:main",
            "chaos_relay = agno_sim_node.chaos_relay:main",
            "agno-bag = agno_sim_node.bag:main",
        ],
    },
)
