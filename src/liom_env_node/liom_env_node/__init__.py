"""Environments and opponent policies of LIOM on ROS 2, and the node that hosts them."""
