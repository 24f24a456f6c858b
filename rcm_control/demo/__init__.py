"""The closed-loop thread-grasp demo (``rcm-demo``).

``thread_trial``: goals, scoring and report (core, no ROS); ``runner``: the node processes and
the goal sender (rclpy).
"""
