"""ament_python package definition of rcm_control (colcon, pip and pip -e all work)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "rcm_control"

# Direct dependencies, pinned; constraints.txt pins the whole resolved set.
INSTALL_REQUIRES = [
    "setuptools",
    "ros-jazzy-rclpy[fastrtps]==7.1.6",
    "ros-jazzy-sensor-msgs==5.3.6",
    "ros-jazzy-geometry-msgs==5.3.6",
    "ros-jazzy-std-msgs==5.3.6",
    "ros-jazzy-diagnostic-msgs==5.3.6",
    "ros-jazzy-rosgraph-msgs==2.0.3",
    "ros-jazzy-builtin-interfaces==2.0.3",
    "numpy==2.4.6",
    "scipy==1.17.1",
    "pin==4.1.0",
    "opencv-python-headless==5.1.0.95",
    "mcap==1.6.0",
    "mcap-ros2-support==0.6.0",
    "rosbags==0.11.9",
    "PyYAML==6.0.4",
    "matplotlib==3.11.2",
    "tqdm==4.70.1",
]

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={package_name: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/arm", glob("config/arm/*.yaml")),
        ("share/" + package_name + "/config/tool", glob("config/tool/*.yaml")),
    ],
    install_requires=INSTALL_REQUIRES,
    extras_require={"test": ["pytest==9.2.0", "pytest-timeout==2.4.0", "ruff==0.17.7"]},
    zip_safe=True,
    maintainer="rcm_control maintainers",
    maintainer_email="rcm-control@example.org",
    description="Stable tracking-in-the-loop control of the dVRK PSM under erroneous kinematics",
    license="MIT",
    entry_points={
        "console_scripts": [
            "rcm-kinematics-demo = rcm_control.examples.lumped_error_demo:main",
            "rcm-kinematics-bench = rcm_control.examples.kinematics_bench:main",
            "rcm-benchmark = rcm_control.sim.cli:main",
            "rcm-recorder = rcm_control.nodes.recorder_node:main",
            "rcm-replay = rcm_control.nodes.bag_player_node:main",
            "rcm-bag = rcm_control.bag.cli:main",
            "rcm-make-sample-bag = rcm_control.bag.make_sample:main",
            "rcm-bag-source = rcm_control.nodes.bag_source_node:main",
            "rcm-bench-tracker = rcm_control.bench.tracker:main",
            "mock_psm = rcm_control.nodes.mock_psm_node:main",
            "rcm_tracker = rcm_control.nodes.tracker_node:main",
            "rcm_controller = rcm_control.nodes.controller_node:main",
            "servo_jv_bridge = rcm_control.nodes.servo_jv_bridge_node:main",
            "rcm-demo = rcm_control.nodes.thread_grasp_demo:main",
            "rcm-nodes-bench = rcm_control.examples.nodes_bench:main",
        ],
    },
)
