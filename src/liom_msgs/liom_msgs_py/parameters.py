"""Declaring node parameters whose type a user may spell more than one way.

rclpy fixes a parameter's type by its default: a ``double`` parameter refuses ``-p timeout:=2``,
which ROS parses as an integer. A number parameter here is declared with dynamic typing and
accepts both, and anything else is refused with a message naming the parameter.
"""

from __future__ import annotations

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

__all__ = ['declare_number']


def declare_number(node: Node, name: str, default: float, description: str) -> float:
    """Declare ``name`` on ``node`` as a number (an integer or a float); return its value.

    Raises:
        ValueError: The given value is not a number (a bool, a string, a list, ...).
    """
    value = node.declare_parameter(
        name, float(default), ParameterDescriptor(description=description, dynamic_typing=True)
    ).value
    if isinstance(value, bool) or not isinstance(value, int | float):
        msg = f'parameter {name!r} must be a number, got {value!r}'
        raise ValueError(msg)
    return float(value)
