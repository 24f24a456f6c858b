"""ROS 2 bag I/O (MCAP storage) without rclpy: writer, reader and repair, deterministic replay."""
