"""Execution-time opponent model (encoder) and policy of LIOM on ROS 2, and the agent node."""
