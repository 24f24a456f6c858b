"""Test-wide setup: keep DDS on loopback and give this run its own ROS domain before any rclpy import."""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(20 + os.getpid() % 60))
