"""Training side of LIOM on ROS 2: decoder, losses, learners, trainer node, recorder, CLI."""
