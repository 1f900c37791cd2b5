from glob import glob

from setuptools import find_packages, setup

package_name = "agno_msgs_free_pkg"

data_files = [
    ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
    ("share/" + package_name, ["package.xml"]),
]
config_files = sorted(glob("config/*.yaml"))
if config_files:
    data_files.append(("share/" + package_name + "/config", config_files))

setup(
    name=package_name,
    version="0.1.0",
    # An explicit root package_dir makes setuptools' editable install a static .pth entry for this
    # directory instead of a meta-path finder, which would be shadowed by the same-named
    # namespace directory when Python runs from the repo root (`python -m pytest`).
    package_dir={"": "."},
    packages=find_packages(exclude=["test", "test.*"]),
    # Vehicle presets and studies (vehicles.load_vehicle, batch.load_study read them with importlib.resources).
    package_data={package_name: ["vehicle_presets/*.yaml", "studies/*.yaml"]},
    data_files=data_files,
    install_requires=["numpy", "scipy", "matplotlib", "pyyaml", "numba"],
    zip_safe=True,
    maintainer="agno maintainers",
    maintainer_email="agno@example.com",
    description=(
        "ROS-free scientific core of agno: multirotor model, plant, wrench estimators, "
        "control allocation and the agno-sim CLI (numpy/scipy; never rclpy)."
    ),
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": ["agno-sim = agno_msgs_free_pkg.cli:main", "agno-batch = agno_msgs_free_pkg.batch:main"],
    },
)
