"""The closed-loop thread-grasp demo: goals, success criterion and report (core, no ROS)."""
