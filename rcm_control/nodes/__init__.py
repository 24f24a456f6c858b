"""ROS 2 nodes: thin wrappers that turn parameters into configs, messages into arrays, call one core step."""
